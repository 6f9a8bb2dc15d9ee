"""Probe: closed-loop effect of the proactive optimiser's budget, model size and precision.

Runs the proactive controller with its defaults (int8 rollouts, 40 × 3, plans scored by the
slip ensemble's bound) and at other budgets (samples × iterations), in fp32, with the single
classifier and with the small models (which have no ensemble),
beside open loop, on the tuning's conditions (the training objects the tuning uses × TM-1/2/3 ×
trapezoid/quintic, seeds ``100..100+repeats-1``; 90 trials per row at the default 3 repeats:
a budget is a setting, chosen on training objects like the others), and writes per row the
mean RTS, MOR and DRT, the share of trials with RTS = 0, the median completion-time overrun,
the controller time of the steps that optimised and of those that took the fast path (p50/p99,
ms) and of all steps (mean, ms), the per-trial RTS and MOR, and the mean RTS and MOR differences
to the default row on the same trials with two paired bootstrap 95 % intervals each (most
trials have RTS 0, so a few trials move a row's mean: the intervals say which differences are
real). One resamples trials; the other resamples the 30 conditions (object × motion × profile)
with all their seeds, for trials of one condition are not independent of each other. A
difference is taken as real when neither interval holds 0.

    python docs/analysis/optimiser_budget_probe.py --out docs/results/tuning/budget_probe.json
    python docs/analysis/optimiser_budget_probe.py --repeats 6 --row "paper int8, 20 × 2" \
        --out docs/results/tuning/budget_probe_r6.json       # a few rows, tighter intervals
    python docs/analysis/optimiser_budget_probe.py --reanalyse docs/results/tuning/budget_probe.json
        # recompute the intervals (and the figure) of written files from their per-trial values

Beside the JSON it draws ``<out>.png``: each row's MOR against its optimised steps' median
time, marked by its RTS.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from slipmpc.control.factory import ControllerSettings
from slipmpc.eval.experiments import TUNE_OBJECTS
from slipmpc.eval.parallel import Job, run_jobs
from slipmpc.eval.runner import TrialSpec
from slipmpc.result_files import write_json
from slipmpc.sim.trajectories import MOTIONS

# tag → (model variant, rollout precision, slip ensemble or single classifier, optimiser
# overrides). Elites scale with the population as in the default (5 of 40), never below 4.
BUDGETS: dict[str, tuple[str, str, bool, dict[str, int]]] = {
    "paper int8, 40 × 3, ensemble (default)": ("paper", "int8", True, {}),
    "paper int8, 24 × 3, ensemble": ("paper", "int8", True, {"samples": 24, "elites": 4}),
    "paper int8, 24 × 2, ensemble": (
        "paper",
        "int8",
        True,
        {"samples": 24, "iterations": 2, "elites": 4},
    ),
    "paper int8, 64 × 3, ensemble": ("paper", "int8", True, {"samples": 64, "elites": 8}),
    "paper fp32, 40 × 3, ensemble": ("paper", "fp32", True, {}),
    "paper int8, 40 × 3, single classifier": ("paper", "int8", False, {}),
    "paper int8, 24 × 2, single classifier": (
        "paper",
        "int8",
        False,
        {"samples": 24, "iterations": 2, "elites": 4},
    ),
    "paper fp32, 40 × 3, single classifier": ("paper", "fp32", False, {}),
    "paper fp32, 64 × 3, single classifier (the paper's)": (
        "paper",
        "fp32",
        False,
        {"samples": 64, "elites": 8},
    ),
    "small fp32, 40 × 3, single classifier": ("small", "fp32", False, {}),
}
PROFILES = ("trapezoid", "quintic")  # the tuning's


def _by_trial(results: list, tag: str, metric: str) -> dict[str, float]:
    """``metric`` of each trial of ``tag``, keyed by its condition and seed (results come
    unordered)."""
    out = {}
    for r in results:
        if r.job.tag == tag:
            s = r.job.spec
            out[f"{s.object}/{s.motion}/{s.profile}/{s.seed}"] = float(r.metrics[metric])
    return out


def _paired_diff(
    values: dict[str, float], base: dict[str, float], metric: str, draws: int = 10_000
) -> dict[str, float]:
    """Mean ``metric`` difference to ``base`` over the same trials (paired: the spread the two
    rows share cancels), with bootstrap 95 % intervals resampling trials
    (``{metric}_diff_ci95_*``) and resampling conditions with all their seeds
    (``{metric}_diff_ci95_*_conditions``)."""
    keys = sorted(values.keys() & base.keys())
    d = np.array([values[k] - base[k] for k in keys], float)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, d.size, (draws, d.size))
    lo, hi = np.percentile(d[idx].mean(axis=1), [2.5, 97.5])
    # Keys are object/motion/profile/seed: a condition is all but the seed.
    conditions = sorted({k.rsplit("/", 1)[0] for k in keys})
    index = {c: i for i, c in enumerate(conditions)}
    of = np.array([index[k.rsplit("/", 1)[0]] for k in keys])
    total = np.bincount(of, weights=d, minlength=len(conditions))
    count = np.bincount(of, minlength=len(conditions)).astype(float)
    pick = rng.integers(0, len(conditions), (draws, len(conditions)))
    means = total[pick].sum(axis=1) / count[pick].sum(axis=1)
    clo, chi = np.percentile(means, [2.5, 97.5])
    return {
        f"{metric}_diff_vs_default": float(d.mean()),
        f"{metric}_diff_ci95_lo": float(lo),
        f"{metric}_diff_ci95_hi": float(hi),
        f"{metric}_diff_ci95_lo_conditions": float(clo),
        f"{metric}_diff_ci95_hi_conditions": float(chi),
        "conditions": len(conditions),
    }


PAIRED = ("rts", "mor_deg")
"""Metrics whose paired differences to the default row are written."""


def plot(out: dict[str, Any], path: str) -> None:
    """MOR against the optimised steps' median time, one point per row, labelled with its
    RTS; open loop as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, 4.5))
    rows = {k: v for k, v in out.items() if isinstance(v, dict) and "rts" in v}
    timed = [k for k in rows if "optimised_step_ms_p50" in rows[k]]
    markers = "os^vD<>pPX*h"
    for i, tag in enumerate(sorted(timed, key=lambda k: rows[k]["optimised_step_ms_p50"])):
        row = rows[tag]
        colour = "C0" if "int8" in tag else ("C1" if "small" in tag else "C3")
        name = tag.replace("paper ", "paper-size ").replace(" (default)", ", the default")
        ax.plot(
            row["optimised_step_ms_p50"],
            row["mor_deg"],
            markers[i % len(markers)],
            color=colour,
            ms=7,
            label=f"{name}: RTS {row['rts']:.2f}",
        )
    for tag, row in rows.items():
        if tag not in timed:
            ax.axhline(
                row["mor_deg"], color="0.6", ls="--", lw=1, label=f"{tag}: RTS {row['rts']:.2f}"
            )
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7, frameon=False)
    ax.axvline(10.0, color="0.8", lw=1)
    ax.set_xlabel("optimised step, median (ms, closed loop)")
    ax.set_ylabel("MOR (°), mean over the trials")
    ax.set_title(
        "Proactive controller's budget (samples × iterations), rollout precision, scoring\n"
        "(slip ensemble or single classifier) and model size, on the tuning's conditions",
        fontsize=8,
    )
    ax.set_xlim(left=0.0)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def reanalyse(path: str) -> None:
    """Recompute the intervals of a written file from its rows' per-trial values."""
    with open(path) as f:
        out = json.load(f)
    keys = out["trial_keys"]
    default = next(iter(BUDGETS))
    for metric in PAIRED:
        base = dict(zip(keys, out[default][f"{metric}_per_trial"], strict=True))
        for tag, row in out.items():
            if isinstance(row, dict) and f"{metric}_diff_vs_default" in row:
                values = dict(zip(keys, row[f"{metric}_per_trial"], strict=True))
                row.update(_paired_diff(values, base, metric))
                print(
                    f"{path}: {tag}: {metric} {row[f'{metric}_diff_vs_default']:+.2f} "
                    f"trials [{row[f'{metric}_diff_ci95_lo']:+.2f}, "
                    f"{row[f'{metric}_diff_ci95_hi']:+.2f}] conditions "
                    f"[{row[f'{metric}_diff_ci95_lo_conditions']:+.2f}, "
                    f"{row[f'{metric}_diff_ci95_hi_conditions']:+.2f}]"
                )
    write_json(path, out)
    plot(out, str(Path(path).with_suffix(".png")))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--reanalyse", nargs="+", metavar="FILE", help="recompute intervals, no runs")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--row",
        action="append",
        choices=list(BUDGETS)[1:],
        help="run only these rows (repeatable; the default row and open loop always run) [all]",
    )
    args = ap.parse_args()
    if args.reanalyse:
        for path in args.reanalyse:
            reanalyse(path)
        return
    if args.out is None:
        ap.error("--out is required (or --reanalyse FILE ...)")
    default = next(iter(BUDGETS))
    tags = [default, *(args.row or list(BUDGETS)[1:])]
    specs = [
        TrialSpec(o, m, p, seed=100 + r)
        for o in TUNE_OBJECTS
        for m in MOTIONS
        for p in PROFILES
        for r in range(args.repeats)
    ]
    jobs = [Job("open-loop", s, tag="open loop") for s in specs]
    for tag in tags:
        variant, precision, ensemble, cfg = BUDGETS[tag]
        ov = json.dumps(
            {"variant": variant, "precision": precision, "ensemble": ensemble, "trajectory": cfg}
        )
        jobs += [Job("proactive", s, ov, tag=tag, keep_series=True) for s in specs]
    t0 = time.perf_counter()
    results = run_jobs(jobs, ControllerSettings(), args.workers, True, "budget")
    out: dict[str, object] = {
        "conditions": f"{list(TUNE_OBJECTS)} × TM-1/2/3 × trapezoid/quintic, seeds from 100",
        "repeats": args.repeats,
        "wall_s": time.perf_counter() - t0,
    }
    per_trial = {
        metric: {tag: _by_trial(results, tag, metric) for tag in ["open loop", *tags]}
        for metric in PAIRED
    }
    keys = sorted(per_trial["rts"][default])
    out["trial_keys"] = keys  # the order of every *_per_trial
    for tag in ["open loop", *tags]:
        rows = [r for r in results if r.job.tag == tag]
        m = [r.metrics for r in rows]
        row: dict[str, float] = {k: float(np.mean([x[k] for x in m])) for k in ("rts", "mor_deg")}
        row["rts_zero_share"] = float(np.mean([x["rts"] == 0 for x in m]))
        row["drt"] = float(np.mean([x["drt"] for x in m]))
        row["overrun_median"] = float(np.nanmedian([x["overrun"] for x in m]))
        row["goal_error_mm_max"] = float(np.nanmax([x["goal_error_mm"] for x in m]))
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
            fast = np.concatenate(
                [np.asarray(s["elapsed_ms"])[~np.asarray(s["optimised"], bool)] for s in series]
            )
            if fast.size:  # the fast path between simulation steps: a cold cache, as on a robot
                row["fast_step_ms_p50"] = float(np.percentile(fast, 50))
                row["fast_step_ms_p99"] = float(np.percentile(fast, 99))
            # How often a step that follows an optimised step optimises too: the share of
            # batch-1 reference checks a controller could skip by guessing "still infeasible".
            after = [np.asarray(s["optimised"], bool) for s in series]
            pairs = np.concatenate([a[1:][a[:-1]] for a in after])
            if pairs.size:
                row["optimised_after_optimised"] = float(pairs.mean())
        for metric in PAIRED:
            if tag != default:
                row.update(_paired_diff(per_trial[metric][tag], per_trial[metric][default], metric))
            row[f"{metric}_per_trial"] = [per_trial[metric][tag][k] for k in keys]
        row["trials"] = len(rows)
        out[tag] = row
        print(
            f"{tag:26s} "
            + " ".join(f"{k} {v:.2f}" for k, v in row.items() if not isinstance(v, list))
        )
    write_json(args.out, out)
    plot(out, str(Path(args.out).with_suffix(".png")))


if __name__ == "__main__":
    main()
