"""Simulation benchmarks: physics speed and collection throughput (medians, JSON).

    python benches/bench_sim.py [--repeats 5] [--trials 20] [--workers 2] [--out FILE]

* ``physics``: raw ``mj_step`` rate of the full world (Panda, 32 taxels in contact, object)
  while holding an object — steps/s and real-time factor;
* ``env_step``: :meth:`SlipEnv.step` (one 50 ms period = 25 physics steps + DLS + tactile
  readout) — control steps/s and real-time factor;
* ``reset``: grasp sequence time;
* ``collect``: ``collect()`` throughput, trials/s and the projected time of 600 trials.

Not a timed test: numbers depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np


def bench_physics(repeats: int, n: int = 5000) -> dict[str, float]:
    from slipmpc.sim.env import SlipEnv

    env = SlipEnv()
    env.reset("Domino")
    m, d = env.model, env.data
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(m, d)
        rates.append(n / (time.perf_counter() - t))
    r = statistics.median(rates)
    return {"steps_per_s": r, "real_time_factor": r * m.opt.timestep, "contacts": int(d.ncon)}


def bench_env(repeats: int) -> dict[str, float]:
    from slipmpc.sim.env import SlipEnv

    env = SlipEnv()
    rates, resets = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        obs = env.reset("Domino", motion="tm1", profile="trapezoid")
        resets.append(time.perf_counter() - t)
        t = time.perf_counter()
        k = 0
        while not obs.done:
            obs = env.step(env.reference[obs.step])
            k += 1
        rates.append(k / (time.perf_counter() - t))
    r = statistics.median(rates)
    period = env.config.control_period
    return {
        "control_steps_per_s": r,
        "physics_steps_per_s": r * env.config.substeps,
        "real_time_factor": r * period,
        "reset_s": statistics.median(resets),
    }


def bench_collect(trials: int, workers: int, repeats: int) -> dict[str, float]:
    from slipmpc.data.collect import collect
    from slipmpc.sim.objects import resolve_objects

    times = []
    for r in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            res = collect(
                trials,
                Path(tmp) / "b.h5",
                resolve_objects("train"),
                seed=r,
                workers=workers,
                progress=False,
            )
            times.append(res.wall_time)
    t = statistics.median(times)
    return {
        "trials": trials,
        "workers": workers,
        "wall_s": t,
        "trials_per_s": trials / t,
        "projected_600_trials_s": 600 * t / trials,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--trials", type=int, default=20, help="trials per collect repeat")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="write the JSON here too")
    args = ap.parse_args(argv)
    from slipmpc import __version__

    result = {
        "slipmpc_version": __version__,
        "mujoco_version": mujoco.__version__,
        "numpy_version": np.__version__,
        "physics": bench_physics(args.repeats),
        "env_step": bench_env(args.repeats),
        "collect": bench_collect(args.trials, args.workers, max(1, args.repeats // 2)),
    }
    text = json.dumps(result, indent=1)
    print(text)
    if args.out is not None:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
