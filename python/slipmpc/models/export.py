"""ONNX export of ACTP and the slip classifier, with parity checks against torch.

Graphs written by :func:`export_models` into ``out_dir`` (file names, variants and shapes in
:mod:`slipmpc.model_files`; the ``paper`` variant's names are shown):

* ``actp.onnx`` and ``slip_classifier.onnx``: the docs/DESIGN.md §4 contract;
* ``actp_slip.onnx``: forward model + classifier fused;
* ``actp_encode.onnx`` / ``actp_rollout.onnx`` /
  ``actp_rollout_slip.onnx``: the forward model split where the candidate actions
  enter, so a controller encodes the context once and rolls out many candidates (state batch
  1 is broadcast over N action sequences).

All graphs take raw sensor units (normalisation is inside) and are checked with
``onnx.checker`` and against torch (max abs error on random and, if given, real windows).

:func:`export_ensemble` adds the slip-ensemble graphs of a run's ``ensemble.pt``
(:mod:`.ensemble`; ``slipmpc export --run RUN`` does when the file is there):
``actp_rollout_slip_ensemble.onnx`` (the six state tensors, batch 1 or N, + ``actions``
[N, 10, 6] → ``tactile_pred`` [N, 10, 48], ``slip_members`` [N, K, 10]) and
``actp_ensemble.onnx`` (the contract inputs → the same outputs, batch B), with the
``slipmpc_model_id`` of the ACTP + classifier export they belong with.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor, nn

from slipmpc import InputError, ModelFileError
from slipmpc import model_files as mf
from slipmpc.arguments import bounded_int, nonneg_int
from slipmpc.arguments import path as arg_path
from slipmpc.model_files import (
    GRAPH_IO,
    KIND_KEY,
    MODEL_ID_KEY,
    PRECISION_KEY,
    STAMP_KEY,
    STATE_NAMES,
    THRESHOLD_KEY,
)
from slipmpc.result_files import check_output_dir

from .actp import ACTP, ACTPConfig, ACTPEncode, ACTPRollout
from .checkpoint import load_model
from .classifier import ClassifierConfig, FusedACTPClassifier, SlipClassifier
from .parity import PARITY_TOL, example_inputs
from .train import MAX_HIDDEN
from .windows import Windows

if TYPE_CHECKING:
    from .ensemble import SlipEnsemble

OPSET = 17


class _RolloutSlip(nn.Module):
    def __init__(self, actp: ACTP, classifier: SlipClassifier) -> None:
        super().__init__()
        self.rollout = ACTPRollout(actp)
        self.classifier = classifier

    def forward(self, *args: Tensor) -> tuple[Tensor, Tensor]:
        pred = self.rollout(*args)
        return pred, self.classifier(pred)


def _export(
    module: nn.Module,
    args: tuple[Tensor, ...],
    path: Path,
    kind: str,
    dynamic: dict[str, dict[int, str]],
    meta: dict[str, str],
) -> None:
    import onnx

    inputs, outputs = GRAPH_IO[kind]
    module.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            args,
            str(path),
            input_names=list(inputs),
            output_names=list(outputs),
            dynamic_axes=dynamic,
            opset_version=OPSET,
            do_constant_folding=True,
            dynamo=False,
        )
    model = onnx.load(str(path))
    # Float graphs, whatever `meta` says: precision fp32 (quantize writes int8 over it); a stamp
    # copied along with another graph's metadata would be replaced anyway, but is not carried.
    entries = {**meta, PRECISION_KEY: "fp32", KIND_KEY: kind}
    for k, v in entries.items():
        if k == STAMP_KEY:
            continue
        entry = model.metadata_props.add()
        entry.key, entry.value = k, str(v)
    model.producer_name = "slipmpc"
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))
    # Last: the stamp hashes the file as saved (mf.read_model checks it at every load).
    mf.stamp_file(path)


def model_id(actp: ACTP, classifier: SlipClassifier) -> str:
    """A hash of both models' weights and buffers: every graph exported from them carries it
    (:data:`MODEL_ID_KEY`), so that graphs of different exports are not combined at load."""
    h = hashlib.sha256()
    for module in (actp, classifier):
        for name, t in sorted(module.state_dict().items()):
            h.update(name.encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def model_metadata(
    actp: ACTP, classifier: SlipClassifier, extra: dict[str, Any] | None = None
) -> dict[str, str]:
    """metadata_props written into every graph."""
    return {
        "actp_hidden": str(actp.config.hidden),
        "classifier_hidden": str(classifier.config.hidden),
        "context": str(actp.config.context),
        "horizon": str(actp.config.horizon),
        "tactile_layout": "taxel-major (shear_x, shear_y, normal_z) x 16, sensor units",
        "twist_units": "m/s, rad/s (V_x, V_y, V_z, W_x, W_y, W_z)",
        "classifier_feature_index": json.dumps(classifier.feature_index.tolist()),
        **{k: str(v) for k, v in (extra or {}).items()},
    }


def export_models(
    actp: ACTP,
    classifier: SlipClassifier,
    out_dir: str | Path,
    variant: str = mf.DEFAULT_VARIANT,
    meta: dict[str, Any] | None = None,
    windows: Windows | None = None,
    extras: bool = True,
) -> dict[str, Any]:
    """Export the contract graphs (and extras) and check parity; returns a report dict.

    Args:
        actp: trained (or random) forward model.
        classifier: trained (or random) classifier; its ``tactile_dim`` must match.
        out_dir: directory for the ``.onnx`` files (created).
        variant: model variant the files are named for (``"small"`` → ``actp_small.onnx``).
        meta: extra ``metadata_props`` (e.g. training data hash).
        windows: real windows for the parity check (random inputs are always checked).
        extras: also write the fused and encode/rollout graphs.

    Returns:
        ``{"files": {kind: path}, "parity": {kind: max_abs_err}, "max_abs_err": float}``.

    Raises:
        AssertionError: if any output differs from torch by more than :data:`PARITY_TOL`.
    """
    if actp.config.tactile_dim != classifier.config.tactile_dim:
        raise InputError(
            f"ACTP frames have {actp.config.tactile_dim} values but the classifier expects "
            f"{classifier.config.tactile_dim}"
        )
    mf.variant_suffix(variant)  # a bad variant fails before anything is written
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    actp, classifier = actp.eval().cpu(), classifier.eval().cpu()
    ident = model_id(actp, classifier)
    md = model_metadata(actp, classifier, {**(meta or {}), MODEL_ID_KEY: ident})
    rng = np.random.default_rng(0)
    ex = {k: torch.from_numpy(v) for k, v in example_inputs(actp, 2, rng).items()}
    args3 = (ex["tactile_context"], ex["robot_context"], ex["actions"])
    b = {0: "B"}
    files: dict[str, Path] = {}

    def path(kind: str) -> Path:
        files[kind] = out / mf.file_name(kind, variant)
        return files[kind]

    dyn3 = {"tactile_context": b, "robot_context": b, "actions": b, "tactile_pred": b}
    _export(actp, args3, path("actp"), "actp", dyn3, md)
    _export(
        classifier,
        (ex["tactile_context"],),
        path("slip_classifier"),
        "slip_classifier",
        {"tactile": {0: "B", 1: "T"}, "slip_prob": {0: "B", 1: "T"}},
        md,
    )
    if extras:
        fused = FusedACTPClassifier(actp, classifier)
        _export(fused, args3, path("actp_slip"), "actp_slip", {**dyn3, "slip_prob": b}, md)
        _export(
            ACTPEncode(actp),
            args3[:2],
            path("actp_encode"),
            "actp_encode",
            {"tactile_context": b, "robot_context": b, **{n: b for n in STATE_NAMES}},
            md,
        )
        with torch.no_grad():
            state = tuple(actp.encode(*args3[:2]))
        n = {0: "N"}
        dyn_roll = {**{s: b for s in STATE_NAMES}, "actions": n, "tactile_pred": n}
        _export(
            ACTPRollout(actp),
            (*state, ex["actions"]),
            path("actp_rollout"),
            "actp_rollout",
            dyn_roll,
            md,
        )
        _export(
            _RolloutSlip(actp, classifier),
            (*state, ex["actions"]),
            path("actp_rollout_slip"),
            "actp_rollout_slip",
            {**dyn_roll, "slip_prob": n},
            md,
        )
    parity = check_parity(actp, classifier, files, windows)
    worst = max(parity.values())
    report = {
        "files": {k: str(v) for k, v in files.items()},
        "parity": parity,
        "max_abs_err": worst,
        "opset": OPSET,
        "model_id": ident,
    }
    if worst > PARITY_TOL:
        raise AssertionError(f"ONNX/torch parity {worst:.3g} exceeds {PARITY_TOL}: {parity}")
    # Only now, with the new graphs written and checked: graphs of an earlier export that this
    # one did not rewrite no longer match it (the int8 graph always, `slipmpc quantize` writes
    # it anew; the extras without --extras). Those already of these weights stay.
    stale = [mf.INT8_KIND] + ([] if extras else list(mf.EXTRA_KINDS))
    removed: list[str] = []
    this = (ident, md.get(THRESHOLD_KEY))
    for kind, old in ((k, out / mf.file_name(k, variant)) for k in stale):
        if old.is_file() and _identity_of(old, kind) != this:
            old.unlink()
            removed.append(old.name)
    # Ensemble graphs carry their own threshold: stale only when of other ACTP weights.
    for kind, old in ((k, out / mf.file_name(k, variant)) for k in mf.ENSEMBLE_KINDS):
        if old.is_file() and _identity_of(old, kind)[0] != ident:
            old.unlink()
            removed.append(old.name)
    report["removed_stale"] = removed
    return report


def export_ensemble(
    actp: ACTP,
    classifier: SlipClassifier,
    ensemble: SlipEnsemble,
    out_dir: str | Path,
    variant: str = mf.DEFAULT_VARIANT,
    meta: dict[str, Any] | None = None,
    ensemble_meta: dict[str, Any] | None = None,
    windows: Windows | None = None,
) -> dict[str, Any]:
    """Export the slip-ensemble graphs (``actp_rollout_slip_ensemble``, ``actp_ensemble``)
    and check them against torch; returns a report dict.

    Args:
        actp: the forward model the ensemble was trained behind.
        classifier: the run's classifier: with ``actp`` it makes the ``slipmpc_model_id``
            (the same as :func:`export_models`' graphs of these models) and the base metadata.
        ensemble: the trained (or random) ensemble.
        out_dir: directory for the ``.onnx`` files (created).
        variant: model variant the files are named for.
        meta: the run's metadata (as given to :func:`export_models`).
        ensemble_meta: ``ensemble.pt``'s meta: the calibrated thresholds, κ and the id of the
            ACTP it was trained on (checked against ``actp``).
        windows: real windows for the parity check (random inputs are always checked).

    Returns:
        ``{"files", "parity", "max_abs_err", "model_id", "ensemble_id", "removed_stale"}``.

    Raises:
        InputError: the ensemble was trained on another ACTP's predictions, or is not
            calibrated.
        AssertionError: an output differs from torch by more than :data:`PARITY_TOL`.
    """
    from .ensemble import (
        ACTP_ID_KEY,
        ENSEMBLE_ID_KEY,
        ACTPSlipEnsemble,
        RolloutSlipEnsemble,
        graph_metadata,
        weights_id,
    )

    emeta = dict(ensemble_meta or {})
    trained_on = emeta.get(ACTP_ID_KEY)
    if trained_on is not None and trained_on != weights_id(actp):
        raise InputError(
            f"the ensemble was trained on the predictions of another ACTP (id {trained_on}, "
            f"this one is {weights_id(actp)}): train it again with `slipmpc train-ensemble`"
        )
    if ensemble.config.tactile_dim != actp.config.tactile_dim:
        raise InputError(
            f"ACTP frames have {actp.config.tactile_dim} values but the ensemble expects "
            f"{ensemble.config.tactile_dim}"
        )
    mf.variant_suffix(variant)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    actp, classifier, ensemble = actp.eval().cpu(), classifier.eval().cpu(), ensemble.eval().cpu()
    ident = model_id(actp, classifier)
    md = model_metadata(actp, classifier, {**(meta or {}), MODEL_ID_KEY: ident})
    md.update(graph_metadata(ensemble, emeta))
    ex = {
        k: torch.from_numpy(v) for k, v in example_inputs(actp, 2, np.random.default_rng(0)).items()
    }
    args3 = (ex["tactile_context"], ex["robot_context"], ex["actions"])
    files = {
        k: out / mf.file_name(k, variant) for k in (mf.ENSEMBLE_KIND, mf.ENSEMBLE_CONTRACT_KIND)
    }
    b, n = {0: "B"}, {0: "N"}
    with torch.no_grad():
        state = tuple(actp.encode(*args3[:2]))
    _export(
        RolloutSlipEnsemble(actp, ensemble),
        (*state, ex["actions"]),
        files[mf.ENSEMBLE_KIND],
        mf.ENSEMBLE_KIND,
        {**{s: b for s in STATE_NAMES}, "actions": n, "tactile_pred": n, "slip_members": n},
        md,
    )
    _export(
        ACTPSlipEnsemble(actp, ensemble),
        args3,
        files[mf.ENSEMBLE_CONTRACT_KIND],
        mf.ENSEMBLE_CONTRACT_KIND,
        {
            k: b
            for k in ("tactile_context", "robot_context", "actions", "tactile_pred", "slip_members")
        },
        md,
    )
    parity = check_ensemble_parity(actp, ensemble, files, windows)
    worst = max(parity.values())
    if worst > PARITY_TOL:
        raise AssertionError(f"ONNX/torch parity {worst:.3g} exceeds {PARITY_TOL}: {parity}")
    removed = []
    old = out / mf.file_name(mf.ENSEMBLE_INT8_KIND, variant)
    if old.is_file():  # quantised from another ensemble (or other models): `slipmpc quantize`
        try:
            old_meta = mf.read_metadata(old, mf.ENSEMBLE_INT8_KIND)
        except ModelFileError:
            old_meta = {}
        if (old_meta.get(MODEL_ID_KEY), old_meta.get(ENSEMBLE_ID_KEY)) != (
            ident,
            md[ENSEMBLE_ID_KEY],
        ):
            old.unlink()
            removed.append(old.name)
    return {
        "files": {k: str(v) for k, v in files.items()},
        "parity": parity,
        "max_abs_err": worst,
        "opset": OPSET,
        "model_id": ident,
        "ensemble_id": md[ENSEMBLE_ID_KEY],
        "members": ensemble.config.members,
        "kappa": float(md[mf.ENSEMBLE_KAPPA_KEY]),
        "threshold": float(md[THRESHOLD_KEY]),
        "removed_stale": removed,
    }


def check_ensemble_parity(
    actp: ACTP,
    ensemble: SlipEnsemble,
    files: dict[str, Path],
    windows: Windows | None = None,
) -> dict[str, float]:
    """Max abs difference torch vs onnxruntime of the ensemble graphs (both outputs) over
    random inputs (batch 1, 3, 64), real windows if given, and one encoded context (state
    batch 1) broadcast over 64 candidate action sequences."""
    rng = np.random.default_rng(1)
    feed_sets = [example_inputs(actp, bs, rng) for bs in (1, 3, 64)]
    if windows is not None and len(windows):
        feed_sets.append(_feeds_from_windows(windows))
    errs: dict[str, float] = {}

    def upd(kind: str, got: Sequence[np.ndarray], want: Sequence[Tensor]) -> None:
        e = max(float(np.max(np.abs(g - w.numpy()))) for g, w in zip(got, want, strict=True))
        errs[kind] = max(errs.get(kind, 0.0), e)

    sess = {k: mf.load_session(p, k) for k, p in files.items()}
    with torch.no_grad():
        for f in feed_sets:
            t = {k: torch.from_numpy(v) for k, v in f.items()}
            pred = actp(t["tactile_context"], t["robot_context"], t["actions"])
            members = ensemble(pred, t["actions"])
            if mf.ENSEMBLE_CONTRACT_KIND in sess:
                got = sess[mf.ENSEMBLE_CONTRACT_KIND].run(None, f)
                upd(mf.ENSEMBLE_CONTRACT_KIND, got, [pred, members])
            if mf.ENSEMBLE_KIND in sess:
                state = actp.encode(t["tactile_context"], t["robot_context"])
                feeds = {n: s.numpy() for n, s in zip(STATE_NAMES, state, strict=True)}
                got = sess[mf.ENSEMBLE_KIND].run(None, {**feeds, "actions": f["actions"]})
                upd(mf.ENSEMBLE_KIND, got, [pred, members])
                # One encoded context broadcast over many candidate action sequences.
                one = {k: v[:1] for k, v in feeds.items()}
                cand = f["actions"]
                ref = actp(
                    t["tactile_context"][:1].expand(len(cand), -1, -1),
                    t["robot_context"][:1].expand(len(cand), -1, -1),
                    t["actions"],
                )
                got = sess[mf.ENSEMBLE_KIND].run(None, {**one, "actions": cand})
                upd(mf.ENSEMBLE_KIND, got, [ref, ensemble(ref, t["actions"])])
    return errs


def _identity_of(path: Path, kind: str) -> tuple[str | None, str | None]:
    """The graph's weights id and calibrated threshold (None: absent, or not a graph that
    passes the loader's checks, e.g. unstamped or corrupted): an earlier graph of the same
    weights but another threshold would lend the controller its threshold."""
    try:
        meta = mf.read_metadata(path, kind)
    except ModelFileError:
        return None, None
    return meta.get(MODEL_ID_KEY), meta.get(THRESHOLD_KEY)


def _feeds_from_windows(w: Windows, limit: int = 256) -> dict[str, np.ndarray]:
    return {
        "tactile_context": w.tactile_context[:limit],
        "robot_context": w.robot_context[:limit],
        "actions": w.actions[:limit],
    }


def check_parity(
    actp: ACTP,
    classifier: SlipClassifier,
    files: dict[str, Path],
    windows: Windows | None = None,
) -> dict[str, float]:
    """Max abs difference torch vs onnxruntime per graph over random (batch 1, 3, 64; T 1, 10,
    37 for the classifier) and real inputs."""
    rng = np.random.default_rng(1)
    feed_sets = [example_inputs(actp, bs, rng) for bs in (1, 3, 64)]
    if windows is not None and len(windows):
        feed_sets.append(_feeds_from_windows(windows))
    errs: dict[str, float] = {}

    def upd(kind: str, got: Sequence[np.ndarray], want: Sequence[Tensor]) -> None:
        e = max(float(np.max(np.abs(g - w.numpy()))) for g, w in zip(got, want, strict=True))
        errs[kind] = max(errs.get(kind, 0.0), e)

    sess = {k: mf.load_session(p, k) for k, p in files.items()}
    with torch.no_grad():
        for f in feed_sets:
            t = {k: torch.from_numpy(v) for k, v in f.items()}
            pred = actp(t["tactile_context"], t["robot_context"], t["actions"])
            prob = classifier(pred)
            upd("actp", sess["actp"].run(None, f), [pred])
            for tlen in (1, 10, 37):
                x = np.concatenate([f["tactile_context"]] * 4, axis=1)[:, :tlen]
                got = sess["slip_classifier"].run(None, {"tactile": x})
                upd("slip_classifier", got, [classifier(torch.from_numpy(x))])
            if "actp_slip" in sess:
                upd("actp_slip", sess["actp_slip"].run(None, f), [pred, prob])
            if "actp_encode" in sess:
                enc = sess["actp_encode"].run(
                    None, {k: f[k] for k in ("tactile_context", "robot_context")}
                )
                state = actp.encode(t["tactile_context"], t["robot_context"])
                upd("actp_encode", enc, list(state))
                feeds = {**dict(zip(STATE_NAMES, enc, strict=True)), "actions": f["actions"]}
                upd("actp_rollout", sess["actp_rollout"].run(None, feeds), [pred])
                upd("actp_rollout_slip", sess["actp_rollout_slip"].run(None, feeds), [pred, prob])
                # One encoded context broadcast over many candidate action sequences.
                one = {k: v[:1] for k, v in feeds.items() if k != "actions"}
                cand = f["actions"]
                ref = actp(
                    t["tactile_context"][:1].expand(len(cand), -1, -1),
                    t["robot_context"][:1].expand(len(cand), -1, -1),
                    torch.from_numpy(cand),
                )
                got = sess["actp_rollout"].run(None, {**one, "actions": cand})
                upd("actp_rollout", got, [ref])
    return errs


def random_models(
    hidden: int = 200, seed: int = 0, classifier_hidden: int | None = None
) -> tuple[ACTP, SlipClassifier]:
    """Randomly initialised ACTP and classifier of the real architecture (identity scaling)."""
    torch.manual_seed(seed)
    actp = ACTP(ACTPConfig(hidden=hidden, fc1_out=hidden))
    clf = SlipClassifier(ClassifierConfig(hidden=classifier_hidden or hidden))
    return actp.eval(), clf.eval()


def refuse_random_over_trained(out_dir: str | Path, variant: str = mf.DEFAULT_VARIANT) -> None:
    """Refuse to export random weights into ``out_dir`` when it holds trained graphs of
    ``variant`` (an export replaces the directory's graphs of other weights: random ones
    over the shipped models would leave nothing of them).

    Raises:
        InputError: which trained files are there.
    """
    out = Path(out_dir)
    trained = []
    for kind in (*mf.CONTRACT_KINDS, *mf.SPLIT_KINDS):
        path = out / mf.file_name(kind, variant)
        if path.is_file():
            try:
                meta = mf.read_metadata(path, kind)
            except (ModelFileError, InputError, ValueError):
                meta = {}  # not a readable model: replaced like any stale file
            if meta and meta.get("trained") != "false":
                trained.append(path.name)
    if trained:
        raise InputError(
            f"{str(out)!r} holds trained models ({', '.join(trained)}); random weights would "
            f"replace them: give --random another --out"
        )


def export_random(
    out_dir: str | Path, hidden: int = 200, seed: int = 0, variant: str = mf.DEFAULT_VARIANT
) -> dict[str, Any]:
    """Export randomly initialised models of the real architecture (for Rust tests/benches).

    The weights are PyTorch's default initialisation seeded with ``seed``; normalisation is
    the identity. Outputs are meaningless but the graphs have the exact contract, sizes and
    cost of trained ones. Returns the :func:`export_models` report.
    """
    actp, clf = random_models(hidden, seed)
    return export_models(
        actp, clf, out_dir, variant=variant, meta={"trained": "false", "seed": str(seed)}
    )


def export_random_ensemble(
    out_dir: str | Path,
    hidden: int = 200,
    seed: int = 0,
    variant: str = mf.DEFAULT_VARIANT,
    members: int = 5,
    ensemble_hidden: int = 64,
) -> dict[str, Any]:
    """Export a randomly initialised slip ensemble behind :func:`random_models` (``hidden``,
    ``seed``): the ensemble graphs of the same ``slipmpc_model_id`` as :func:`export_random`'s
    graphs of those arguments, for the Rust controller's tests and benches (threshold
    :data:`slipmpc.model_files.DEFAULT_SLIP_THRESHOLD`, κ 1). Returns the
    :func:`export_ensemble` report."""
    from .ensemble import EnsembleConfig, SlipEnsemble

    actp, clf = random_models(hidden, seed)
    torch.manual_seed(seed + 1)
    ensemble = SlipEnsemble(EnsembleConfig(members=members, hidden=ensemble_hidden)).eval()
    return export_ensemble(
        actp,
        clf,
        ensemble,
        out_dir,
        variant=variant,
        meta={"trained": "false", "seed": str(seed)},
        ensemble_meta={THRESHOLD_KEY: mf.DEFAULT_SLIP_THRESHOLD, "kappa": 1.0},
    )


def load_trained(
    actp_path: str | Path, classifier_path: str | Path
) -> tuple[ACTP, SlipClassifier, dict[str, str]]:
    """Trained checkpoints and the metadata to export with them.

    The metadata merges both checkpoints' meta (seed, data hash, the classifier's calibrated
    ``slip_threshold_recall90``, which the controller reads as its default threshold).
    """
    actp, meta = load_model(actp_path, "actp")
    clf, clf_meta = load_model(classifier_path, "slip_classifier")
    if not isinstance(actp, ACTP) or not isinstance(clf, SlipClassifier):
        raise InputError(f"{actp_path} / {classifier_path} are not an ACTP and a classifier")
    both = {**meta, **clf_meta}
    merged = {k: str(v) for k, v in both.items() if isinstance(v, str | int | float)}
    return actp, clf, {"trained": "true", **merged}


def export_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc export``: checkpoints of a training run → ONNX graphs (+ parity report)."""
    p = argparse.ArgumentParser(
        prog="slipmpc export",
        description="Export trained ACTP + slip classifier checkpoints to ONNX (opset 17).",
    )
    p.add_argument("--run", type=arg_path, help="training run directory (actp.pt, classifier.pt)")
    p.add_argument("--actp", type=arg_path, help="ACTP checkpoint (default RUN/actp.pt)")
    p.add_argument("--classifier", type=arg_path, help="classifier checkpoint (RUN/classifier.pt)")
    p.add_argument(
        "--out",
        type=arg_path,
        required=True,
        help="output directory (graphs of other weights in it are replaced or removed)",
    )
    p.add_argument(
        "--variant",
        choices=mf.VARIANTS,
        default=mf.DEFAULT_VARIANT,
        help="variant the files are named for (small: actp_small.onnx, ...) [paper]",
    )
    p.add_argument(
        "--data", type=arg_path, help="HDF5 data set for the parity check on real windows"
    )
    p.add_argument("--no-extras", action="store_true", help="only the two contract graphs")
    p.add_argument(
        "--no-ensemble",
        action="store_true",
        help="do not export RUN/ensemble.pt's slip-ensemble graphs (exported when it exists)",
    )
    p.add_argument(
        "--random", action="store_true", help="export randomly initialised models instead"
    )
    p.add_argument(
        "--hidden",
        type=bounded_int(1, MAX_HIDDEN),
        default=200,
        help="hidden size for --random [200]",
    )
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed for --random [0]")
    a = p.parse_args(argv)
    check_output_dir(a.out, "--out")  # before any model is read or built
    if a.random:
        given = [f"--{k}" for k in ("run", "actp", "classifier", "data") if getattr(a, k)]
        if given:
            p.error(f"--random exports untrained models and takes no {', '.join(given)}")
        refuse_random_over_trained(a.out, a.variant)
        report = export_random(a.out, hidden=a.hidden, seed=a.seed, variant=a.variant)
    else:
        if a.run is None and (a.actp is None or a.classifier is None):
            p.error("give --run or both --actp and --classifier")
        actp, clf, meta = load_trained(
            a.actp or a.run / "actp.pt", a.classifier or a.run / "classifier.pt"
        )
        windows = None
        if a.data is not None:
            from .data import load_trials
            from .windows import make_windows

            windows = make_windows(load_trials(a.data)[:8])
        report = export_models(
            actp,
            clf,
            a.out,
            variant=a.variant,
            meta=meta,
            windows=windows,
            extras=not a.no_extras,
        )
        if a.run is not None and not a.no_ensemble:
            from .ensemble import ENSEMBLE_FILE, load_ensemble

            if (a.run / ENSEMBLE_FILE).is_file():
                ensemble, emeta = load_ensemble(a.run / ENSEMBLE_FILE)
                report["ensemble"] = export_ensemble(
                    actp, clf, ensemble, a.out, a.variant, meta, emeta, windows
                )
    print(json.dumps(report, indent=2))
    return 0
