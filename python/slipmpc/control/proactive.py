"""Trajectory modulation controllers: the Python face of the Rust controller core.

* :class:`ProactiveController`: the forward model (ACTP) predicts the tactile frames of
  candidate plans over the horizon, the classifier predicts slip on them, and the optimiser
  bends the reference by the least amount for which no slip is predicted.
* :class:`ReactiveTrajectoryController`: slip from the current frames only (no forward
  prediction); once slip is detected the same optimiser bends the reference after onset.

Both are configured with a :class:`slipmpc.OptimiserConfig`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy.typing as npt

from slipmpc import model_files as mf
from slipmpc._core import (
    ControllerCore,
    ModelFileError,
    OptimiserConfig,
    ParameterError,
    StepResult,
)

from .runtime_library import onnxruntime_library


def per_step_bounds(linear: float) -> dict[str, list[float]]:
    """``lower`` / ``upper`` settings bounding each linear twist component's change per control
    step by ``linear`` (m/s) and each angular one by 8/3 of it (rad/s), the optimiser's ratio."""
    angular = linear * 8.0 / 3.0
    return {"lower": [-linear] * 3 + [-angular] * 3, "upper": [linear] * 3 + [angular] * 3}


REACTIVE_LINEAR_BOUND = 0.05
"""m/s per control step: the reactive trajectory controller's bound on each linear twist
component's change (angular: 8/3 of it, rad/s), as tuned on the training objects."""
REACTIVE_DEFAULTS: dict[str, Any] = {
    "min_risk_reduction": 0.0,
    "gentle_bends": True,
    "threshold": 0.5,
    **per_step_bounds(REACTIVE_LINEAR_BOUND),
}
"""Settings :meth:`ReactiveTrajectoryController.from_pretrained` starts from (instead of the
optimiser's defaults, which are the proactive controller's) when it is given no ``config``."""


def _settings(config: OptimiserConfig | None, overrides: dict[str, Any]) -> OptimiserConfig:
    """``config`` (default: the defaults) with ``overrides`` applied."""
    if config is not None and not isinstance(config, OptimiserConfig):
        raise ParameterError(
            f"config must be a slipmpc.OptimiserConfig (or pass its settings as keywords), "
            f"got {type(config).__name__}"
        )
    base = OptimiserConfig() if config is None else config
    return base.replace(**overrides) if overrides else base


def _ensemble_threshold(
    config: OptimiserConfig, meta: dict[str, str], source: Path
) -> OptimiserConfig:
    """``config`` with the ensemble bound's calibrated threshold for its κ (``uncertainty``),
    unless a threshold is set: the graph's own κ, or one of those calibrated beside it."""
    if config.threshold is not None:
        return config
    _, kappa = mf.ensemble_info(meta, source)
    if abs(config.uncertainty - kappa) < 1e-9:
        return config.replace(threshold=mf.threshold_or_default(meta, source))
    table = mf.ensemble_thresholds(meta, source)
    for k, threshold in table.items():
        if abs(config.uncertainty - k) < 1e-9:
            return config.replace(threshold=threshold)
    raise ParameterError(
        f"{source}: the ensemble's threshold is calibrated for uncertainty (κ) "
        f"{sorted({kappa, *table})}, not {config.uncertainty}; give threshold= with it"
    )


def _with_threshold(config: OptimiserConfig, meta: dict[str, str], source: Path) -> OptimiserConfig:
    """``config`` with the models' calibrated threshold unless one is set."""
    if config.threshold is not None:
        return config
    return config.replace(threshold=mf.threshold_or_default(meta, source))


class _TrajectoryController:
    """What the two trajectory controllers share: a compiled core and the files it loaded."""

    def __init__(self, core: ControllerCore, models: tuple[Path, ...]) -> None:
        self._core = core
        self.models = models
        """The model files in use."""

    @property
    def mode(self) -> str:
        """``"split"`` (context encoded once per step), ``"contract"`` or ``"reactive"``."""
        return self._core.mode

    @property
    def config(self) -> OptimiserConfig:
        """The optimiser settings in force (the threshold resolved)."""
        return self._core.config

    def step(
        self,
        tactile_context: npt.ArrayLike,
        robot_context: npt.ArrayLike,
        reference: npt.ArrayLike,
        observed: npt.ArrayLike,
    ) -> StepResult:
        """One control step (releases the GIL while it runs).

        Args:
            tactile_context: [10, 48] last tactile frames of finger 0, oldest first (N).
            robot_context: [10, 6] measured hand twists at those frames (m/s, rad/s).
            reference: [horizon, 6] reference twists from now on.
            observed: [6] the current measured hand twist.

        Returns:
            A :class:`StepResult` with ``command`` [6], ``plan`` [horizon, 6], ``slip_prob``
            [horizon], ``rov``, ``iterations``, ``evaluations``, ``feasible``, ``optimised``
            and ``elapsed_ms``; every number in it is finite (else an error is raised).

        Raises:
            ShapeError, DTypeError: an input of the wrong shape or element type.
            NonFiniteError: an input holds NaN or ±inf.
            ParameterError: a twist component beyond ±17 m/s (linear) or ±25 rad/s (angular),
                10x the Panda's Cartesian limits (``slipmpc.MAX_LINEAR_TWIST``,
                ``MAX_ANGULAR_TWIST``), or a tactile value beyond ±1000 N
                (``slipmpc.MAX_TACTILE``); the message names the argument, row and value.
            ConcurrentUseError: another thread is in this controller's ``step`` or ``reset``.

        A controller is not shared between threads: each thread needs its own (a second
        thread calling ``step`` while the first is in it gets a :class:`ConcurrentUseError`;
        it neither waits nor corrupts the first step).
        """
        return self._core.step(tactile_context, robot_context, reference, observed)

    def follow(
        self,
        tactile_context: npt.ArrayLike,
        robot_context: npt.ArrayLike,
        reference: npt.ArrayLike,
        observed: npt.ArrayLike,
    ) -> StepResult:
        """One control step that executes ``reference`` projected onto the acceleration bounds
        (its first twist), whatever slip is predicted for it: for when there is no planned
        motion left to bend, e.g. once the plan has come to rest and the reference only holds
        the hand at the goal. Inputs, errors and the result as for :meth:`step` (``optimised``
        and ``accepted`` are False; ``slip_prob`` and ``feasible`` are the reference's)."""
        return self._core.follow(tactile_context, robot_context, reference, observed)

    def reset(self) -> None:
        """Forget the warm start and re-seed the sampler (between trials; ConcurrentUseError
        while another thread is in :meth:`step` or :meth:`follow`)."""
        self._core.reset()

    def __repr__(self) -> str:
        names = sorted({p.name for p in self.models})
        return f"{type(self).__name__}(mode={self.mode!r}, models={names})"


class ProactiveController(_TrajectoryController):
    """Receding-horizon proactive slip controller (Rust core, ONNX Runtime inference).

    At each control step the forward model predicts slip over the horizon for the reference
    twists; if any step is predicted to slip, a feasibility-first iCEM search bends the
    reference (Gaussian-basis residuals in spherical coordinates, projected onto the
    acceleration bounds) by the least amount for which no slip is predicted.

    Create it with :meth:`from_pretrained`.
    """

    @classmethod
    def from_pretrained(
        cls,
        models_dir: str | Path | None = None,
        threads: int = 1,
        variant: str = mf.DEFAULT_VARIANT,
        precision: str | None = None,
        config: OptimiserConfig | None = None,
        ensemble: bool | None = None,
        **overrides: Any,
    ) -> ProactiveController:
        """Load the shipped models (``models_dir=None``) or those of ``models_dir``.

        Args:
            models_dir: directory with ``actp_encode.onnx`` + ``actp_rollout_slip.onnx``
                (preferred) or ``actp.onnx`` + ``slip_classifier.onnx``.
            threads: ONNX Runtime intra-op threads (1 leaves a core to the simulation).
            variant: ``"paper"`` (hidden 200) or ``"small"`` (hidden 64, ``*_small.onnx``).
            precision: ``"int8"`` or ``"fp32"``: with int8 the candidates are rolled out by
                the int8 graph (a full optimisation 1.3-2x faster with the paper-size models;
                its accuracy cost is in the model card); the context encoder stays fp32. None
                (default): int8 when ``models_dir`` holds the variant's int8 graph and split
                graphs (the shipped paper-size models), else fp32.
            config: optimiser settings (default: ``OptimiserConfig()``). Its ``threshold``,
                when None, is the calibrated one in the models' metadata, else 0.5;
                a given one applies to what scores the plans (the single classifier's
                probability or the ensemble's bound, calibrated at different values).
            ensemble: score plans with the slip ensemble (``actp_rollout_slip_ensemble``):
                the members' mean + ``uncertainty`` (κ) × their spread, so that plans they
                disagree on are not trusted; False: with the single classifier. None
                (default): the ensemble when ``models_dir`` holds the variant's ensemble graph
                of ``precision`` and split graphs (the shipped paper-size models), else the
                single classifier.
            **overrides: settings to change on ``config`` (``samples=40``, ...).

        Every graph is checked before it is loaded: its weight stamp (``slipmpc_sha256``, the
        SHA-256 of the file without that entry: any changed byte is caught), its kind, precision
        (an fp32 graph under the int8 file name is refused), horizon (the config's) and finite
        weights (``slipmpc.model_files``).

        Raises:
            ModelFileError: models missing, corrupted (stamp mismatch), without a stamp
                (exported by an older slipmpc: export them again), of another kind, precision
                or export, or not honouring the I/O contract; the message names the file.
            OnnxRuntimeError: the onnxruntime library is missing or too old.
            ParameterError: an unknown or out-of-range setting (a horizon other than the
                models' included).
        """
        if precision is not None and precision not in mf.PRECISIONS:
            raise ParameterError(
                f"unknown precision {precision!r}; valid precisions: {mf.PRECISIONS}"
            )
        if ensemble is not None and not isinstance(ensemble, bool):
            raise ParameterError(f"ensemble must be True, False or None, got {ensemble!r}")
        settings = _settings(config, overrides)
        root = mf.models_dir_or_default(models_dir)
        mode, first, second = mf.controller_files(root, variant)
        precision, ensemble = mf.resolve_precision_and_ensemble(root, variant, precision, ensemble)
        fused: Path | None = root / mf.file_name(mf.FUSED_KIND, variant)
        if precision == "int8":
            if mode != "split":
                wanted = [mf.file_name(k, variant) for k in mf.SPLIT_KINDS]
                raise ModelFileError(
                    f"precision 'int8' needs the split graphs {wanted} in {str(root)!r}"
                )
            # The fast path then checks the reference with encode + the int8 rollout at batch
            # 1, which is faster than the float fused graph.
            second, fused = mf.int8_rollout(root, variant), None
        if ensemble:
            if mode != "split":
                wanted = [mf.file_name(k, variant) for k in mf.SPLIT_KINDS]
                raise ModelFileError(
                    f"the slip ensemble needs the split graphs {wanted} in {str(root)!r}"
                )
            # The ensemble checks the reference too (batch 1), not the fused single classifier.
            second, fused = mf.ensemble_rollout(root, variant, precision), None
        checks = [fused] if mode == "split" and fused is not None and fused.is_file() else []
        first_kind, second_kind = mf.SPLIT_KINDS if mode == "split" else mf.CONTRACT_KINDS
        if precision == "int8":
            second_kind = mf.INT8_KIND
        if ensemble:
            second_kind = mf.ENSEMBLE_KIND if precision == "fp32" else mf.ENSEMBLE_INT8_KIND
        kinds = {first: first_kind, second: second_kind, **{f: mf.FUSED_KIND for f in checks}}
        # Each file's stamp, kind and precision are checked here and again by the core, which
        # also checks the horizon and then loads the bytes it checked.
        metas = mf.ensure_one_export(kinds)  # read once, used twice
        if ensemble:
            settings = _ensemble_threshold(settings, metas[second], second)
        settings = _with_threshold(settings, metas[second], second)
        core = ControllerCore(
            str(onnxruntime_library()),
            mode,
            str(first),
            str(second),
            threads,
            settings,
            str(checks[0]) if checks else None,
            precision,
        )
        return cls(core, (first, second, *checks))


class ReactiveTrajectoryController(_TrajectoryController):
    """Reactive trajectory modulation (the baseline of the paper's Table 1 comparison).

    Slip is detected by the classifier on the *current* frames only, with no forward
    prediction; once it is detected the same optimiser bends the reference by the least
    amount that halves the hand's acceleration (the Rust ``ReactiveAccelerationRule``), so it
    reacts only after onset. Without detected slip the reference is executed unmodified.
    """

    @classmethod
    def from_pretrained(
        cls,
        models_dir: str | Path | None = None,
        threads: int = 1,
        variant: str = mf.DEFAULT_VARIANT,
        config: OptimiserConfig | None = None,
        **overrides: Any,
    ) -> ReactiveTrajectoryController:
        """Load ``slip_classifier{_variant}.onnx`` from ``models_dir`` (default: shipped).

        Takes the same ``config`` and settings as :meth:`ProactiveController.from_pretrained`,
        with :data:`REACTIVE_DEFAULTS` in place of the optimiser's defaults where ``config`` is
        None: ``min_risk_reduction`` 0 (the acceleration rule has no model of a bend's
        consequences to demand a margin of, so a bend that keeps the hand's acceleration lower
        replaces the reference whenever it is no worse by the rule), and detection threshold
        0.5, as tuned on the training objects (docs/results.md); gentle bends that never hasten
        and per-step bounds ±0.05 m/s and ±0.13 rad/s, as for the proactive controller.
        ``threshold=None`` gives the classifier's calibrated one.
        """
        if config is None:
            overrides = {**REACTIVE_DEFAULTS, **overrides}
        settings = _settings(config, overrides)
        root = mf.models_dir_or_default(models_dir)
        classifier = root / mf.file_name("slip_classifier", variant)
        if classifier.is_file():
            meta = mf.read_metadata(classifier, "slip_classifier")
            settings = _with_threshold(settings, meta, classifier)
        core = ControllerCore(
            str(onnxruntime_library()),
            "reactive",
            str(classifier),
            str(classifier),
            threads,
            settings,
        )
        return cls(core, (classifier,))


__all__ = [
    "REACTIVE_DEFAULTS",
    "ProactiveController",
    "ReactiveTrajectoryController",
    "StepResult",
    "per_step_bounds",
]
