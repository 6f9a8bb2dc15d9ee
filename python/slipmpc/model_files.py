"""The model files' contract: names, variants, metadata, and loading them with ONNX Runtime.

Training writes these files (``slipmpc export``, ``slipmpc quantize``), the controllers read them;
both take every name and key from here. Imports neither torch nor MuJoCo.

Graphs (docs/DESIGN.md §4), batch ``B`` (and ``T``) dynamic, float32 throughout, raw sensor units
in and out (the normalisation is inside the graphs):

==============================  ==============================================  ==================
file (variant ``paper``)        inputs                                          outputs
==============================  ==============================================  ==================
``actp.onnx``                   ``tactile_context`` [B,10,48],                  ``tactile_pred``
                                ``robot_context`` [B,10,6], ``actions`` [B,10,6]  [B,10,48]
``slip_classifier.onnx``        ``tactile`` [B,T,48]                            ``slip_prob`` [B,T]
``actp_slip.onnx`` (extra)      as ``actp.onnx``                                ``tactile_pred``,
                                                                                ``slip_prob`` [B,10]
``actp_encode.onnx``            ``tactile_context``, ``robot_context``          the six state
                                                                                tensors below
``actp_rollout.onnx``           the six state tensors (batch 1 or N),           ``tactile_pred``
                                ``actions`` [N,10,6]                            [N,10,48]
``actp_rollout_slip.onnx``      as ``actp_rollout.onnx``                        ``tactile_pred``,
                                                                                ``slip_prob`` [N,10]
``actp_rollout_slip_int8.onnx`` as ``actp_rollout_slip.onnx`` (int8 weights)    as it
``actp_rollout_slip_ensemble``  as ``actp_rollout.onnx``                        ``tactile_pred``,
``.onnx`` (ensemble)                                                            ``slip_members``
                                                                                [N,K,10]
``actp_ensemble.onnx``          as ``actp.onnx``                                ``tactile_pred``,
                                                                                ``slip_members``
                                                                                [B,K,10]
``actp_rollout_slip_ensemble``  as ``actp_rollout_slip_ensemble.onnx``          as it
``_int8.onnx``                  (int8 weights)
==============================  ==============================================  ==================

State tensors (opaque, normalised units): ``lstm1_h``, ``lstm1_c``, ``lstm2_h``, ``lstm2_c``
[B, hidden], ``last_tactile`` [B, 48], ``robot_state`` [B, 6]. The ``small`` variant's files carry
the suffix ``_small`` (``actp_small.onnx``, ...).

The ensemble graphs (``slipmpc train-ensemble``, then ``slipmpc export``) give each of the K
members' slip probability per step, ``slip_members`` [N, K, 10] (float32 in (0, 1)); the
controller bounds ``mean + κ·std`` over the members (:func:`ensemble_bound`, population std),
with κ (:data:`ENSEMBLE_KAPPA_KEY`) and the bound's threshold (:data:`THRESHOLD_KEY`) in the
graph's metadata. They carry the :data:`MODEL_ID_KEY` of the export they belong with.

Every graph carries a weight stamp (:data:`STAMP_KEY`): the SHA-256 of the file as serialised
without that entry, which the compiled core recomputes from the file alone (no torch, no
``onnx``; ``rust/model_file.rs``). Export and quantize write it (:func:`stamp_file`); every
loader here and in the controllers checks it, with the graph's kind (:data:`KIND_KEY`),
precision (:data:`PRECISION_KEY`), the controller's horizon (:data:`HORIZON_KEY`) and finite
weights, before ONNX Runtime is given the checked bytes (:func:`read_model`). Graphs without a
stamp (written before it existed) are refused: nothing could tell them from corrupted ones.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from slipmpc._core import (
    DEFAULT_SLIP_THRESHOLD,
    HORIZON_KEY,
    KIND_KEY,
    PRECISION_KEY,
    STAMP_KEY,
    STATE_NAMES,
    InputError,
    ModelFileError,
    ParameterError,
    ShapeError,
    read_model_file,
    stamped_model,
)

VARIANTS: tuple[str, ...] = ("paper", "small")
"""Model variants: ``paper`` (hidden 200, the paper's size) and ``small`` (hidden 64)."""
DEFAULT_VARIANT = "paper"
PRECISIONS: tuple[str, ...] = ("fp32", "int8")
"""Rollout graph precisions: ``fp32`` (``actp_rollout_slip``) or ``int8``
(``actp_rollout_slip_int8``)."""

GRAPH_IO: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "actp": (("tactile_context", "robot_context", "actions"), ("tactile_pred",)),
    "slip_classifier": (("tactile",), ("slip_prob",)),
    "actp_slip": (("tactile_context", "robot_context", "actions"), ("tactile_pred", "slip_prob")),
    "actp_encode": (("tactile_context", "robot_context"), STATE_NAMES),
    "actp_rollout": ((*STATE_NAMES, "actions"), ("tactile_pred",)),
    "actp_rollout_slip": ((*STATE_NAMES, "actions"), ("tactile_pred", "slip_prob")),
    "actp_rollout_slip_int8": ((*STATE_NAMES, "actions"), ("tactile_pred", "slip_prob")),
    "actp_rollout_slip_ensemble": ((*STATE_NAMES, "actions"), ("tactile_pred", "slip_members")),
    "actp_ensemble": (
        ("tactile_context", "robot_context", "actions"),
        ("tactile_pred", "slip_members"),
    ),
    "actp_rollout_slip_ensemble_int8": (
        (*STATE_NAMES, "actions"),
        ("tactile_pred", "slip_members"),
    ),
}
"""Input and output names of each graph kind; a kind is also its file stem."""
CONTRACT_KINDS: tuple[str, str] = ("actp", "slip_classifier")
"""The docs/DESIGN.md §4 graphs every export writes."""
SPLIT_KINDS: tuple[str, str] = ("actp_encode", "actp_rollout_slip")
"""The context encoder and the rollout + classifier graph (fast: context encoded once)."""
FUSED_KIND = "actp_slip"
"""ACTP and the classifier in one graph: the fp32 controller's fast-path check."""
INT8_KIND = "actp_rollout_slip_int8"
"""The int8 rollout + classifier graph, written by ``slipmpc quantize``."""
EXTRA_KINDS: tuple[str, ...] = (*SPLIT_KINDS, "actp_rollout", FUSED_KIND)
"""Graphs ``slipmpc export`` writes beside the contract ones unless ``--no-extras``."""
ENSEMBLE_KIND = "actp_rollout_slip_ensemble"
"""The rollout + slip-ensemble graph (state batch 1 or N, ``slip_members`` [N, K, h])."""
ENSEMBLE_CONTRACT_KIND = "actp_ensemble"
"""ACTP + slip ensemble from the contract inputs (for evaluation)."""
ENSEMBLE_INT8_KIND = "actp_rollout_slip_ensemble_int8"
"""The int8 rollout + slip-ensemble graph, written by ``slipmpc quantize``."""
ENSEMBLE_KINDS: tuple[str, ...] = (ENSEMBLE_KIND, ENSEMBLE_CONTRACT_KIND, ENSEMBLE_INT8_KIND)
"""The ensemble graphs (``slipmpc export`` writes the first two when the run has an
``ensemble.pt``, ``slipmpc quantize`` the int8 one)."""

MODEL_ID_KEY = "slipmpc_model_id"
"""Metadata key: a hash of the torch weights every graph of one export was made from (says
which export a graph belongs to; it cannot be recomputed from a graph, :data:`STAMP_KEY` can)."""
# KIND_KEY ("slipmpc_kind": the graph's kind, a key of GRAPH_IO), PRECISION_KEY ("precision":
# "fp32" or "int8"), HORIZON_KEY ("horizon") and STAMP_KEY ("slipmpc_sha256") come from the
# compiled core, which checks them.
THRESHOLD_KEY = "slip_threshold_recall90"
"""Metadata key: the operating threshold calibrated on validation data at training (in the
ensemble graphs: of the bound ``mean + κ·std`` at their :data:`ENSEMBLE_KAPPA_KEY`)."""
ENSEMBLE_MEMBERS_KEY = "ensemble_members"
"""Metadata key of the ensemble graphs: K, the number of members (``slip_members`` [N, K, h])."""
ENSEMBLE_KAPPA_KEY = "ensemble_kappa"
"""Metadata key of the ensemble graphs: the κ of the bound :data:`THRESHOLD_KEY` belongs to."""
ENSEMBLE_THRESHOLDS_KEY = "ensemble_thresholds_by_kappa"
"""Metadata key of the ensemble graphs: JSON ``{κ: threshold}`` calibrated like
:data:`THRESHOLD_KEY` for other κ."""


def variant_suffix(variant: str) -> str:
    """File-stem suffix of a model variant (``""`` or ``"_small"``); ModelFileError lists the
    valid variants."""
    if variant not in VARIANTS:
        raise ModelFileError(f"unknown model variant {variant!r}; valid variants: {VARIANTS}")
    return "" if variant == DEFAULT_VARIANT else f"_{variant}"


def file_name(kind: str, variant: str = DEFAULT_VARIANT) -> str:
    """File name of graph ``kind`` in ``variant`` (``file_name("actp", "small")`` is
    ``actp_small.onnx``; the int8 rollout is ``actp_rollout_slip_small_int8.onnx``)."""
    if kind not in GRAPH_IO:
        raise InputError(f"unknown graph kind {kind!r}; expected one of {sorted(GRAPH_IO)}")
    suffix = variant_suffix(variant)
    if kind == INT8_KIND:
        return f"actp_rollout_slip{suffix}_int8.onnx"
    if kind == ENSEMBLE_INT8_KIND:
        return f"{ENSEMBLE_KIND}{suffix}_int8.onnx"
    return f"{kind}{suffix}.onnx"


def default_models_dir() -> Path:
    """Where the shipped models are: inside the installed package, else the checkout's onnx/."""
    package = Path(__file__).resolve().parent
    for candidate in (package / "onnx", package.parent.parent / "onnx"):
        if candidate.is_dir():
            return candidate
    raise ModelFileError(
        f"no shipped models found (looked in {package / 'onnx'} and "
        f"{package.parent.parent / 'onnx'}); pass models_dir= a directory written by "
        "`slipmpc export`"
    )


def models_dir_or_default(models_dir: str | Path | None) -> Path:
    """``models_dir`` as a path, or the shipped models' directory for None.

    Raises:
        ModelFileError: an empty string (which ``Path`` would take for the current directory).
    """
    if models_dir is None:
        return default_models_dir()
    if not isinstance(models_dir, str | os.PathLike) or isinstance(models_dir, bytes):
        raise ModelFileError(
            f"models_dir must be a directory path (str or os.PathLike) or None for the shipped "
            f"models, got {type(models_dir).__name__} {models_dir!r}"
        )
    if isinstance(models_dir, str) and not models_dir.strip():
        raise ModelFileError(
            "models_dir is empty; give a directory ('.' for this one), or None for the shipped "
            "models"
        )
    return Path(models_dir)


def controller_files(root: Path, variant: str = DEFAULT_VARIANT) -> tuple[str, Path, Path]:
    """``(mode, first, second)`` for the proactive controller: the split graphs if present
    (``"split"``), else the contract graphs (``"contract"``).

    Raises:
        ModelFileError: neither set is complete; the message lists what is there.
    """
    if not root.is_dir():
        what = "is not a directory" if root.exists() else "does not exist"
        raise ModelFileError(f"models directory {str(root)!r} {what}")
    for mode, kinds in (("split", SPLIT_KINDS), ("contract", CONTRACT_KINDS)):
        paths = [root / file_name(k, variant) for k in kinds]
        if all(_present(p) for p in paths):
            return mode, paths[0], paths[1]
    present = sorted(p.name for p in root.glob("*.onnx"))
    wanted = [file_name(k, variant) for k in SPLIT_KINDS + CONTRACT_KINDS]
    raise ModelFileError(
        f"{str(root)!r} holds neither {wanted[:2]} nor {wanted[2:]} (found: {present or 'none'})"
    )


def _present(path: Path) -> bool:
    """Whether the model file ``path`` is there (False: absent, so the defaults fall back).

    Raises:
        ModelFileError: something is there that is not a file (a directory, a dangling link):
            a broken model, which must not quietly switch the controller to other graphs.
    """
    if path.is_file():
        return True
    if not path.exists() and not path.is_symlink():
        return False
    what = "a link to nothing" if path.is_symlink() and not path.exists() else "not a file"
    raise ModelFileError(
        f"model file {str(path)!r} is {what}: put the model there or remove the entry"
    )


def _holds(root: Path, variant: str, *kinds: str) -> bool:
    """Whether ``root`` holds the graph of every one of ``kinds`` for ``variant``."""
    return all(_present(root / file_name(k, variant)) for k in kinds)


def default_precision(root: Path, variant: str = DEFAULT_VARIANT) -> str:
    """The proactive controller's rollout precision when none is asked for: ``"int8"`` when
    ``root`` holds the variant's int8 rollout graph beside its split graphs (the shipped
    paper-size models), else ``"fp32"``. In closed loop int8 costs nothing measurable and halves
    a full optimisation (docs/performance.md)."""
    return "int8" if _holds(root, variant, *SPLIT_KINDS, INT8_KIND) else "fp32"


def default_ensemble(root: Path, variant: str = DEFAULT_VARIANT, precision: str = "fp32") -> bool:
    """Whether the proactive controller scores plans with the slip ensemble when not told:
    when ``root`` holds the variant's split graphs and its rollout + slip-ensemble graph of
    ``precision`` (the shipped paper-size models). On the training objects the ensemble's
    bound turns the objects less than the single classifier at the same slip
    (docs/results/tuning/)."""
    kind = ENSEMBLE_KIND if precision == "fp32" else ENSEMBLE_INT8_KIND
    return _holds(root, variant, *SPLIT_KINDS, kind)


def resolve_precision_and_ensemble(
    root: Path, variant: str, precision: str | None, ensemble: bool | None
) -> tuple[str, bool]:
    """The rollout precision and whether plans are scored by the slip ensemble, as a proactive
    controller over ``root`` runs them: the given ones, or where None
    :func:`default_precision` and :func:`default_ensemble` (in that precision)."""
    if precision is None:
        precision = default_precision(root, variant)
    if ensemble is None:
        ensemble = default_ensemble(root, variant, precision)
    return precision, ensemble


def int8_rollout(root: Path, variant: str = DEFAULT_VARIANT) -> Path:
    """The int8 rollout graph of ``variant`` in ``root``; ModelFileError if it is absent."""
    path = root / file_name(INT8_KIND, variant)
    if not path.is_file():
        present = sorted(p.name for p in root.glob("*.onnx")) if root.is_dir() else []
        hint = "" if variant == DEFAULT_VARIANT else f" --variant {variant}"
        raise ModelFileError(
            f"precision 'int8' needs {path.name} in {str(root)!r} (write it with `slipmpc "
            f"quantize --models {root}{hint}`); found: {present or 'none'}"
        )
    return path


def ensemble_rollout(root: Path, variant: str = DEFAULT_VARIANT, precision: str = "fp32") -> Path:
    """The rollout + slip-ensemble graph of ``variant`` and ``precision`` (``fp32`` or
    ``int8``) in ``root``; ModelFileError (saying how to write it) if it is absent."""
    if precision not in PRECISIONS:
        raise InputError(f"unknown precision {precision!r}; valid precisions: {PRECISIONS}")
    kind = ENSEMBLE_KIND if precision == "fp32" else ENSEMBLE_INT8_KIND
    path = root / file_name(kind, variant)
    if not path.is_file():
        present = sorted(p.name for p in root.glob("*.onnx")) if root.is_dir() else []
        hint = "" if variant == DEFAULT_VARIANT else f" --variant {variant}"
        how = (
            "`slipmpc train-ensemble --run RUN --data DATA.h5`, then `slipmpc export --run RUN"
            f" --out {root}{hint}`"
        )
        if precision == "int8":
            how += f", then `slipmpc quantize --models {root}{hint}`"
        raise ModelFileError(
            f"the slip ensemble ({precision}) needs {path.name} in {str(root)!r} (write it with "
            f"{how}); found: {present or 'none'}"
        )
    return path


def ensemble_bound(slip_members: npt.ArrayLike, kappa: float = 1.0) -> npt.NDArray[np.float32]:
    """The bound a controller constrains: ``mean + κ·std`` over the members.

    Args:
        slip_members: [N, K, T] member probabilities (the ensemble graphs' output).
        kappa: κ ≥ 0 (the graphs' :data:`ENSEMBLE_KAPPA_KEY`; 0 = the mean alone).

    Returns:
        [N, T] float32: per step the members' mean plus κ times their population standard
        deviation (ddof 0; may exceed 1).
    """
    p = np.asarray(slip_members, dtype=np.float32)
    if p.ndim != 3 or p.shape[1] < 1:
        raise ShapeError(f"slip_members must have shape [N, K, T] with K >= 1, got {list(p.shape)}")
    if not (np.isfinite(kappa) and kappa >= 0):
        raise InputError(f"kappa must be a finite number >= 0, got {kappa}")
    mean: npt.NDArray[np.float32] = p.mean(axis=1)
    if kappa == 0:
        return mean
    std: npt.NDArray[np.float32] = p.std(axis=1)
    return (mean + np.float32(kappa) * std).astype(np.float32)


def ensemble_thresholds(
    meta: Mapping[str, str], source: str | Path = "model"
) -> dict[float, float]:
    """``{κ: threshold}`` calibrated for the ensemble's bound at several κ (empty if the graph
    carries none); ModelFileError if the entry is not such a JSON object."""
    import json

    text = meta.get(ENSEMBLE_THRESHOLDS_KEY)
    if text is None:
        return {}
    try:
        table = {float(k): float(v) for k, v in json.loads(text).items()}
    except (ValueError, AttributeError, TypeError) as e:
        raise ModelFileError(f"model {source}: bad {ENSEMBLE_THRESHOLDS_KEY} ({e})") from e
    if not all(0.0 < v <= 1.0 and k >= 0.0 for k, v in table.items()):
        raise ModelFileError(f"model {source}: {ENSEMBLE_THRESHOLDS_KEY} outside (0, 1]: {table}")
    return table


def ensemble_info(meta: Mapping[str, str], source: str | Path = "model") -> tuple[int, float]:
    """``(K, κ)`` from an ensemble graph's metadata (:data:`ENSEMBLE_MEMBERS_KEY`,
    :data:`ENSEMBLE_KAPPA_KEY`).

    Raises:
        ModelFileError: a key is missing or not a valid number (K ≥ 1, κ ≥ 0).
    """
    try:
        members = int(meta[ENSEMBLE_MEMBERS_KEY])
        kappa = float(meta[ENSEMBLE_KAPPA_KEY])
    except KeyError as e:
        raise ModelFileError(f"model {source}: not an ensemble graph (no metadata {e})") from e
    except ValueError as e:
        raise ModelFileError(f"model {source}: bad ensemble metadata ({e})") from e
    if members < 1 or not (np.isfinite(kappa) and kappa >= 0):
        raise ModelFileError(
            f"model {source}: {ENSEMBLE_MEMBERS_KEY}={members} must be >= 1 and "
            f"{ENSEMBLE_KAPPA_KEY}={kappa} >= 0"
        )
    return members, kappa


def read_model(
    path: str | Path, kind: str, horizon: int | None = None
) -> tuple[bytes, dict[str, str]]:
    """The bytes and metadata of model file ``path``, checked as a graph of ``kind``.

    Checked (by the compiled core): the file is a regular ONNX file, its weight stamp
    (:data:`STAMP_KEY`) matches its bytes, its :data:`KIND_KEY` is ``kind``, its
    :data:`PRECISION_KEY` is ``kind``'s, its :data:`HORIZON_KEY` is ``horizon`` (when given),
    every initializer is finite and none lives in an external file. Load the returned bytes
    (``onnxruntime.InferenceSession(data)``), not the path again: they are what was checked.

    Raises:
        ModelFileError: any of those fails; the message names the file and what mismatched.
        ParameterError: ``kind`` is not a graph kind, or the horizon differs from the file's.
    """
    return read_model_file(str(path), kind, horizon)


def stamp_file(path: str | Path) -> None:
    """Write the weight stamp (:data:`STAMP_KEY`) into the ONNX file ``path`` in place
    (atomically: a reader sees the old file or the stamped one). ``slipmpc export`` and
    ``slipmpc quantize`` call it on every graph they write; it refuses (ModelFileError) a
    graph with non-finite weights or external data."""
    p = Path(path)
    stamped = stamped_model(p.read_bytes(), str(p))
    partial = p.with_name(p.name + ".stamping")
    partial.write_bytes(stamped)
    partial.replace(p)


def read_metadata(model: Path, kind: str) -> dict[str, str]:
    """The ``metadata_props`` of model file ``model``, checked as a graph of ``kind``
    (:func:`read_model`; no ONNX Runtime session is made)."""
    return read_model(model, kind)[1]


def slip_threshold(meta: Mapping[str, str], source: str | Path = "model") -> float | None:
    """The calibrated slip threshold in a graph's metadata, or None if it carries none.

    Training picks the largest threshold whose "slip anywhere in the horizon" recall on the
    validation split reaches 0.9 (the conservative operating point the paper asks for); the
    controllers use it unless they are given a threshold.

    Raises:
        ModelFileError: the stored value is not a number in (0, 1].
    """
    value = meta.get(THRESHOLD_KEY)
    if value is None:
        return None
    try:
        threshold = float(value)
    except ValueError as e:
        raise ModelFileError(
            f"model {source}: metadata {THRESHOLD_KEY}={value!r} is not a number"
        ) from e
    if not 0.0 < threshold <= 1.0:
        raise ModelFileError(f"model {source}: metadata {THRESHOLD_KEY}={threshold} not in (0, 1]")
    return threshold


def threshold_or_default(meta: Mapping[str, str], source: str | Path = "model") -> float:
    """:func:`slip_threshold`, or :data:`DEFAULT_SLIP_THRESHOLD` for graphs without one."""
    calibrated = slip_threshold(meta, source)
    return DEFAULT_SLIP_THRESHOLD if calibrated is None else calibrated


def ensure_one_export(models: Mapping[Path, str]) -> dict[Path, dict[str, str]]:
    """Each model's metadata (``models`` maps each file to its kind, :func:`read_metadata`);
    ModelFileError unless they carry the same :data:`MODEL_ID_KEY`.

    A directory can hold graphs of two exports: an int8 graph quantised from earlier models,
    split graphs left by an export with more extras. Combined, the encoder's state would feed
    another model's rollout, and the threshold would come from the wrong one."""
    metas = {m: read_metadata(m, kind) for m, kind in models.items()}
    ids = {m: meta.get(MODEL_ID_KEY) for m, meta in metas.items()}
    if len(set(ids.values())) > 1:
        first = next(iter(models))
        listed = ", ".join(f"{m.name}: {i or 'none'}" for m, i in ids.items())
        raise ModelFileError(
            f"the model files in {str(first.parent)!r} come from different exports "
            f"(model ids {listed}); export them again into one directory (`slipmpc export`, "
            "then `slipmpc quantize` for int8)"
        )
    return metas


def load_session(path: str | Path, kind: str, threads: int = 1) -> Any:
    """Open an ONNX graph with onnxruntime and check its I/O names against :data:`GRAPH_IO`.

    Args:
        path: the ``.onnx`` file.
        kind: a key of :data:`GRAPH_IO` (``"actp"``, ``"slip_classifier"``, ...).
        threads: intra-op threads in [1, 64] (inter-op is 1, spinning off; ParameterError
            otherwise).

    Raises:
        ModelFileError: the file is missing, is not a valid ONNX model, fails the checks of
            :func:`read_model` (stamp, kind, precision, finite weights), or its inputs/outputs
            are not the expected ones.
    """
    import onnxruntime as ort

    if kind not in GRAPH_IO:
        raise InputError(f"unknown model kind {kind!r}; expected one of {sorted(GRAPH_IO)}")
    # onnxruntime reads 0 as "all cores" and True as 1: neither is what a caller meant.
    if (
        isinstance(threads, bool)
        or not isinstance(threads, int | np.integer)
        or not 1 <= threads <= 64
    ):
        raise ParameterError(f"threads: must be an integer in [1, 64], got {threads!r}")
    p = Path(path)
    data, _ = read_model(p, kind)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        sess = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types
        raise ModelFileError(
            f"{kind} model file {str(p)!r} is not a valid ONNX model ({type(e).__name__}: {e})"
        ) from e
    want_in, want_out = GRAPH_IO[kind]
    got_in = tuple(i.name for i in sess.get_inputs())
    got_out = tuple(o.name for o in sess.get_outputs())
    if got_in != want_in or got_out != want_out:
        raise ModelFileError(
            f"{kind} model file {str(p)!r} has inputs {list(got_in)} and outputs "
            f"{list(got_out)}; expected inputs {list(want_in)} and outputs {list(want_out)}"
        )
    return sess


def metadata(sess: Any) -> dict[str, str]:
    """The ``metadata_props`` of an open session (hidden sizes, data hash, threshold, ...)."""
    return dict(sess.get_modelmeta().custom_metadata_map)


def run(sess: Any, feeds: Mapping[str, npt.ArrayLike]) -> list[npt.NDArray[np.float32]]:
    """Run a session on float32 feeds, checking ranks and static dims first."""
    arrays: dict[str, npt.NDArray[np.float32]] = {}
    for inp in sess.get_inputs():
        if inp.name not in feeds:
            raise InputError(f"missing input {inp.name!r}")
        a = np.ascontiguousarray(feeds[inp.name], dtype=np.float32)
        shape = inp.shape
        ok = a.ndim == len(shape) and all(
            not isinstance(s, int) or s == d for s, d in zip(shape, a.shape, strict=True)
        )
        if not ok:
            want = "[" + ", ".join(str(s) if isinstance(s, int) else "*" for s in shape) + "]"
            raise ShapeError(f"input {inp.name!r} must have shape {want}, got {list(a.shape)}")
        arrays[inp.name] = a
    return list(sess.run(None, arrays))


def run_batched(
    sess: Any, feeds: Mapping[str, npt.NDArray[np.float32]], batch: int = 1024
) -> list[npt.NDArray[np.float32]]:
    """:func:`run` over the leading axis in chunks of ``batch`` rows, concatenated."""
    n = len(next(iter(feeds.values())))
    if n == 0:
        raise InputError("no rows to run")
    outs: list[list[npt.NDArray[np.float32]]] = []
    for i in range(0, n, batch):
        outs.append(run(sess, {k: v[i : i + batch] for k, v in feeds.items()}))
    return [np.concatenate([o[j] for o in outs]) for j in range(len(outs[0]))]


__all__ = [
    "CONTRACT_KINDS",
    "DEFAULT_SLIP_THRESHOLD",
    "DEFAULT_VARIANT",
    "ENSEMBLE_CONTRACT_KIND",
    "ENSEMBLE_INT8_KIND",
    "ENSEMBLE_KAPPA_KEY",
    "ENSEMBLE_KIND",
    "ENSEMBLE_KINDS",
    "ENSEMBLE_MEMBERS_KEY",
    "ENSEMBLE_THRESHOLDS_KEY",
    "EXTRA_KINDS",
    "FUSED_KIND",
    "GRAPH_IO",
    "HORIZON_KEY",
    "INT8_KIND",
    "KIND_KEY",
    "MODEL_ID_KEY",
    "PRECISIONS",
    "PRECISION_KEY",
    "SPLIT_KINDS",
    "STAMP_KEY",
    "STATE_NAMES",
    "THRESHOLD_KEY",
    "VARIANTS",
    "ModelFileError",
    "controller_files",
    "default_models_dir",
    "default_precision",
    "ensemble_bound",
    "ensemble_info",
    "ensemble_rollout",
    "ensemble_thresholds",
    "ensure_one_export",
    "file_name",
    "int8_rollout",
    "load_session",
    "metadata",
    "models_dir_or_default",
    "read_metadata",
    "read_model",
    "resolve_precision_and_ensemble",
    "run",
    "run_batched",
    "slip_threshold",
    "stamp_file",
    "threshold_or_default",
    "variant_suffix",
]
