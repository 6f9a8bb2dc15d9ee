"""int8 rollout graph: ``actp_rollout_slip_int8.onnx`` (``..._small_int8`` for small).

The controller's full optimisation is bound by the LSTM steps it rolls out for every
candidate. The int8 graph is the float rollout + classifier graph with its ``LSTM``,
``MatMul`` and ``Gemm`` nodes dynamically quantised (int8 weights with one scale per matrix,
activations quantised per call): ONNX Runtime runs each ``LSTM`` node as its fused
``DynamicQuantizeLSTM``, the gate arithmetic included, which is faster than spelling the cells
out as quantised GEMMs and float gates (fewer nodes at batch 1, no float gate nodes at 40) and
closer to the float model. The cost is accuracy, which :func:`export_int8_rollout` measures
against the float model on random inputs and, given data, on real windows: the slip
probabilities' error and how often the "slip anywhere in the horizon" decision at the
calibrated threshold changes.

    slipmpc quantize [--models DIR] [--variant small] [--data test.h5]

quantises shipped or exported models in place (their torch modules are rebuilt from the
contract graphs by :mod:`.onnx_import`). When the directory holds the slip-ensemble graph
``actp_rollout_slip_ensemble.onnx`` it also writes ``actp_rollout_slip_ensemble_int8.onnx``
(:func:`export_int8_ensemble`), with the same accuracy report for the members' probabilities
and the bound ``mean + κ·std``.
"""

from __future__ import annotations

import argparse
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from slipmpc import model_files as mf
from slipmpc.arguments import file_path, positive_int
from slipmpc.arguments import path as arg_path
from slipmpc.model_files import KIND_KEY, PRECISION_KEY, STAMP_KEY, STATE_NAMES
from slipmpc.result_files import check_distinct, check_output, to_json, write_json

from .actp import ACTP
from .classifier import SlipClassifier
from .ensemble import RolloutSlipEnsemble, SlipEnsemble
from .export import _export, _RolloutSlip, model_metadata
from .metrics import prf
from .parity import PARITY_TOL, example_inputs
from .windows import Windows


def _feeds(
    actp: ACTP, windows: Windows | None, rng: np.random.Generator
) -> list[dict[str, np.ndarray]]:
    """Rollout feeds (state batch N, actions [N, h, 6]) from random inputs and real windows."""
    sets = [example_inputs(actp, bs, rng) for bs in (1, 64)]
    if windows is not None and len(windows):
        sets.append(
            {
                "tactile_context": windows.tactile_context,
                "robot_context": windows.robot_context,
                "actions": windows.actions,
            }
        )
    out = []
    with torch.no_grad():
        for f in sets:
            state = actp.encode(
                torch.from_numpy(f["tactile_context"]), torch.from_numpy(f["robot_context"])
            )
            feeds = {n: s.numpy() for n, s in zip(STATE_NAMES, state, strict=True)}
            out.append({**feeds, "actions": f["actions"]})
    return out


def _slip_prob(sess: Any, feeds: dict[str, np.ndarray]) -> np.ndarray:
    # Batches of 256: the activations' int8 scale is per call, so the batch is part of the
    # measurement (the model card's figures are for 256).
    return mf.run_batched(sess, feeds, batch=256)[1]


def _untie_lstm_weights(model: Any) -> None:
    """Give every ``LSTM`` node its own copy of its weights ``W``, ``R``, ``B``.

    The unrolled rollout's steps read one LSTM's weights through ``Identity`` nodes, and ONNX
    Runtime's quantiser leaves an ``LSTM`` float unless its weights are initializers, which it
    then rewrites in place (3 of the 20 nodes were quantised without this);
    :func:`_share_equal_initializers` ties the quantised copies again.
    """
    import copy

    inits = {t.name: t for t in model.graph.initializer}
    producer = {o: n for n in model.graph.node for o in n.output}

    def source(name: str) -> str:
        while name not in inits and name in producer and producer[name].op_type == "Identity":
            name = producer[name].input[0]
        if name not in inits:
            raise mf.ModelFileError(
                f"an LSTM weight is computed, not stored ({name}): cannot quantise the graph"
            )
        return name

    copies = []
    for k, node in enumerate(model.graph.node):
        if node.op_type != "LSTM":
            continue
        for j in (1, 2, 3):  # W, R, B
            if j < len(node.input) and node.input[j]:
                t = copy.deepcopy(inits[source(node.input[j])])
                t.name = f"{t.name}__lstm{k}"
                copies.append(t)
                node.input[j] = t.name
    model.graph.initializer.extend(copies)


def _share_equal_initializers(model: Any) -> None:
    """Keep one of every set of initializers with equal type, shape and values, and drop the
    nodes and initializers nothing reads (the float weights the untied copies replaced)."""
    from onnx import AttributeProto, numpy_helper

    # Names read inside subgraphs (If, Loop, Scan) are not followed here; the rollout graphs
    # are unrolled and have none.
    subgraph = (AttributeProto.GRAPH, AttributeProto.GRAPHS)
    if any(a.type in subgraph for n in model.graph.node for a in n.attribute):
        raise mf.ModelFileError("cannot tie the weights of a graph with subgraphs")
    keep: dict[tuple[int, tuple[int, ...], bytes], str] = {}
    rename: dict[str, str] = {}
    for t in model.graph.initializer:
        key = (t.data_type, tuple(t.dims), numpy_helper.to_array(t).tobytes())
        rename[t.name] = keep.setdefault(key, t.name)
    kept = [t for t in model.graph.initializer if rename[t.name] == t.name]
    del model.graph.initializer[:]
    model.graph.initializer.extend(kept)
    for node in model.graph.node:
        for j, name in enumerate(node.input):
            node.input[j] = rename.get(name, name)
    graph_outputs = {o.name for o in model.graph.output}
    while True:
        read = {x for n in model.graph.node for x in n.input} | graph_outputs
        dead = [n for n in model.graph.node if not any(o in read for o in n.output)]
        if not dead:
            break
        for n in dead:
            model.graph.node.remove(n)
    unread = [t for t in model.graph.initializer if t.name not in read]
    for t in unread:
        model.graph.initializer.remove(t)


def _quantize_lstm_graph(float_path: Path) -> Any:
    """The dynamically quantised model of a float rollout graph (as
    :func:`export_int8_rollout` does it)."""
    import onnx
    from onnxruntime.quantization import QuantType, quantize_dynamic

    model = onnx.load(str(float_path))
    _untie_lstm_weights(model)
    untied = float_path.with_name("untied.onnx")
    onnx.save(model, str(untied))
    q_path = float_path.with_name("int8.onnx")
    quantize_dynamic(
        str(untied),
        str(q_path),
        op_types_to_quantize=["LSTM", "MatMul", "Gemm"],
        weight_type=QuantType.QInt8,  # u8 weights have no fast int8 kernel (2x slower)
        # One scale per matrix: a scale per output column changed the horizon decision on
        # more test windows (2.5 % against 1.3 %, batches of 256) and was slower.
        per_channel=False,
    )
    quantized = onnx.load(str(q_path))
    if any(n.op_type == "LSTM" for n in quantized.graph.node):
        raise mf.ModelFileError("ONNX Runtime's quantiser left an LSTM node in float")
    _share_equal_initializers(quantized)
    return quantized


def _write_int8_graph(
    module: torch.nn.Module,
    example: tuple[torch.Tensor, ...],
    float_kind: str,
    int8_kind: str,
    dynamic: dict[str, dict[int, str]],
    meta: dict[str, str],
    out: Path,
    float_error: Callable[[Any], float],
) -> float:
    """Export ``module`` as a ``float_kind`` graph, check it against torch, quantise it
    (:func:`_quantize_lstm_graph`) and write it to ``out`` as ``int8_kind`` with ``meta``.

    ``float_error`` gives the float graph's largest error against torch from its session; above
    :data:`PARITY_TOL` nothing is written. The file is stamped and appears whole or not at all.

    Returns:
        The float graph's error.

    Raises:
        AssertionError: the float graph differs from torch by more than PARITY_TOL.
    """
    import onnx

    with tempfile.TemporaryDirectory() as tmp:
        float_path = Path(tmp) / "float.onnx"
        _export(module, example, float_path, float_kind, dynamic, meta)
        parity = float_error(mf.load_session(float_path, float_kind))
        if parity > PARITY_TOL:
            raise AssertionError(f"float {float_kind} graph differs from torch by {parity:.3g}")
        model = _quantize_lstm_graph(float_path)
    del model.metadata_props[:]
    for k, v in {**meta, PRECISION_KEY: "int8", KIND_KEY: int8_kind}.items():
        if k == STAMP_KEY:  # the source graph's, not this one's
            continue
        entry = model.metadata_props.add()
        entry.key, entry.value = k, str(v)
    model.producer_name = "slipmpc"
    onnx.checker.check_model(model, full_check=True)
    partial = out.with_suffix(".onnx.partial")
    onnx.save(model, str(partial))
    mf.stamp_file(partial)  # the stamp covers the file as saved
    partial.replace(out)  # a reader never sees half a graph
    return parity


def export_int8_rollout(
    actp: ACTP,
    classifier: SlipClassifier,
    out_dir: str | Path,
    variant: str = mf.DEFAULT_VARIANT,
    meta: dict[str, str] | None = None,
    windows: Windows | None = None,
) -> dict[str, Any]:
    """Write the int8 rollout graph of ``variant`` and measure what int8 costs.

    The float rollout + classifier graph is exported and checked against torch to
    :data:`PARITY_TOL` first; then its ``LSTM``/``MatMul``/``Gemm`` nodes are quantised
    (int8 weights with one scale per matrix, uint8 activations quantised per call).

    Returns:
        ``{"file", "float_parity", "threshold", "random_b1", "random_b64", "windows"}``: per
        input set the max and mean absolute slip-probability error against the float model
        (``windows`` only when given), and on windows the
        agreement of the horizon-level slip decision at the calibrated threshold plus the
        precision/recall/F1 of both models against the labels.

    Raises:
        AssertionError: the float graph differs from torch by more than PARITY_TOL.
    """
    actp, classifier = actp.eval().cpu(), classifier.eval().cpu()
    md = model_metadata(actp, classifier, meta)
    out = Path(out_dir) / mf.file_name(mf.INT8_KIND, variant)
    out.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2)
    feed_sets = _feeds(actp, windows, rng)
    module = _RolloutSlip(actp, classifier).eval()
    with torch.no_grad():
        want = [module(*(torch.from_numpy(v) for v in f.values()))[1].numpy() for f in feed_sets]
    n = {0: "N"}
    dyn = {**{s: {0: "B"} for s in STATE_NAMES}, "actions": n, "tactile_pred": n, "slip_prob": n}

    def float_error(exported: Any) -> float:
        return max(
            float(np.max(np.abs(_slip_prob(exported, f) - w)))
            for f, w in zip(feed_sets, want, strict=True)
        )

    example = tuple(torch.from_numpy(v) for v in feed_sets[1].values())
    parity = _write_int8_graph(
        module, example, "actp_rollout_slip", mf.INT8_KIND, dyn, md, out, float_error
    )

    int8 = mf.load_session(out, mf.INT8_KIND)
    threshold = mf.threshold_or_default(md, out)
    report: dict[str, Any] = {"file": str(out), "float_parity": parity, "threshold": threshold}
    for name, f, w in zip(("random_b1", "random_b64", "windows"), feed_sets, want, strict=False):
        got = _slip_prob(int8, f)
        err = np.abs(got - w)
        row: dict[str, Any] = {
            "n": len(w),
            "max_abs": float(err.max()),
            "mean_abs": float(err.mean()),
        }
        if name == "windows" and windows is not None:
            pred_f, pred_q = w.max(axis=1) >= threshold, got.max(axis=1) >= threshold
            target = windows.slip_target.any(axis=1)
            row["decision_agreement"] = float(np.mean(pred_f == pred_q))
            row["fp32"] = prf(pred_f, target)
            row["int8"] = prf(pred_q, target)
        report[name] = row
    return report


def export_int8_ensemble(
    actp: ACTP,
    ensemble: SlipEnsemble,
    out_dir: str | Path,
    variant: str = mf.DEFAULT_VARIANT,
    meta: dict[str, str] | None = None,
    windows: Windows | None = None,
) -> dict[str, Any]:
    """Write the int8 rollout + slip-ensemble graph of ``variant`` and measure what int8 costs.

    As :func:`export_int8_rollout`: the float rollout + ensemble graph is exported and checked
    against torch to :data:`PARITY_TOL` first, then its ``LSTM``/``MatMul``/``Gemm`` nodes are
    quantised dynamically.

    Args:
        meta: the float ensemble graph's metadata (model id, ensemble id, κ, threshold);
            written into the int8 graph with ``precision`` int8.

    Returns:
        ``{"file", "float_parity", "kappa", "threshold", "random_b1", "random_b64",
        "windows"}``: per input set the max and mean absolute error against the float model of
        the members' probabilities (``members_*``), of the bound ``mean + κ·std``
        (``bound_*``) and of the predicted frames (``tactile_max_abs``, sensor units); on
        windows the agreement of the horizon-level decision (bound ≥ threshold anywhere) and
        P/R/F1 of both models against the labels.

    Raises:
        AssertionError: the float graph differs from torch by more than PARITY_TOL.
    """
    actp, ensemble = actp.eval().cpu(), ensemble.eval().cpu()
    # The source graph's kind and stamp are not this graph's.
    md = {k: v for k, v in (meta or {}).items() if k not in (KIND_KEY, STAMP_KEY)}
    out = Path(out_dir) / mf.file_name(mf.ENSEMBLE_INT8_KIND, variant)
    out.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2)
    feed_sets = _feeds(actp, windows, rng)
    module = RolloutSlipEnsemble(actp, ensemble).eval()
    with torch.no_grad():
        want = [
            [t.numpy() for t in module(*(torch.from_numpy(v) for v in f.values()))]
            for f in feed_sets
        ]
    n = {0: "N"}
    dyn = {
        **{s: {0: "B"} for s in STATE_NAMES},
        "actions": n,
        "tactile_pred": n,
        "slip_members": n,
    }

    def float_error(exported: Any) -> float:
        return max(
            float(np.max(np.abs(g - w_)))
            for f, w in zip(feed_sets, want, strict=True)
            for g, w_ in zip(mf.run_batched(exported, f, batch=256), w, strict=True)
        )

    example = tuple(torch.from_numpy(v) for v in feed_sets[1].values())
    parity = _write_int8_graph(
        module, example, mf.ENSEMBLE_KIND, mf.ENSEMBLE_INT8_KIND, dyn, md, out, float_error
    )

    int8 = mf.load_session(out, mf.ENSEMBLE_INT8_KIND)
    _, kappa = mf.ensemble_info(md, out)
    threshold = mf.threshold_or_default(md, out)
    report: dict[str, Any] = {
        "file": str(out),
        "float_parity": parity,
        "kappa": kappa,
        "threshold": threshold,
    }
    for name, f, w in zip(("random_b1", "random_b64", "windows"), feed_sets, want, strict=False):
        # Batches of 256, as export_int8_rollout measures (activation scales are per call).
        pred_q, members_q = mf.run_batched(int8, f, batch=256)
        pred_f, members_f = w
        bound_f = mf.ensemble_bound(members_f, kappa)
        bound_q = mf.ensemble_bound(members_q, kappa)
        row: dict[str, Any] = {
            "n": len(members_f),
            "members_max_abs": float(np.abs(members_q - members_f).max()),
            "members_mean_abs": float(np.abs(members_q - members_f).mean()),
            "bound_max_abs": float(np.abs(bound_q - bound_f).max()),
            "bound_mean_abs": float(np.abs(bound_q - bound_f).mean()),
            "tactile_max_abs": float(np.abs(pred_q - pred_f).max()),
        }
        if name == "windows" and windows is not None:
            dec_f = bound_f.max(axis=1) >= threshold
            dec_q = bound_q.max(axis=1) >= threshold
            target = windows.slip_target.any(axis=1)
            row["decision_agreement"] = float(np.mean(dec_f == dec_q))
            row["fp32"] = prf(dec_f, target)
            row["int8"] = prf(dec_q, target)
        report[name] = row
    return report


def quantize_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc quantize``: add the int8 rollout graph beside exported contract graphs."""
    from .onnx_import import import_models

    p = argparse.ArgumentParser(
        prog="slipmpc quantize",
        description="Write actp_rollout_slip_int8.onnx (int8 LSTM and GEMM weights; "
        "actp_rollout_slip_small_int8.onnx for --variant small) from the contract graphs "
        "actp.onnx + slip_classifier.onnx and report its accuracy against the float model; "
        "likewise actp_rollout_slip_ensemble_int8.onnx when actp_rollout_slip_ensemble.onnx "
        "is present.",
    )
    p.add_argument("--models", type=arg_path, help="models directory [the shipped models]")
    p.add_argument("--variant", choices=mf.VARIANTS, default=mf.DEFAULT_VARIANT)
    p.add_argument("--data", type=arg_path, help="HDF5 data set for the accuracy check on windows")
    p.add_argument("--trials", type=positive_int, default=150, help="trials of --data to use [150]")
    p.add_argument("--json", type=file_path, help="also write the report here")
    p.add_argument(
        "--no-ensemble",
        action="store_true",
        help="do not quantise the slip-ensemble graph (quantised when it is present)",
    )
    a = p.parse_args(argv)
    root = mf.models_dir_or_default(a.models)
    if a.json is not None:  # not over a model or the data it reads
        models = [("--models", m) for m in sorted(root.glob("*.onnx"))]
        check_distinct([("--json", a.json)], models + ([("--data", a.data)] if a.data else []))
        check_output(a.json, "--json")
    actp, clf, meta = import_models(root, a.variant)
    windows = None
    if a.data is not None:
        from .data import load_trials
        from .windows import make_windows

        windows = make_windows(load_trials(a.data)[: a.trials])
    keep = {k: v for k, v in meta.items() if k not in (KIND_KEY, STAMP_KEY)}
    report = export_int8_rollout(actp, clf, root, a.variant, keep, windows)
    ens_path = root / mf.file_name(mf.ENSEMBLE_KIND, a.variant)
    if ens_path.is_file() and not a.no_ensemble:
        from .ensemble import import_ensemble

        # The ensemble graph must be of the export actp.onnx is of (its ACTP is rebuilt from
        # there): ModelFileError otherwise.
        mf.ensure_one_export(
            {root / mf.file_name("actp", a.variant): "actp", ens_path: mf.ENSEMBLE_KIND}
        )
        ensemble, ens_meta = import_ensemble(ens_path, actp)
        report["ensemble"] = export_int8_ensemble(
            actp, ensemble, root, a.variant, ens_meta, windows
        )
    print(to_json(report, indent=2))
    if a.json is not None:
        write_json(a.json, report, indent=2)
    return 0
