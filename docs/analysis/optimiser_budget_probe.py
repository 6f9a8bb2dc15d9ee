"""Probe: closed-loop effect of the proactive optimiser's budget, model size and precision.

Runs the proactive controller with the tuned settings (``TRAJECTORY_CONFIG["proactive"]``) at
several budgets (samples × iterations) with the paper-size models (fp32 and the int8 rollout
graph) and the small models, beside open
loop, on Table 1's conditions (test objects × TM-1/2/3 × trapezoid/cubic/quintic, seeds
``0..repeats-1``; 135 trials per row at the default 5 repeats), and writes per row the mean
RTS, MOR and DRT, the share of trials with RTS = 0, and the controller time of the steps that
optimised (p50/p99, ms) and of all steps (mean, ms).

    python docs/analysis/optimiser_budget_probe.py --out docs/results/tuning/budget_probe.json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from slipmpc.control.factory import ControllerSettings
from slipmpc.eval.parallel import Job, run_jobs
from slipmpc.eval.runner import TrialSpec
from slipmpc.sim.objects import TEST_OBJECTS
from slipmpc.sim.trajectories import MOTIONS, PROFILES

# tag → (model variant, rollout precision, optimiser overrides). Elites scale with the
# population as in the default (8 of 64), never below 4.
BUDGETS: dict[str, tuple[str, str, dict[str, int]]] = {
    "paper, 64 × 3 (default)": ("", "fp32", {}),
    "paper, 32 × 3": ("", "fp32", {"samples": 32, "elites": 6}),
    "paper, 16 × 3": ("", "fp32", {"samples": 16, "elites": 4}),
    "paper int8, 64 × 3": ("", "int8", {}),
    "paper int8, 64 × 3, shrink 2": ("", "int8", {"shrink": 2.0}),
    "paper int8, 48 × 3": ("", "int8", {"samples": 48, "elites": 6}),
    # A safety margin for int8's error (its plans sit on the feasibility boundary, where the
    # float model disagrees more often): search at a lower threshold than the calibrated 0.23.
    "paper int8, 48 × 3, threshold 0.22": (
        "",
        "int8",
        {"samples": 48, "elites": 6, "threshold": 0.22},
    ),
    "paper int8, 48 × 3, threshold 0.21": (
        "",
        "int8",
        {"samples": 48, "elites": 6, "threshold": 0.21},
    ),
    "paper int8, 32 × 3": ("", "int8", {"samples": 32, "elites": 6}),
    "small, 64 × 3": ("small", "fp32", {}),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    specs = [
        TrialSpec(o, m, p, seed=r)
        for o in TEST_OBJECTS
        for m in MOTIONS
        for p in PROFILES
        for r in range(args.repeats)
    ]
    jobs = [Job("open-loop", s, tag="open loop") for s in specs]
    for tag, (variant, precision, cfg) in BUDGETS.items():
        ov = json.dumps({"variant": variant, "precision": precision, "trajectory": cfg})
        jobs += [Job("proactive", s, ov, tag=tag, keep_series=True) for s in specs]
    t0 = time.perf_counter()
    results = run_jobs(jobs, ControllerSettings(), args.workers, True, "budget")
    out: dict[str, object] = {
        "conditions": "test objects × TM-1/2/3 × trapezoid/cubic/quintic",
        "repeats": args.repeats,
        "wall_s": time.perf_counter() - t0,
    }
    for tag in ["open loop", *BUDGETS]:
        rows = [r for r in results if r.job.tag == tag]
        m = [r.metrics for r in rows]
        row: dict[str, float] = {k: float(np.mean([x[k] for x in m])) for k in ("rts", "mor_deg")}
        row["rts_zero_share"] = float(np.mean([x["rts"] == 0 for x in m]))
        row["drt"] = float(np.mean([x["drt"] for x in m]))
        row["et_ms_mean"] = float(np.mean([x["et_ms"] for x in m]))
        series = [r.series for r in rows if r.series is not None]
        if series:
            opt = np.concatenate(
                [np.asarray(s["elapsed_ms"])[np.asarray(s["optimised"], bool)] for s in series]
            )
            row["optimised_share"] = float(
                np.mean(np.concatenate([np.asarray(s["optimised"], bool) for s in series]))
            )
            if opt.size:
                row["optimised_step_ms_p50"] = float(np.percentile(opt, 50))
                row["optimised_step_ms_p99"] = float(np.percentile(opt, 99))
        row["trials"] = len(rows)
        out[tag] = row
        print(f"{tag:26s} " + " ".join(f"{k} {v:.2f}" for k, v in row.items()))
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
