"""Probe: closed-loop effect of the proactive optimiser's evaluation budget.

Runs the proactive controller with the tuned settings (``TRAJECTORY_CONFIG["proactive"]``)
and smaller populations / fewer iterations on the tuning objects (Cheezeit, Puff Pastry,
Bread Sticks) × TM-1/2/3, trapezoid, seed 100, beside open loop, and writes mean RTS, MOR,
DRT and ET per budget.

    python docs/analysis/optimiser_budget_probe.py --out docs/results/tuning/budget_probe.json
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from slipmpc.control.factory import ControllerSettings
from slipmpc.eval.parallel import Job, run_jobs
from slipmpc.eval.runner import TrialSpec

BUDGETS = {
    "samples 64, iterations 3 (default)": {},
    "samples 32, iterations 3": {"samples": 32, "elites": 6},
    "samples 16, iterations 3": {"samples": 16, "elites": 4},
    "samples 32, iterations 2": {"samples": 32, "iterations": 2, "elites": 6},
}
OBJECTS = ("Cheezeit", "PuffPastry", "BreadSticks")
MOTIONS = ("tm1", "tm2", "tm3")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    specs = [TrialSpec(o, m, "trapezoid", seed=100) for o in OBJECTS for m in MOTIONS]
    jobs = [Job("open-loop", s, tag="open loop") for s in specs]
    for name, cfg in BUDGETS.items():
        ov = json.dumps({"trajectory": cfg})
        jobs += [Job("proactive", s, ov, tag=name) for s in specs]
    results = run_jobs(jobs, ControllerSettings(), args.workers, True, "budget")
    out = {}
    for tag in ["open loop", *BUDGETS]:
        rows = [r.metrics for r in results if r.job.tag == tag]
        out[tag] = {k: float(np.mean([r[k] for r in rows])) for k in ("rts", "mor_deg", "drt")}
        out[tag]["et_ms"] = float(np.mean([r["et_ms"] for r in rows]))
        out[tag]["trials"] = len(rows)
        print(f"{tag:36s} " + " ".join(f"{k} {v:.2f}" for k, v in out[tag].items()))
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
