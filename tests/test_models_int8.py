"""ONNX → torch import and the int8 rollout graph (``slipmpc quantize``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # trains or quantises models

pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

import torch  # noqa: E402

import slipmpc  # noqa: E402
from model_factories import random_normalisation  # noqa: E402
from slipmpc import ModelFileError, ParameterError  # noqa: E402
from slipmpc.cli import main as cli_main  # noqa: E402
from slipmpc.model_files import INT8_KIND, THRESHOLD_KEY, file_name, load_session  # noqa: E402
from slipmpc.model_files import ModelFileError as ModelsFileError  # noqa: E402
from slipmpc.models.actp import ACTP, ACTPConfig  # noqa: E402
from slipmpc.models.classifier import ClassifierConfig, SlipClassifier  # noqa: E402
from slipmpc.models.export import export_models  # noqa: E402
from slipmpc.models.onnx_import import import_models  # noqa: E402
from slipmpc.models.quantize import export_int8_rollout  # noqa: E402
from slipmpc.models.windows import Windows  # noqa: E402


def models(hidden: int = 24, clf_hidden: int = 20, residual: bool = False, seed: int = 0):
    """Random ACTP + classifier with non-trivial normalisation (sizes differ on purpose)."""
    torch.manual_seed(seed)
    actp = ACTP(ACTPConfig(hidden=hidden, fc1_out=hidden + 4, residual=residual)).eval()
    clf = SlipClassifier(ClassifierConfig(hidden=clf_hidden, fc_hidden=8)).eval()
    norm = random_normalisation(clf.feature_index.tolist(), seed)
    actp.set_normalisation(norm)
    clf.set_normalisation(norm)
    return actp, clf


@pytest.mark.parametrize("residual", [False, True])
def test_import_rebuilds_the_exported_modules(tmp_path: Path, residual: bool) -> None:
    actp, clf = models(residual=residual)
    export_models(actp, clf, tmp_path, variant="small", meta={THRESHOLD_KEY: "0.3"}, extras=False)
    actp2, clf2, meta = import_models(tmp_path, "small")
    assert actp2.config.to_dict() == actp.config.to_dict()
    assert clf2.config.hidden == clf.config.hidden
    assert meta[THRESHOLD_KEY] == "0.3"
    for a, b in ((actp, actp2), (clf, clf2)):
        sa, sb = a.state_dict(), b.state_dict()
        assert sa.keys() == sb.keys()
        for k in sa:
            torch.testing.assert_close(sb[k], sa[k], rtol=0, atol=0, msg=k)


def test_import_errors(tmp_path: Path) -> None:
    with pytest.raises(ModelsFileError, match="does not exist"):
        import_models(tmp_path)
    actp, clf = models()
    export_models(actp, clf, tmp_path, extras=False)
    # A classifier graph where the forward model should be.
    shutil.copy(tmp_path / "slip_classifier.onnx", tmp_path / "actp_small.onnx")
    shutil.copy(tmp_path / "slip_classifier.onnx", tmp_path / "slip_classifier_small.onnx")
    with pytest.raises(ModelsFileError, match="not an ACTP graph"):
        import_models(tmp_path, "small")
    (tmp_path / "actp.onnx").write_bytes(b"not onnx")
    with pytest.raises(ModelsFileError, match="not a readable ONNX file"):
        import_models(tmp_path)


def synthetic_windows(n: int = 40, seed: int = 3) -> Windows:
    rng = np.random.default_rng(seed)
    f32 = np.float32
    return Windows(
        tactile_context=(rng.normal(size=(n, 10, 48)) * 3).astype(f32),
        robot_context=(rng.normal(size=(n, 10, 6)) * 0.2).astype(f32),
        actions=(rng.normal(size=(n, 10, 6)) * 0.2).astype(f32),
        tactile_target=np.zeros((n, 10, 48), f32),
        slip_target=rng.random((n, 10)) < 0.1,
        slip_context=np.zeros((n, 10), bool),
        trial_index=np.zeros(n, np.int64),
        start=np.arange(n, dtype=np.int64),
    )


@pytest.fixture(scope="module")
def int8_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Exported random models with the int8 rollout graph written by `slipmpc quantize`."""
    out = tmp_path_factory.mktemp("int8")
    actp, clf = models(hidden=48, clf_hidden=40)
    export_models(actp, clf, out, meta={THRESHOLD_KEY: "0.5"})
    assert cli_main(["quantize", "--models", str(out), "--json", str(out / "q.json")]) == 0
    return out


def test_quantize_writes_a_contract_graph_with_its_accuracy(int8_dir: Path) -> None:
    path = int8_dir / file_name(INT8_KIND)
    sess = load_session(path, INT8_KIND)  # the actp_rollout_slip I/O contract, int8 kind
    meta = sess.get_modelmeta().custom_metadata_map
    assert meta["precision"] == "int8"
    assert meta[THRESHOLD_KEY] == "0.5"
    graph = onnx.load(str(path)).graph
    ops = {n.op_type for n in graph.node}
    assert {"DynamicQuantizeLSTM", "MatMulInteger"} <= ops
    assert "LSTM" not in ops

    # The unrolled steps' quantised weights are tied again, the float ones dropped: the int8
    # graph stores less than the float one, not one copy per step.
    def stored(g: onnx.GraphProto) -> int:
        return sum(onnx.numpy_helper.to_array(t).nbytes for t in g.initializer)

    float_graph = onnx.load(str(int8_dir / "actp_rollout_slip.onnx")).graph
    assert stored(graph) < stored(float_graph) / 2
    names = [t.name for t in graph.initializer]
    assert len(names) == len(set(names))
    report = json.loads((int8_dir / "q.json").read_text())
    assert report["float_parity"] <= 1e-4
    # int8 costs some accuracy, not much: probabilities within a few hundredths.
    assert 0 < report["random_b64"]["max_abs"] < 0.05
    assert not (int8_dir / "actp_rollout_slip_int8.onnx.partial").exists()


def test_accuracy_report_on_windows(tmp_path: Path) -> None:
    actp, clf = models(hidden=32, clf_hidden=32, seed=4)
    report = export_int8_rollout(actp, clf, tmp_path, windows=synthetic_windows())
    w = report["windows"]
    assert w["n"] == 40
    assert 0.0 <= w["decision_agreement"] <= 1.0
    assert set(w["fp32"]) >= {"precision", "recall", "f1"}


def test_int8_controller_agrees_with_fp32(int8_dir: Path) -> None:
    rng = np.random.default_rng(0)
    tactile = (rng.normal(size=(10, 48)) * 3).astype(np.float32)
    robot = (rng.normal(size=(10, 6)) * 0.1).astype(np.float32)
    reference = np.tile(np.array([0.2, 0.1, 0.0, 0.0, 0.0, 0.1], np.float32), (10, 1))
    observed = reference[0].copy()
    probs = {}
    for precision in ("fp32", "int8"):
        ctl = slipmpc.ProactiveController.from_pretrained(
            int8_dir, precision=precision, threshold=1.0
        )
        r = ctl.step(tactile, robot, reference, observed)
        assert not r.optimised  # threshold 1: the reference is checked and executed
        probs[precision] = np.asarray(r.slip_prob)
    assert "int8" in repr(ctl)
    np.testing.assert_allclose(probs["int8"], probs["fp32"], atol=0.05)
    assert not np.array_equal(probs["int8"], probs["fp32"])  # it did run the int8 graph
    ctl = slipmpc.ProactiveController.from_pretrained(int8_dir, precision="int8", threshold=1e-6)
    r = ctl.step(tactile, robot, reference, observed)
    assert r.optimised
    assert r.evaluations > 1


def test_precision_errors(int8_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"valid precisions: \('fp32', 'int8'\)"):
        slipmpc.ProactiveController.from_pretrained(int8_dir, precision="fp16")
    for name in ("actp_encode.onnx", "actp_rollout_slip.onnx", "slip_classifier.onnx"):
        shutil.copy(int8_dir / name, tmp_path / name)
    with pytest.raises(ModelFileError, match="slipmpc quantize"):
        slipmpc.ProactiveController.from_pretrained(tmp_path, precision="int8")
    contract = tmp_path / "contract"
    contract.mkdir()
    for name in ("actp.onnx", "slip_classifier.onnx"):
        shutil.copy(int8_dir / name, contract / name)
    with pytest.raises(ModelFileError, match=r"needs the split graphs \['actp_encode.onnx'"):
        slipmpc.ProactiveController.from_pretrained(contract, precision="int8")
