"""Baseline controllers: open loop, and reactive grip-force control on detected slip.

* :class:`OpenLoopController` executes the reference as it is with the trial's constant grip
  force (Franka-like gripper).
* :class:`GripForceController` executes the reference too, but holds the object with the
  pneumatic MHZ2 gripper (from the trial's grip force, or the gripper's least force if that is
  more) and, whenever the slip classifier detects slip on the *current* observed frames (the
  last 10 frames of finger 0, read at the newest), raises the force command by ``force_step``
  N up to the gripper's limit. The applied force follows the command with the gripper's dead
  time, lag and rate limit (:mod:`slipmpc.sim.gripper`). The force is never lowered during a
  trial (lowering it after a detected slip invites the next one).

Slip detection runs ``slip_classifier.onnx`` with onnxruntime from Python
(:class:`SlipDetector`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipmpc import model_files as mf
from slipmpc.contract import CONTEXT, MAX_TACTILE, MHZ2_MAX_FORCE, MHZ2_MIN_FORCE, TACTILE_DIM
from slipmpc.values import is_real

from .interface import Action, History, StepInfo, TrialInfo


class SlipDetector:
    """The slip classifier on observed frames (onnxruntime, one thread).

    The file is checked before onnxruntime loads it (:func:`slipmpc.model_files.load_session`:
    weight stamp, kind, precision, finite weights); ModelFileError names the file and what
    mismatched.

    Args:
        models_dir: directory holding ``slip_classifier.onnx`` (default: shipped models).
        threads: onnxruntime intra-op threads.
        variant: ``""`` (paper-size) or ``"small"`` (``slip_classifier_small.onnx``).
    """

    def __init__(
        self,
        models_dir: str | Path | None = None,
        threads: int = 1,
        variant: str = mf.DEFAULT_VARIANT,
    ) -> None:
        self.path = mf.models_dir_or_default(models_dir) / mf.file_name("slip_classifier", variant)
        self._sess = mf.load_session(self.path, "slip_classifier", threads)
        self.metadata: dict[str, str] = mf.metadata(self._sess)
        self.threshold = mf.threshold_or_default(self.metadata, self.path)
        """The calibrated operating threshold in the model's metadata, else the default 0.5."""

    def probability(self, frames: NDArray[np.float32]) -> float:
        """Slip probability at the newest of ``frames`` [CONTEXT, 48] (finger 0, N).

        Raises:
            ValueError: another shape, or a value that is not finite or beyond ±MAX_TACTILE
                (a broken sensor read as "no slip" would hold the grasp as it is).
        """
        a = np.asarray(frames, dtype=np.float32)
        if a.shape != (CONTEXT, TACTILE_DIM):
            raise ValueError(
                f"frames must have shape [{CONTEXT}, {TACTILE_DIM}] (the last {CONTEXT} "
                f"finger-0 frames, N), got {list(a.shape)}"
            )
        if not np.isfinite(a).all() or float(np.abs(a).max()) > MAX_TACTILE:
            bad = np.flatnonzero(~np.isfinite(a) | (np.abs(np.nan_to_num(a)) > MAX_TACTILE))
            raise ValueError(
                f"frames must be finite and within ±{MAX_TACTILE:g} N, got {a.flat[bad[0]]} at "
                f"flat index {bad[0]}"
            )
        out = mf.run(self._sess, {"tactile": a[None]})[0]
        return float(out[0, -1])


class OpenLoopController:
    """The reference as it is, the trial's constant grip force (Franka-like gripper)."""

    name = "open-loop"
    gripper = "franka"

    def start_force(self, trial_force: float) -> float:
        """The trial's grip force."""
        return trial_force

    def reset(self, info: TrialInfo) -> None:
        """Nothing to forget."""

    def act(self, history: History) -> Action:
        """``reference[t]`` (zeros past the end)."""
        twist = history.reference_now()
        return Action(twist, None, StepInfo())


@dataclass(frozen=True)
class GripForceConfig:
    """Settings of the reactive grip-force baseline.

    Attributes:
        force_step: N per finger added to the force command at each control step with
            detected slip.
        threshold: slip probability at or above which slip is detected; None: the
            classifier's calibrated threshold.
        release_after: control steps without detected slip after which the force is lowered
            again (0: never lowered).
        release_step: N per finger the command is lowered by at each such step, down to the
            trial's starting force.
        cap_at_safe_force: never command more than the object's safe grip force (off: the
            uncapped variant, which squeezes up to the gripper's limit and crushes fragile
            packets).
        min_force: least force the gripper holds, N per finger; a trial whose grasp is gentler
            starts at it (the other controllers start at the trial's grasp).
        max_force: largest force command, N (the gripper's limit).
    """

    # The defaults are the best of `slipmpc experiment tune` on training objects
    # (docs/results/tuning/tune.md): releasing after 4 calm steps came within 0.01° MOR.
    force_step: float = 10.0
    threshold: float | None = None
    release_after: int = 0
    release_step: float = 2.0
    cap_at_safe_force: bool = True
    min_force: float = MHZ2_MIN_FORCE
    max_force: float = MHZ2_MAX_FORCE

    def __post_init__(self) -> None:
        finite = all(
            is_real(v) and math.isfinite(v)
            for v in (self.force_step, self.release_step, self.min_force, self.max_force)
        )
        if not finite:  # an infinite step failed in the gripper at the first detected slip
            raise ValueError(
                f"GripForceConfig needs finite numbers for force_step, release_step, min_force "
                f"and max_force, got {self}"
            )
        if not (self.force_step > 0.0 and (self.threshold is None or 0.0 < self.threshold < 1.0)):
            raise ValueError(
                f"GripForceConfig needs force_step > 0 and 0 < threshold < 1, got {self}"
            )
        if not MHZ2_MIN_FORCE <= self.min_force < self.max_force <= MHZ2_MAX_FORCE:
            raise ValueError(
                f"GripForceConfig needs {MHZ2_MIN_FORCE:g} <= min_force < max_force <= "
                f"{MHZ2_MAX_FORCE:g} N (the MHZ2 gripper's range), got {self}"
            )
        if not isinstance(self.cap_at_safe_force, bool):  # "no" is truthy: it still capped
            raise ValueError(f"GripForceConfig.cap_at_safe_force must be a bool, got {self}")
        if (
            isinstance(self.release_after, bool)
            or not isinstance(self.release_after, int)
            or self.release_after < 0
            or not self.release_step >= 0.0
        ):
            raise ValueError(
                f"GripForceConfig needs an integer release_after >= 0 and release_step >= 0, "
                f"got {self}"
            )


class GripForceController:
    """Reactive grip-force control (pneumatic MHZ2 gripper) on slip detected in current frames.

    Whenever the classifier detects slip on the observed frames the force command goes up by
    ``force_step`` (up to the object's safe force, or the gripper's limit uncapped); after
    ``release_after`` steps without detected slip it comes down by ``release_step`` per step
    towards the trial's starting force, so that a fragile packet is not kept squeezed once
    the slip has stopped. The applied force follows the command with the gripper's dead time
    and lag. The reference twist is executed as it is.

    Args:
        detector: the slip classifier.
        config: force steps, threshold, release and limits.
    """

    gripper = "mhz2"

    def __init__(self, detector: SlipDetector, config: GripForceConfig | None = None) -> None:
        self.detector = detector
        self.config = config or GripForceConfig()
        self.name = "grip-force" if self.config.cap_at_safe_force else "grip-force-uncapped"
        configured = self.config.threshold
        self.threshold = detector.threshold if configured is None else configured
        self._command = self.config.min_force
        self._start = self.config.min_force
        self._cap = self.config.max_force
        self._calm = 0

    def start_force(self, trial_force: float) -> float:
        """The trial's grip force within the gripper's range."""
        return min(self.config.max_force, max(self.config.min_force, trial_force))

    def reset(self, info: TrialInfo) -> None:
        """Back to the trial's starting force; the cap from the object's safe force."""
        self._start = self._command = self.start_force(info.grip_force)
        cap = self.config.max_force
        if self.config.cap_at_safe_force:
            cap = min(cap, info.safe_force)
        self._cap = max(cap, self._start)
        self._calm = 0

    def act(self, history: History) -> Action:
        """Reference twist; the force command raised on detected slip, lowered once it stops."""
        t0 = time.perf_counter()
        p = self.detector.probability(history.tactile_context())
        detected = p >= self.threshold
        cfg = self.config
        new = self._command
        if detected:
            self._calm = 0
            new = min(self._cap, self._command + cfg.force_step)
        else:
            self._calm += 1
            if cfg.release_after and self._calm >= cfg.release_after:
                new = max(self._start, self._command - cfg.release_step)
        force: float | None = None
        if new != self._command:
            self._command = new
            force = new
        elapsed = (time.perf_counter() - t0) * 1e3
        twist = history.reference_now()
        info = StepInfo(slip_now=p, detected=detected, elapsed_ms=elapsed)
        return Action(twist, force, info)

    def describe(self) -> dict[str, Any]:
        """The settings, for result files."""
        return {**asdict(self.config), "threshold": self.threshold}


__all__ = [
    "GripForceConfig",
    "GripForceController",
    "OpenLoopController",
    "SlipDetector",
]
