"""The demo: one test object carried on TM-1 trapezoid by each of the four controllers."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from slipmpc.control.baselines import SlipDetector
from slipmpc.control.factory import CONTROLLERS, ControllerSettings, make_controller
from slipmpc.sim.env import SlipEnv

from .runner import TrialLog, TrialSpec, run_trial


def run_demo(
    settings: ControllerSettings,
    spec: TrialSpec,
    controllers: Sequence[str] = CONTROLLERS,
) -> tuple[list[TrialLog], float]:
    """Run ``spec`` with each controller in this process; returns the logs and wall time (s)."""
    t0 = time.perf_counter()
    env = SlipEnv()
    monitor = SlipDetector(settings.models_dir, settings.threads, settings.variant)
    logs = [run_trial(env, make_controller(c, settings), spec, monitor) for c in controllers]
    return logs, time.perf_counter() - t0


def metrics_table(logs: Sequence[TrialLog]) -> str:
    """Plain-text table of the metrics of each log."""
    head = (
        f"{'controller':<14} {'RTS':>4} {'MOR(deg)':>9} {'DRT':>6} {'ROV':>7} {'ET(ms)':>7}"
        "  dropped"
    )
    lines = [head, "-" * len(head)]
    for log in logs:
        m = log.metrics
        lines.append(
            f"{log.controller:<14} {m.rts:>4d} {m.mor_deg:>9.2f} {m.drt:>6.2f} {m.rov:>7.3f} "
            f"{m.et_ms:>7.2f}  {'yes' if m.dropped else 'no'}"
        )
    return "\n".join(lines)


def save_demo_plot(logs: Sequence[TrialLog], path: str | Path) -> Path:
    """The demo figure (speed along the motion and rotation of each controller)."""
    from .plots import plot_demo

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    plot_demo(logs, p)
    return p


__all__ = ["metrics_table", "run_demo", "save_demo_plot"]
