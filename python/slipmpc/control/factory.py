"""The four controllers by name, with the settings chosen on the training objects.

``make_controller("proactive", ControllerSettings(models_dir=...))`` etc. The defaults of
:class:`slipmpc.OptimiserConfig` and :class:`~slipmpc.control.baselines.GripForceConfig` are the
settings chosen by ``slipmpc experiment tune`` on *training* objects only (results in
``docs/results/tuning/``); test objects were never used to choose them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from slipmpc import model_files as mf
from slipmpc._core import OptimiserConfig

from .baselines import GripForceConfig, GripForceController, OpenLoopController, SlipDetector
from .interface import Controller
from .proactive import ProactiveController, ReactiveTrajectoryController
from .trajectory import TrajectoryModulationController

CONTROLLERS: tuple[str, ...] = ("open-loop", "grip-force", "reactive-traj", "proactive")
"""Registry names, in the order tables list them."""
EXTRA_CONTROLLERS: tuple[str, ...] = ("grip-force-uncapped",)
"""Variants reported beside the tables' controllers: grip force without the safe-force cap."""

LABELS: dict[str, str] = {
    "open-loop": "Open loop (reference)",
    "grip-force": "Grip force slip control (reactive, capped at the safe force)",
    "grip-force-uncapped": "Grip force slip control (reactive, uncapped)",
    "reactive-traj": "Trajectory modulation (reactive)",
    "proactive": "Trajectory modulation slip control (proactive)",
}


@dataclass(frozen=True)
class ControllerSettings:
    """How to build a controller.

    Attributes:
        models_dir: directory of the ONNX models (None: the shipped ones).
        variant: ``"paper"`` (hidden 200) or ``"small"`` (hidden 64).
        precision: ``"fp32"`` or ``"int8"`` rollout graph of the proactive controller (None:
            int8 where the models ship it, see :meth:`ProactiveController.from_pretrained`).
        ensemble: score the proactive controller's plans with the slip ensemble (True) or the
            single classifier (False); None: the ensemble where the models ship it, see
            :meth:`ProactiveController.from_pretrained`.
        threads: onnxruntime intra-op threads.
        trajectory: :class:`slipmpc.OptimiserConfig` settings changed for ``proactive`` /
            ``reactive-traj``.
        grip: :class:`GripForceConfig` fields changed for ``grip-force``.
    """

    models_dir: str | None = None
    variant: str = mf.DEFAULT_VARIANT
    precision: str | None = None
    ensemble: bool | None = None
    threads: int = 1
    trajectory: dict[str, Any] = field(default_factory=dict)
    grip: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Checked here, for every controller: the settings are shared by all of a run's
        # controllers, and one that does not use a value must not let a wrong one through.
        if self.variant not in mf.VARIANTS:
            raise ValueError(f"variant must be one of {list(mf.VARIANTS)}, got {self.variant!r}")
        if self.precision is not None and self.precision not in mf.PRECISIONS:
            raise ValueError(
                f"precision must be one of {list(mf.PRECISIONS)} or None, got {self.precision!r}"
            )
        if self.ensemble is not None and not isinstance(self.ensemble, bool):
            raise ValueError(f"ensemble must be True, False or None, got {self.ensemble!r}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1:
            raise ValueError(f"threads must be a positive integer, got {self.threads!r}")
        for key, make in (("trajectory", OptimiserConfig), ("grip", GripForceConfig)):
            value = getattr(self, key)
            if not isinstance(value, dict):
                raise ValueError(f"{key} must be a dict of settings, got {value!r}")
            try:
                make(**value)
            except TypeError as exc:  # an unknown key
                raise ValueError(f"{key} settings: {exc}") from None


def check_controller(name: str) -> str:
    """The registry name, or ValueError listing the valid ones."""
    key = name.strip().lower().replace("_", "-")
    if key not in (*CONTROLLERS, *EXTRA_CONTROLLERS):
        valid = [*CONTROLLERS, *EXTRA_CONTROLLERS]
        raise ValueError(f"unknown controller {name!r}; valid controllers: {valid}")
    return key


def make_controller(name: str, settings: ControllerSettings | None = None) -> Controller:
    """Build controller ``name`` (one of :data:`CONTROLLERS`).

    Raises:
        ValueError: unknown name (lists the valid ones) or bad settings.
        ModelFileError: models missing.
    """
    key = check_controller(name)
    s = settings or ControllerSettings()
    if key == "open-loop":
        return OpenLoopController()
    if key in ("grip-force", "grip-force-uncapped"):
        capped = key == "grip-force"
        if s.grip.get("cap_at_safe_force", capped) != capped:  # the name says which it is
            raise ValueError(
                f"{key} is the {'capped' if capped else 'uncapped'} grip-force baseline; for the "
                f"{'uncapped' if capped else 'capped'} one use "
                f"{'grip-force-uncapped' if capped else 'grip-force'}, not cap_at_safe_force"
            )
        detector = SlipDetector(s.models_dir, s.threads, s.variant)
        grip = {**s.grip, "cap_at_safe_force": capped}
        return GripForceController(detector, GripForceConfig(**grip))
    if key == "proactive":
        core: ProactiveController | ReactiveTrajectoryController = (
            ProactiveController.from_pretrained(
                s.models_dir,
                threads=s.threads,
                variant=s.variant,
                precision=s.precision,
                ensemble=s.ensemble,
                **s.trajectory,
            )
        )
    else:
        core = ReactiveTrajectoryController.from_pretrained(
            s.models_dir, threads=s.threads, variant=s.variant, **s.trajectory
        )
    return TrajectoryModulationController(core, key)


__all__ = [
    "CONTROLLERS",
    "EXTRA_CONTROLLERS",
    "LABELS",
    "ControllerSettings",
    "check_controller",
    "make_controller",
]
