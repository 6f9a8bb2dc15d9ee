"""ONNX I/O contract, parity and error handling of the exported models (docs/DESIGN.md §4)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

import torch  # noqa: E402

from model_factories import random_normalisation  # noqa: E402
from slipmpc import ShapeError  # noqa: E402
from slipmpc.model_files import (  # noqa: E402
    ENSEMBLE_KINDS,
    GRAPH_IO,
    INT8_KIND,
    ModelFileError,
    load_session,
    run,
)
from slipmpc.models import export_random  # noqa: E402
from slipmpc.models.actp import ACTP, ACTPConfig  # noqa: E402
from slipmpc.models.checkpoint import load_model, save_model  # noqa: E402
from slipmpc.models.classifier import SlipClassifier  # noqa: E402
from slipmpc.models.export import PARITY_TOL, export_models, random_models  # noqa: E402

HIDDEN = 16


@pytest.fixture(scope="module")
def random_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("onnx_random")
    report = export_random(out, hidden=HIDDEN, seed=3)
    return out, report


def test_import_slipmpc_does_not_import_torch() -> None:
    import subprocess

    code = "import sys, slipmpc, slipmpc.models; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_paper_size_architecture() -> None:
    m = ACTP()
    n = sum(p.numel() for p in m.parameters())
    assert 0.60e6 < n < 0.64e6, n  # docs/DESIGN.md §4: ≈ 0.62 M
    assert (m.fc0.in_features, m.fc0.out_features) == (24, 48)
    assert (m.lstm1.input_size, m.lstm1.hidden_size) == (48, 200)
    assert (m.lstm2.input_size, m.lstm2.hidden_size) == (248, 200)
    assert (m.fc1.in_features, m.fc1.out_features) == (248, 200)
    assert (m.fc2.in_features, m.fc2.out_features) == (200, 48)
    c = SlipClassifier()
    assert (c.lstm.input_size, c.lstm.hidden_size) == (32, 200)
    assert (c.fc1.in_features, c.fc1.out_features, c.fc2.out_features) == (200, 40, 1)
    assert c.drop1.p == c.drop2.p == 0.5
    # The classifier reads the shear values (not the normal z) of each taxel.
    assert all(i % 3 != 2 for i in c.feature_index.tolist())


@pytest.mark.parametrize("kind", sorted(set(GRAPH_IO) - {INT8_KIND, *ENSEMBLE_KINDS}))
def test_onnx_files_honour_contract(random_dir: tuple[Path, dict], kind: str) -> None:
    out, report = random_dir
    path = out / f"{kind}.onnx"
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    sess = load_session(path, kind)
    ins, outs = GRAPH_IO[kind]
    assert [i.name for i in sess.get_inputs()] == list(ins)
    assert [o.name for o in sess.get_outputs()] == list(outs)
    for i in sess.get_inputs():
        assert i.type == "tensor(float)"
        assert isinstance(i.shape[0], str), f"{i.name} batch axis must be dynamic"
    assert report["parity"][kind] <= PARITY_TOL


def test_contract_shapes_and_dynamic_axes(random_dir: tuple[Path, dict]) -> None:
    out, _ = random_dir
    actp = load_session(out / "actp.onnx", "actp")
    assert [i.shape[1:] for i in actp.get_inputs()] == [[10, 48], [10, 6], [10, 6]]
    clf = load_session(out / "slip_classifier.onnx", "slip_classifier")
    assert clf.get_inputs()[0].shape[2] == 48
    assert all(isinstance(s, str) for s in clf.get_inputs()[0].shape[:2])
    rng = np.random.default_rng(0)
    for b in (1, 7):
        feeds = {
            "tactile_context": rng.normal(size=(b, 10, 48)),
            "robot_context": rng.normal(size=(b, 10, 6)),
            "actions": rng.normal(size=(b, 10, 6)),
        }
        (pred,) = run(actp, feeds)
        assert pred.shape == (b, 10, 48)
        assert pred.dtype == np.float32
        for t in (1, 10, 23):
            (prob,) = run(clf, {"tactile": rng.normal(size=(b, t, 48))})
            assert prob.shape == (b, t)
            assert prob.dtype == np.float32
            assert np.all((prob > 0) & (prob < 1))


def test_parity_with_normalisation_and_broadcast_rollout(tmp_path: Path) -> None:
    """Non-trivial normalisation inside the graph; encode+rollout == full model."""
    actp, clf = random_models(hidden=HIDDEN, seed=1)
    norm = random_normalisation(clf.feature_index.tolist(), seed=5)
    rng = np.random.default_rng(6)
    actp.set_normalisation(norm)
    clf.set_normalisation(norm)
    report = export_models(actp, clf, tmp_path, variant="small")
    assert report["max_abs_err"] <= PARITY_TOL
    assert (tmp_path / "actp_small.onnx").is_file()
    # Torch: splitting at the first planned action reproduces the full forward pass.
    tc = torch.from_numpy(rng.normal(size=(4, 10, 48)).astype(np.float32))
    rc = torch.from_numpy(rng.normal(size=(4, 10, 6)).astype(np.float32))
    ac = torch.from_numpy(rng.normal(size=(4, 10, 6)).astype(np.float32))
    with torch.no_grad():
        full = actp(tc, rc, ac)
        split = actp.rollout(actp.encode(tc, rc), ac)
        one = actp.rollout(actp.encode(tc[:1], rc[:1]), ac)
        ref = actp(tc[:1].expand(4, -1, -1), rc[:1].expand(4, -1, -1), ac)
    torch.testing.assert_close(full, split, rtol=0, atol=1e-6)
    torch.testing.assert_close(one, ref, rtol=0, atol=1e-5)
    # The output is in raw units: it depends on the stored scale, not only on the weights.
    assert not torch.allclose(full, actp.forward_normalised(tc, rc, ac))


def test_actions_condition_the_prediction() -> None:
    actp, _ = random_models(hidden=HIDDEN, seed=2)
    tc, rc = torch.randn(2, 10, 48), torch.randn(2, 10, 6)
    a = torch.randn(2, 10, 6)
    b = a.clone()
    b[:, 5:] += 1.0
    with torch.no_grad():
        pa, pb = actp(tc, rc, a), actp(tc, rc, b)
    # Actions from step 5 on cannot change frames predicted before them (causality) ...
    torch.testing.assert_close(pa[:, :5], pb[:, :5], rtol=0, atol=0)
    # ... but do change the later ones.
    assert (pa[:, 5:] - pb[:, 5:]).abs().max() > 1e-4


def test_classifier_probabilities_span_unit_interval() -> None:
    """Sigmoid on logits: no tanh squashing into [0.27, 0.73] (public-code bug)."""
    _, clf = random_models(hidden=HIDDEN, seed=0)
    x = torch.randn(3, 5, 48)
    with torch.no_grad():
        clf.fc2.bias.fill_(8.0)
        hi = clf(x)
        clf.fc2.bias.fill_(-8.0)
        lo = clf(x)
    assert hi.min() > 0.99
    assert lo.max() < 0.01


def test_bad_shapes_raise_clear_errors(random_dir: tuple[Path, dict]) -> None:
    actp, clf = random_models(hidden=HIDDEN)
    with pytest.raises(ShapeError, match=r"tactile_context must have shape \[\*, 10, 48\]"):
        actp(torch.zeros(2, 9, 48), torch.zeros(2, 10, 6), torch.zeros(2, 10, 6))
    with pytest.raises(ShapeError, match=r"actions must have shape \[2, 10, 6\]"):
        actp(torch.zeros(2, 10, 48), torch.zeros(2, 10, 6), torch.zeros(2, 10, 5))
    with pytest.raises(ShapeError, match=r"tactile must have shape \[B, T, 48\]"):
        clf(torch.zeros(2, 10, 32))
    out, _ = random_dir
    sess = load_session(out / "actp.onnx", "actp")
    feeds = {
        "tactile_context": np.zeros((1, 10, 47)),
        "robot_context": np.zeros((1, 10, 6)),
        "actions": np.zeros((1, 10, 6)),
    }
    with pytest.raises(ShapeError, match=r"'tactile_context' must have shape \[\*, 10, 48\]"):
        run(sess, feeds)


def test_missing_and_malformed_model_files(tmp_path: Path, random_dir: tuple[Path, dict]) -> None:
    with pytest.raises(ModelFileError, match="does not exist"):
        load_session(tmp_path / "nope.onnx", "actp")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"this is not a protobuf\x00\x01")
    with pytest.raises(ModelFileError, match="is not an ONNX model"):
        load_session(bad, "actp")
    out, _ = random_dir
    with pytest.raises(ModelFileError, match=r'is a "slip_classifier" graph .* as "actp"'):
        load_session(out / "slip_classifier.onnx", "actp")
    # torch checkpoints
    with pytest.raises(ModelFileError, match="does not exist"):
        load_model(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_text("garbage")
    with pytest.raises(ModelFileError, match="not a checkpoint written by `slipmpc train`"):
        load_model(junk)
    torch.save({"weights": 1}, tmp_path / "foreign.pt")
    with pytest.raises(ModelFileError, match="is not a slipmpc model"):
        load_model(tmp_path / "foreign.pt")
    small = ACTP(ACTPConfig(hidden=8, fc1_out=8))
    save_model(tmp_path / "a.pt", small)
    with pytest.raises(ModelFileError, match="holds a 'actp', expected 'slip_classifier'"):
        load_model(tmp_path / "a.pt", "slip_classifier")
    loaded, _ = load_model(tmp_path / "a.pt", "actp")
    assert isinstance(loaded, ACTP)
    assert loaded.config.hidden == 8


def test_metrics_and_lead_time_definitions() -> None:
    from slipmpc.models.evaluate import lead_times
    from slipmpc.models.metrics import horizon_metrics, prf

    m = prf([1, 1, 0, 0, 1], [1, 0, 0, 1, 1])
    assert (m["tp"], m["fp"], m["fn"], m["tn"]) == (2, 1, 1, 1)
    assert m["precision"] == pytest.approx(2 / 3)
    assert m["recall"] == pytest.approx(2 / 3)
    assert prf([0, 0], [0, 0])["f1"] is None  # undefined, not a flattering 1.0
    prob = np.array([[0.1, 0.9, 0.2], [0.2, 0.1, 0.3]])
    tgt = np.array([[0, 0, 1], [0, 0, 0]], dtype=bool)
    h = horizon_metrics(prob, tgt)
    assert h["anywhere"]["tp"] == 1  # slip predicted at step 2, happens at step 3: a hit
    assert h["all_steps"]["tp"] == 0
    assert h["per_step"][1]["fp"] == 1
    slip = np.zeros(40, dtype=bool)
    slip[20:25] = True
    proactive = np.zeros(40, dtype=bool)
    proactive[14] = True  # warned 6 steps ahead
    reactive = np.zeros(40, dtype=bool)
    reactive[22] = True  # detected 2 steps after onset
    (ev,) = lead_times(proactive, reactive, slip)
    assert ev == {"onset": 20, "proactive": 14, "reactive": 22}
