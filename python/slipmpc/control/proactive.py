"""Proactive slip control by trajectory modulation: the Python face of the Rust controller."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy.typing as npt

from slipmpc._core import ControllerCore, ModelFileError, ParameterError, StepResult

from .runtime_library import onnxruntime_library

SPLIT_FILES = ("actp_encode{suffix}.onnx", "actp_rollout_slip{suffix}.onnx")
"""The context encoder and the rollout + classifier graph (fast: context encoded once)."""
CONTRACT_FILES = ("actp{suffix}.onnx", "slip_classifier{suffix}.onnx")
"""The docs/DESIGN.md §4 contract graphs (used when the split graphs are absent)."""
VARIANTS = ("", "small")
"""Model variants: ``""`` the paper-size models, ``"small"`` the ``*_small.onnx`` ones."""
INT8_ROLLOUT_FILE = "actp_rollout_slip{suffix}_int8.onnx"
"""The int8 rollout + classifier graph, written by ``slipmpc quantize``."""
EXTRA_FILES = (*SPLIT_FILES, "actp_rollout{suffix}.onnx", "actp_slip{suffix}.onnx")
"""Graphs ``slipmpc export`` writes beside the contract ones unless ``--no-extras``."""
MODEL_ID_KEY = "slipmpc_model_id"
"""ONNX metadata key: a hash of the weights every graph of one export was made from."""
PRECISIONS = ("fp32", "int8")
"""Rollout graph precisions: ``fp32`` (``actp_rollout_slip{suffix}.onnx``) or ``int8``
(:data:`INT8_ROLLOUT_FILE`)."""


def variant_suffix(variant: str) -> str:
    """File-stem suffix of a model variant; ModelFileError lists the valid ones."""
    if variant not in VARIANTS:
        raise ModelFileError(f"unknown model variant {variant!r}; valid variants: {VARIANTS}")
    return f"_{variant}" if variant else ""


def int8_rollout(root: Path, variant: str = "") -> Path:
    """The int8 rollout graph of ``variant`` in ``root``; ModelFileError if it is absent."""
    path = root / INT8_ROLLOUT_FILE.format(suffix=variant_suffix(variant))
    if not path.is_file():
        present = sorted(p.name for p in root.glob("*.onnx")) if root.is_dir() else []
        raise ModelFileError(
            f"precision 'int8' needs {path.name} in {str(root)!r} (write it with `slipmpc "
            f"quantize --models {root}{' --variant ' + variant if variant else ''}`); found: "
            f"{present or 'none'}"
        )
    return path


def default_models_dir() -> Path:
    """Where the shipped models are: inside the installed package, else the checkout's onnx/."""
    package = Path(__file__).resolve().parent.parent
    for candidate in (package / "onnx", package.parent.parent / "onnx"):
        if candidate.is_dir():
            return candidate
    raise ModelFileError(
        f"no shipped models found (looked in {package / 'onnx'} and "
        f"{package.parent.parent / 'onnx'}); pass models_dir= a directory written by "
        "`slipmpc export`"
    )


def model_files(models_dir: str | Path, variant: str = "") -> tuple[str, Path, Path]:
    """``(mode, first, second)`` for a models directory: the split graphs if present, else the
    contract graphs.

    Raises:
        ModelFileError: neither set is complete; the message lists what is there.
    """
    suffix = variant_suffix(variant)
    root = Path(models_dir)
    if not root.is_dir():
        raise ModelFileError(f"models directory {str(root)!r} does not exist")
    for mode, names in (("split", SPLIT_FILES), ("contract", CONTRACT_FILES)):
        paths = [root / n.format(suffix=suffix) for n in names]
        if all(p.is_file() for p in paths):
            return mode, paths[0], paths[1]
    present = sorted(p.name for p in root.glob("*.onnx"))
    wanted = [n.format(suffix=suffix) for n in SPLIT_FILES + CONTRACT_FILES]
    raise ModelFileError(
        f"{str(root)!r} holds neither {wanted[:2]} nor {wanted[2:]} (found: {present or 'none'})"
    )


THRESHOLD_KEY = "slip_threshold_recall90"
"""ONNX metadata key of the operating threshold calibrated on validation data at training."""


def read_metadata(model: Path) -> dict[str, str]:
    """The ``metadata_props`` of an ONNX file (ModelFileError if onnxruntime cannot read it)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    try:
        session = ort.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises several types for unreadable files
        raise ModelFileError(f"model {model}: ONNX Runtime cannot load it: {e}") from e
    return dict(session.get_modelmeta().custom_metadata_map)


def ensure_one_export(models: list[Path]) -> dict[Path, dict[str, str]]:
    """Each model's metadata; ModelFileError unless ``models`` carry the same
    :data:`MODEL_ID_KEY` (graphs written before the key existed carry none; if none of them
    does, there is nothing to compare).

    A directory can hold graphs of two exports: an int8 graph quantised from earlier models,
    split graphs left by an export with more extras. Combined, the encoder's state would feed
    another model's rollout, and the threshold would come from the wrong one."""
    metas = {m: read_metadata(m) for m in models}
    ids = {m: meta.get(MODEL_ID_KEY) for m, meta in metas.items()}
    if len(set(ids.values())) > 1:
        listed = ", ".join(f"{m.name}: {i or 'none'}" for m, i in ids.items())
        raise ModelFileError(
            f"the model files in {str(models[0].parent)!r} come from different exports "
            f"(model ids {listed}); export them again into one directory (`slipmpc export`, "
            "then `slipmpc quantize` for int8)"
        )
    return metas


def slip_threshold(model: Path, meta: dict[str, str] | None = None) -> float | None:
    """The calibrated slip threshold stored in ``model``'s metadata, if any.

    Training picks the largest threshold whose "slip anywhere in the horizon" recall on the
    validation split reaches 0.9 (the conservative operating point the paper asks for);
    ``from_pretrained`` uses it unless ``threshold=`` is given. ``meta``: the model's
    metadata if already read.
    """
    value = (read_metadata(model) if meta is None else meta).get(THRESHOLD_KEY)
    if value is None:
        return None
    try:
        threshold = float(value)
    except ValueError as e:
        raise ModelFileError(
            f"model {model}: metadata {THRESHOLD_KEY}={value!r} is not a number"
        ) from e
    if not 0.0 < threshold <= 1.0:
        raise ModelFileError(f"model {model}: metadata {THRESHOLD_KEY}={threshold} not in (0, 1]")
    return threshold


def with_calibrated_threshold(
    config: dict[str, Any], model: Path, meta: dict[str, str] | None = None
) -> dict[str, Any]:
    """``config`` with ``threshold`` from ``model``'s metadata unless it is already set."""
    if "threshold" in config:
        return config
    calibrated = slip_threshold(model, meta)
    return config if calibrated is None else {**config, "threshold": calibrated}


class ProactiveController:
    """Receding-horizon proactive slip controller (Rust core, ONNX Runtime inference).

    At each control step the forward model predicts slip over the horizon for the reference
    twists; if any step is predicted to slip, a feasibility-first iCEM search bends the
    reference (Gaussian-basis residuals in spherical coordinates, projected onto the
    acceleration bounds) by the least amount for which no slip is predicted.

    Create it with :meth:`from_pretrained`.
    """

    def __init__(self, core: ControllerCore, models: tuple[Path, ...]) -> None:
        self._core = core
        self.models = models
        """The model files in use: the two the search runs, then the fused graph when the
        fp32 fast path checks the reference with it."""

    @classmethod
    def from_pretrained(
        cls,
        models_dir: str | Path | None = None,
        threads: int = 1,
        variant: str = "",
        precision: str = "fp32",
        **config: Any,
    ) -> ProactiveController:
        """Load the shipped models (``models_dir=None``) or those of ``models_dir``.

        Args:
            models_dir: directory with ``actp_encode.onnx`` + ``actp_rollout_slip.onnx``
                (preferred) or ``actp.onnx`` + ``slip_classifier.onnx``.
            threads: ONNX Runtime intra-op threads (1 leaves a core to the simulation).
            variant: ``""`` (paper-size models) or ``"small"`` (``*_small.onnx``).
            precision: ``"fp32"`` or ``"int8"``: candidates are rolled out by the int8 graph
                ``actp_rollout_slip{_variant}_int8.onnx`` (a full optimisation about 2x faster
                with the paper-size models; its accuracy cost is in the model card); the
                context encoder stays fp32.
            **config: optimiser settings, see :attr:`config` for the keys and defaults
                (``samples``, ``iterations``, ``elites``, ``threshold``, ``lower``/``upper``
                per-step twist change bounds, ``seed``, ...). ``threshold`` defaults to the
                calibrated value in the models' metadata (:func:`slip_threshold`), else 0.5.

        Raises:
            ModelFileError: models missing or not honouring the I/O contract.
            OnnxRuntimeError: the onnxruntime library is missing or too old.
            ParameterError: an unknown or out-of-range config key.
        """
        if precision not in PRECISIONS:
            raise ParameterError(f"unknown precision {precision!r}; valid precisions: {PRECISIONS}")
        root = default_models_dir() if models_dir is None else Path(models_dir)
        mode, first, second = model_files(root, variant)
        fused: Path | None = root / f"actp_slip{variant_suffix(variant)}.onnx"
        if precision == "int8":
            if mode != "split":
                wanted = [n.format(suffix=variant_suffix(variant)) for n in SPLIT_FILES]
                raise ModelFileError(
                    f"precision 'int8' needs the split graphs {wanted} in {str(root)!r}"
                )
            # The fast path then checks the reference with encode + the int8 rollout at batch
            # 1, which is faster than the float fused graph.
            second, fused = int8_rollout(root, variant), None
        checks = [fused] if mode == "split" and fused is not None and fused.is_file() else []
        metas = ensure_one_export([first, second, *checks])  # read once, used twice
        config = with_calibrated_threshold(config, second, metas[second])
        core = ControllerCore(
            str(onnxruntime_library()),
            mode,
            str(first),
            str(second),
            threads,
            config,
            str(checks[0]) if checks else None,
        )
        return cls(core, (first, second, *checks))

    @property
    def mode(self) -> str:
        """``"split"`` (context encoded once per step) or ``"contract"``."""
        return self._core.mode

    @property
    def config(self) -> dict[str, Any]:
        """The optimiser settings in force."""
        return dict(self._core.config)

    def step(
        self,
        tactile_context: npt.ArrayLike,
        robot_context: npt.ArrayLike,
        reference: npt.ArrayLike,
        observed: npt.ArrayLike,
    ) -> StepResult:
        """One control step (releases the GIL while it runs).

        Args:
            tactile_context: [10, 48] last tactile frames, oldest first (sensor units).
            robot_context: [10, 6] measured hand twists at those frames (m/s, rad/s).
            reference: [horizon, 6] reference twists from now on.
            observed: [6] the current measured hand twist.

        Returns:
            A :class:`StepResult` with ``command`` [6], ``plan`` [horizon, 6], ``slip_prob``
            [horizon], ``rov``, ``iterations``, ``evaluations``, ``feasible``, ``optimised``
            and ``elapsed_ms``.
        """
        return self._core.step(tactile_context, robot_context, reference, observed)

    def reset(self) -> None:
        """Forget the warm start and re-seed the sampler (between trials)."""
        self._core.reset()

    def __repr__(self) -> str:
        names = sorted({p.name for p in self.models})
        return f"{type(self).__name__}(mode={self.mode!r}, models={names})"


class ReactiveTrajectoryController(ProactiveController):
    """Reactive trajectory modulation (the baseline of the paper's Table 1 comparison).

    Slip is detected by the classifier on the *current* frames only, with no forward
    prediction; once it is detected the same optimiser bends the reference by the least
    amount that halves the hand's acceleration (see the Rust ``ReactiveSlipModel``), so it
    reacts only after onset. Without detected slip the reference is executed unmodified.
    """

    @classmethod
    def from_pretrained(
        cls,
        models_dir: str | Path | None = None,
        threads: int = 1,
        variant: str = "",
        **config: Any,
    ) -> ReactiveTrajectoryController:
        """Load ``slip_classifier{_variant}.onnx`` from ``models_dir`` (default: shipped).

        Accepts the same ``config`` keys as :meth:`ProactiveController.from_pretrained`.
        """
        suffix = variant_suffix(variant)
        root = default_models_dir() if models_dir is None else Path(models_dir)
        classifier = root / f"slip_classifier{suffix}.onnx"
        if classifier.is_file():
            config = with_calibrated_threshold(config, classifier)
        core = ControllerCore(
            str(onnxruntime_library()),
            "reactive",
            str(classifier),
            str(classifier),
            threads,
            config,
        )
        return cls(core, (classifier, classifier))


__all__ = [
    "INT8_ROLLOUT_FILE",
    "PRECISIONS",
    "ProactiveController",
    "ReactiveTrajectoryController",
    "StepResult",
    "default_models_dir",
    "int8_rollout",
    "model_files",
    "variant_suffix",
]
