"""Torch modules back from exported contract graphs (``actp.onnx``, ``slip_classifier.onnx``;
``*_small.onnx`` for the small variant).

The shipped models travel as ONNX only; this rebuilds the :class:`ACTP` and
:class:`SlipClassifier` they were exported from, so they can be re-exported in another form
(the int8 graph of :mod:`slipmpc.models.quantize`) or fine-tuned without the original
checkpoints. The import is checked: the rebuilt modules must reproduce the graphs' outputs to
:data:`slipmpc.models.parity.PARITY_TOL`, else :class:`ModelFileError`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from slipmpc import model_files as mf
from slipmpc.model_files import ModelFileError, load_session

from .actp import ACTP, ACTPConfig
from .classifier import ClassifierConfig, SlipClassifier

# ONNX LSTM gate blocks are (i, o, f, c); torch's are (i, f, g=c, o).
_ONNX_TO_TORCH_GATES = (0, 2, 3, 1)


def _read(path: Path) -> tuple[Any, dict[str, np.ndarray], dict[str, str]]:
    import onnx
    from onnx import numpy_helper

    if not path.is_file():
        raise ModelFileError(f"model file {str(path)!r} does not exist")
    try:
        model = onnx.load(str(path))
    except Exception as e:  # onnx raises several types for unreadable files
        raise ModelFileError(f"model {path}: not a readable ONNX file: {e}") from e
    inits = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    meta = {p.key: p.value for p in model.metadata_props}
    return model.graph, inits, meta


def _lstm_weights(graph: Any, inits: dict[str, np.ndarray]) -> dict[int, tuple[np.ndarray, ...]]:
    """Input size → (W [4H, in], R [4H, H], B_ih [4H], B_hh [4H]) in torch gate order."""
    found: dict[int, tuple[np.ndarray, ...]] = {}
    for node in graph.node:
        if node.op_type != "LSTM" or len(node.input) < 4:
            continue
        if not all(node.input[k] in inits for k in (1, 2, 3)):
            continue  # weights computed in the graph, or no bias: not a graph we wrote
        w, r, b = (inits[node.input[k]][0] for k in (1, 2, 3))
        h = r.shape[1]

        def reorder(x: np.ndarray, h: int = h) -> np.ndarray:
            return np.concatenate([x[k * h : (k + 1) * h] for k in _ONNX_TO_TORCH_GATES])

        found[w.shape[1]] = (reorder(w), reorder(r), reorder(b[: 4 * h]), reorder(b[4 * h :]))
    return found


def _fill(
    module: nn.Module,
    path: Path,
    inits: dict[str, np.ndarray],
    lstms: dict[int, tuple[np.ndarray, ...]],
) -> None:
    """Copy initializers into ``module``'s parameters and buffers (by name, else by shape)."""
    names = set(module.state_dict())
    # Unnamed 2-D initializers: weights of Linear layers exported as MatMul (transposed).
    matmul = [v for k, v in inits.items() if v.ndim == 2 and k not in names]
    state = {}
    for name, value in module.state_dict().items():
        layer, _, kind = name.rpartition(".")
        sub = module.get_submodule(layer) if layer else module
        if isinstance(sub, nn.LSTM):
            size = sub.input_size
            if size not in lstms:
                raise ModelFileError(f"model {path}: no LSTM with input size {size} in the graph")
            w, r, bi, bh = lstms[size]
            got = {"weight_ih_l0": w, "weight_hh_l0": r, "bias_ih_l0": bi, "bias_hh_l0": bh}[kind]
        elif name in inits:
            got = inits[name]
        else:
            # Linear layers applied to 3-D inputs export as MatMul with the transposed weight.
            shaped = [m for m in matmul if m.shape == tuple(value.shape)[::-1]]
            if kind != "weight" or len(shaped) != 1:
                raise ModelFileError(
                    f"model {path}: cannot find {name} {list(value.shape)} among its "
                    f"initializers {sorted(inits)}"
                )
            got = shaped[0].T
        if tuple(got.shape) != tuple(value.shape):
            raise ModelFileError(
                f"model {path}: {name} has shape {list(got.shape)}, expected {list(value.shape)}"
            )
        state[name] = torch.from_numpy(np.array(got)).to(value.dtype)  # a writable copy
    module.load_state_dict(state)


def _check(module: nn.Module, path: Path, kind: str, feeds: dict[str, np.ndarray]) -> float:
    """Max abs difference between the graph at ``path`` and ``module`` on ``feeds``."""
    got = load_session(path, kind).run(None, feeds)
    with torch.no_grad():
        want = module(*(torch.from_numpy(v) for v in feeds.values()))
    return float(np.max(np.abs(got[0] - want.numpy())))


def import_models(
    models_dir: str | Path, variant: str = mf.DEFAULT_VARIANT
) -> tuple[ACTP, SlipClassifier, dict[str, str]]:
    """Rebuild the torch ACTP and classifier of ``variant``'s contract graphs in ``models_dir``,
    with the classifier graph's metadata.

    Raises:
        ModelFileError: a file is missing or unreadable, a tensor is missing, or the rebuilt
            modules do not reproduce the graphs.
    """
    from .parity import PARITY_TOL, example_inputs

    root = Path(models_dir)
    actp_path = root / mf.file_name("actp", variant)
    clf_path = root / mf.file_name("slip_classifier", variant)
    graph, inits, _ = _read(actp_path)
    lstms = _lstm_weights(graph, inits)
    tactile_dim = int(inits["tactile_center"].shape[0]) if "tactile_center" in inits else 48
    if tactile_dim not in lstms or "fc1.weight" not in inits or "fc0.bias" not in inits:
        raise ModelFileError(f"model {actp_path}: not an ACTP graph written by slipmpc export")
    hidden = lstms[tactile_dim][1].shape[1]
    base = ACTPConfig(
        tactile_dim=tactile_dim,
        hidden=hidden,
        action_embed=int(inits["fc0.bias"].shape[0]),
        fc1_out=int(inits["fc1.weight"].shape[0]),
    )
    rng = np.random.default_rng(0)
    errors: dict[bool, float] = {}
    actp: ACTP | None = None
    # Whether the head is residual is not visible in the weights: the graph decides.
    for residual in (False, True):
        candidate = ACTP(replace(base, residual=residual)).eval()
        _fill(candidate, actp_path, inits, lstms)
        feeds = example_inputs(candidate, 3, rng)
        errors[residual] = _check(candidate, actp_path, "actp", feeds)
        if errors[residual] <= PARITY_TOL:
            actp = candidate
            break
    if actp is None:
        raise ModelFileError(
            f"model {actp_path}: rebuilt ACTP does not reproduce the graph (max abs error "
            f"{min(errors.values()):.3g} > {PARITY_TOL})"
        )

    graph, inits, meta = _read(clf_path)
    lstms = _lstm_weights(graph, inits)
    if "feature_index" not in inits or "fc1.bias" not in inits or len(lstms) != 1:
        raise ModelFileError(f"model {clf_path}: not a slip classifier written by slipmpc export")
    recurrent = next(iter(lstms.values()))[1]
    clf = SlipClassifier(
        ClassifierConfig(
            tactile_dim=tactile_dim,
            hidden=recurrent.shape[1],
            fc_hidden=int(inits["fc1.bias"].shape[0]),
            feature_index=[int(i) for i in inits["feature_index"]],
        )
    ).eval()
    _fill(clf, clf_path, inits, lstms)
    tactile = example_inputs(actp, 3, rng)["tactile_context"]
    err = _check(clf, clf_path, "slip_classifier", {"tactile": tactile})
    if err > PARITY_TOL:
        raise ModelFileError(
            f"model {clf_path}: rebuilt classifier does not reproduce the graph (max abs error "
            f"{err:.3g} > {PARITY_TOL})"
        )
    return actp, clf, meta
