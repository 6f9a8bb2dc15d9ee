"""Probe: proactive settings on development draws of the robustness generator.

The robustness experiment's own draws (seed 0) are a test set; settings are compared here on
draws of another seed (``robustness_draws(100, seed=1)``: objects and poses no controller was
chosen on). Each row runs every draw once: open loop, the proactive controller's defaults,
24 × 3 samples (elites 4), and three settings of the plan's clock (a trajectory controller's
``clock``, :class:`slipmpc.control.reference.PlanClock`). Per row: mean RTS and MOR, the median
completion-time overrun, the draws where it slips more than open loop, and against the default
the mean RTS and MOR differences with a paired bootstrap 95 % interval over draws.

    python docs/analysis/development_draws_probe.py --out docs/results/tuning/development_draws.json
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any

import numpy as np

from slipmpc.control.factory import ControllerSettings, make_controller
from slipmpc.control.interface import Controller
from slipmpc.control.reference import PlanClock
from slipmpc.control.trajectory import TrajectoryModulationController
from slipmpc.eval.experiments import robustness_draws
from slipmpc.eval.runner import TrialSpec, run_trial
from slipmpc.result_files import check_output, write_json
from slipmpc.sim.env import SlipEnv

# row → (controller, optimiser overrides, plan clock (min_rate, ramp) or None: the default)
ROWS: dict[str, tuple[str, dict[str, int], tuple[float, float] | None]] = {
    "open loop": ("open-loop", {}, None),
    "proactive, defaults": ("proactive", {}, None),
    "proactive, 24 × 3": ("proactive", {"samples": 24, "elites": 4}, None),
    "proactive, clock ramp 0.1": ("proactive", {}, (0.5, 0.1)),
    "proactive, clock ramp 0.2": ("proactive", {}, (0.5, 0.2)),
    "proactive, clock min_rate 0.7": ("proactive", {}, (0.7, 0.05)),
}
DEFAULT = "proactive, defaults"

_DRAWS: list[TrialSpec] = []  # set before the workers fork: they inherit it
_WORKER: dict[str, Any] = {}


def _controller(row: str) -> Controller:
    name, optimiser, clock = ROWS[row]
    controller = make_controller(name, ControllerSettings(trajectory=optimiser))
    if clock is not None:
        assert isinstance(controller, TrajectoryModulationController)
        controller.clock = PlanClock(min_rate=clock[0], ramp=clock[1])
    return controller


def _trial(task: tuple[str, int]) -> tuple[str, int, dict[str, Any]]:
    row, i = task
    if not _WORKER:
        _WORKER["env"] = SlipEnv()
        _WORKER["controllers"] = {}
    controllers: dict[str, Controller] = _WORKER["controllers"]
    if row not in controllers:
        controllers[row] = _controller(row)
    log = run_trial(_WORKER["env"], controllers[row], _DRAWS[i])
    return row, i, log.metrics.to_dict()


def _interval(d: np.ndarray, resamples: int = 4000) -> list[float]:
    """Mean of ``d`` and its bootstrap 95 % interval (draws resampled)."""
    rng = np.random.default_rng(0)
    boot = d[rng.integers(0, len(d), (resamples, len(d)))].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return [float(d.mean()), float(lo), float(hi)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON file to write")
    ap.add_argument("--draws", type=int, default=100, help="development draws (default 100)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    args = ap.parse_args()
    check_output(args.out)
    t0 = time.perf_counter()
    _DRAWS.extend(robustness_draws(args.draws, seed=1))
    n = len(_DRAWS)
    trials: dict[str, dict[int, dict[str, Any]]] = {row: {} for row in ROWS}
    tasks = [(row, i) for i in range(n) for row in ROWS]
    with mp.get_context("fork").Pool(args.workers) as pool:
        for k, (row, i, metrics) in enumerate(pool.imap_unordered(_trial, tasks), 1):
            trials[row][i] = metrics
            if k % 50 == 0 or k == len(tasks):
                print(f"{k}/{len(tasks)} trials, {time.perf_counter() - t0:.0f} s", flush=True)

    def column(row: str, key: str) -> np.ndarray:
        v = [trials[row][i][key] for i in range(n)]
        return np.array([np.nan if x is None else x for x in v], dtype=np.float64)

    open_rts = column("open loop", "rts")
    summary: dict[str, dict[str, Any]] = {}
    for row in ROWS:
        rts, mor = column(row, "rts"), column(row, "mor_deg")
        worse = [_DRAWS[i].object_name for i in np.flatnonzero(rts > open_rts)]
        entry: dict[str, Any] = {
            "rts": float(rts.mean()),
            "mor_deg": float(mor.mean()),
            "median_overrun": float(np.nanmedian(column(row, "overrun"))),
            "draws_worse_than_open_loop": worse,
        }
        if row not in (DEFAULT, "open loop"):
            entry["rts_minus_default_ci95"] = _interval(rts - column(DEFAULT, "rts"))
            entry["mor_deg_minus_default_ci95"] = _interval(mor - column(DEFAULT, "mor_deg"))
        summary[row] = entry
        print(
            f"{row:32s} RTS {entry['rts']:.2f} MOR {entry['mor_deg']:.2f} overrun "
            f"{entry['median_overrun']:.0%} worse than open loop on "
            f"{len(entry['draws_worse_than_open_loop'])}"
        )
    write_json(
        args.out,
        {
            "draws": n,
            "seed": 1,
            "seconds": round(time.perf_counter() - t0, 1),
            "summary": summary,
            "trials": {row: [trials[row][i] for i in range(n)] for row in ROWS},
        },
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
