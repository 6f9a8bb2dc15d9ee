"""Closed-loop benchmarks: trial wall time and controller time per step (medians, JSON).

    python benches/bench_closed_loop.py [--models-dir DIR] [--repeats 3] [--out FILE]

For each controller on Domino, TM-1/2/3 trapezoid: median trial wall time (reset + motion),
median and 95th percentile controller time per step (ms, what ET averages), and the
projected time of Table 1 (108 conditions × repeats, two workers) from these numbers.

Not a timed test: numbers depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from slipmpc.control.factory import CONTROLLERS, ControllerSettings, make_controller
from slipmpc.eval.runner import TrialSpec, run_trial
from slipmpc.sim.env import SlipEnv


def bench(models_dir: str | None, repeats: int) -> dict[str, dict[str, float]]:
    env = SlipEnv()
    settings = ControllerSettings(models_dir=models_dir)
    out: dict[str, dict[str, float]] = {}
    for name in CONTROLLERS:
        ctl = make_controller(name, settings)
        walls: list[float] = []
        steps: list[float] = []
        for r in range(repeats):
            for motion in ("tm1", "tm2", "tm3"):
                t0 = time.perf_counter()
                log = run_trial(env, ctl, TrialSpec("Domino", motion, "trapezoid", seed=r))
                walls.append(time.perf_counter() - t0)
                steps.extend(log.elapsed_ms.tolist())
        out[name] = {
            "trial_wall_s_median": statistics.median(walls),
            "step_ms_median": statistics.median(steps),
            "step_ms_p95": float(np.percentile(steps, 95)),
            "step_ms_max": max(steps),
        }
    per_trial = sum(v["trial_wall_s_median"] for v in out.values()) / len(out)
    out["table1_projection"] = {
        "trials_per_repeat": 4 * 27,
        "minutes_per_repeat_on_2_workers": 4 * 27 * per_trial / 2 / 60,
    }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models-dir", default=None, help="ONNX models (default: shipped)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="write the JSON here")
    a = ap.parse_args(argv)
    res = bench(a.models_dir, a.repeats)
    text = json.dumps(res, indent=1)
    print(text)
    if a.out is not None:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
