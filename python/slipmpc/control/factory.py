"""The four controllers by name, with the settings chosen on the training objects.

``make_controller("proactive", models_dir=...)`` etc. The tuned defaults below come from
the grids run by ``slipmpc experiment tune`` on *training* objects only (results in
``docs/results/tuning/``); test objects were never used to choose them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slipmpc.sim.env import DEFAULT_GRIP_FORCE

from .baselines import GripForceConfig, GripForceController, OpenLoopController, SlipDetector
from .interface import Controller
from .proactive import ProactiveController, ReactiveTrajectoryController
from .trajectory import TrajectoryModulationController

CONTROLLERS: tuple[str, ...] = ("open-loop", "grip-force", "reactive-traj", "proactive")
"""Registry names, in the order tables list them."""

LABELS: dict[str, str] = {
    "open-loop": "Open loop (reference)",
    "grip-force": "Grip force slip control (reactive)",
    "reactive-traj": "Trajectory modulation (reactive)",
    "proactive": "Trajectory modulation slip control (proactive)",
}

#: Optimiser settings of the two trajectory controllers, each chosen on training objects by
#: ``slipmpc experiment tune`` (docs/results/tuning/tune.md): per-step twist change bounds,
#: threshold and search width. Without a ``threshold`` key the models' calibrated threshold
#: (metadata) is used.
NARROW_SEARCH: dict[str, Any] = {
    "initial_std": [0.03, 0.05, 0.05, 0.03, 0.05, 0.05],
    "warm_start": False,
}
"""A narrow initial spread and no warm start: keeps the search near the reference, where the
learned models were trained (wide searches find plans the models wrongly call safe). Also the
Rust optimiser's defaults."""
TRAJECTORY_CONFIG: dict[str, dict[str, Any]] = {
    # Both: ±0.05 m/s and ±0.13 rad/s per 50 ms step (1 m/s², 2.7 rad/s²), the calibrated
    # threshold, the narrow search. The bounds alone ("projection only") give RTS 6.0 on the
    # tuning set; with prediction 2.2, reactive 4.4.
    c: {
        "lower": [-0.05, -0.05, -0.05, -0.4 / 3, -0.4 / 3, -0.4 / 3],
        "upper": [0.05, 0.05, 0.05, 0.4 / 3, 0.4 / 3, 0.4 / 3],
        **NARROW_SEARCH,
    }
    for c in ("proactive", "reactive-traj")
}
#: Reactive grip-force settings chosen on training objects (threshold None: the classifier's
#: calibrated threshold from its metadata, else 0.5).
GRIP_FORCE_CONFIG: dict[str, float | None] = {"force_step": 10.0, "threshold": None}


@dataclass(frozen=True)
class ControllerSettings:
    """How to build a controller.

    Attributes:
        models_dir: directory of the ONNX models (None: the shipped ones).
        variant: ``""`` (paper-size models) or ``"small"`` (the ``*_small.onnx`` ones).
        precision: ``"fp32"`` or ``"int8"`` rollout graph of the proactive controller.
        threads: onnxruntime intra-op threads.
        grip_force: constant (or initial) grip force per finger, N.
        trajectory: optimiser config overrides for ``proactive`` / ``reactive-traj``.
        grip: :class:`GripForceConfig` overrides for ``grip-force``.
    """

    models_dir: str | None = None
    variant: str = ""
    precision: str = "fp32"
    threads: int = 1
    grip_force: float = DEFAULT_GRIP_FORCE
    trajectory: dict[str, Any] = field(default_factory=dict)
    grip: dict[str, Any] = field(default_factory=dict)


def check_controller(name: str) -> str:
    """The registry name, or ValueError listing the valid ones."""
    key = name.strip().lower().replace("_", "-")
    if key not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; valid controllers: {list(CONTROLLERS)}")
    return key


def make_controller(name: str, settings: ControllerSettings | None = None) -> Controller:
    """Build controller ``name`` (one of :data:`CONTROLLERS`).

    Raises:
        ValueError: unknown name (lists the valid ones) or bad settings.
        ModelFileError: models missing.
    """
    key = check_controller(name)
    s = settings or ControllerSettings()
    models = None if s.models_dir is None else Path(s.models_dir)
    if key == "open-loop":
        return OpenLoopController(s.grip_force)
    if key == "grip-force":
        detector = SlipDetector(models, s.threads, s.variant)
        values: dict[str, Any] = {**GRIP_FORCE_CONFIG, "initial_force": s.grip_force, **s.grip}
        if values.get("threshold") is None:
            values["threshold"] = detector.calibrated_threshold or 0.5
        return GripForceController(detector, GripForceConfig(**values))
    config = {**TRAJECTORY_CONFIG[key], **s.trajectory}
    if key == "proactive":
        core: ProactiveController = ProactiveController.from_pretrained(
            models, threads=s.threads, variant=s.variant, precision=s.precision, **config
        )
    else:
        core = ReactiveTrajectoryController.from_pretrained(
            models, threads=s.threads, variant=s.variant, **config
        )
    return TrajectoryModulationController(core, key, s.grip_force)


__all__ = [
    "CONTROLLERS",
    "GRIP_FORCE_CONFIG",
    "LABELS",
    "NARROW_SEARCH",
    "TRAJECTORY_CONFIG",
    "ControllerSettings",
    "check_controller",
    "make_controller",
]
