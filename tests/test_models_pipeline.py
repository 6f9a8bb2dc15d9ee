"""Windows, split, training, export and evaluation on a tiny collected data set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("onnx")

from slipmpc.models import (
    evaluate_main,
    export_main,
    make_windows,
    split_trials,
    train_main,
)
from slipmpc.models.data import load_trials
from slipmpc.models.export import PARITY_TOL
from slipmpc.models.windows import TEST_OBJECTS, Trial, is_test_object

pytestmark = pytest.mark.slow  # trains or quantises models


def collect_tiny(path: Path) -> Path:
    """Four short trials collected with ``slipmpc.data.collect``: two of a training object
    (one goes to validation), two of a test object."""
    from slipmpc.data import collect
    from slipmpc.sim.objects import get_object

    objects = [get_object("Grissini"), get_object("Domino")]
    collect(4, path, objects, seed=1, workers=1, progress=False)
    return path


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return collect_tiny(tmp_path_factory.mktemp("data") / "tiny.h5")


@pytest.fixture(scope="module")
def trials(dataset: Path) -> list[Trial]:
    return load_trials(dataset)


@pytest.fixture(scope="module")
def run_dir(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    argv = ["--data", str(dataset), "--out", str(out), "--hidden", "24", "--seed", "0"]
    argv += ["--epochs", "4", "--classifier-epochs", "4", "--patience", "10"]
    argv += ["--batch-size", "32", "--val-fraction", "0.4", "--export", str(out / "onnx")]
    assert train_main(argv) == 0
    return out


def test_windows_follow_the_documented_alignment(trials: list[Trial]) -> None:
    w = make_windows(trials)
    assert len(w) == sum(max(0, len(t) - 19) for t in trials)
    assert w.tactile_context.shape[1:] == (10, 48)
    assert w.actions.shape[1:] == (10, 6)
    i = int(np.flatnonzero(w.start == 3)[0])
    tr = trials[int(w.trial_index[i])]
    np.testing.assert_array_equal(w.tactile_context[i], tr.tactile[3:13])
    np.testing.assert_array_equal(w.robot_context[i], tr.robot[3:13])
    np.testing.assert_array_equal(w.actions[i], tr.action[12:22])  # a_{c-1} .. a_{H-2}
    np.testing.assert_array_equal(w.tactile_target[i], tr.tactile[13:23])
    np.testing.assert_array_equal(w.slip_target[i], tr.slip[13:23])


def test_split_is_by_trial_and_excludes_test_objects(trials: list[Trial]) -> None:
    s = split_trials(trials, val_fraction=0.4, seed=0)
    train, val, test = ({t.trial_id for t in part} for part in (s.train, s.val, s.test))
    assert train
    assert val
    assert test
    assert not (train & val)
    assert not (train & test)
    assert not (val & test)
    assert train | val | test == {t.trial_id for t in trials}
    assert not any(is_test_object(t.object_name) for t in s.train + s.val)
    assert all(is_test_object(t.object_name) for t in s.test)
    # Windows of one trial never straddle the split.
    wt, wv = make_windows(s.train), make_windows(s.val)
    assert not {wt.trial_ids[i] for i in wt.trial_index} & {wv.trial_ids[i] for i in wv.trial_index}
    # Name matching is insensitive to spelling ("Cup-a-Soup" vs "CupASoup").
    assert all(is_test_object(n.upper().replace("-", "_")) for n in TEST_OBJECTS)
    # Same seed, same split; another seed may differ but keeps the guarantees.
    assert split_trials(trials, 0.4, seed=0).ids() == s.ids()


# Tiny data: its validation windows hold no slip, so the threshold calibration warns.
@pytest.mark.filterwarnings("ignore:no threshold reaches slip recall")
def test_training_lowers_the_loss_and_writes_a_run(run_dir: Path) -> None:
    m = json.loads((run_dir / "metrics.json").read_text())
    for phase in ("actp", "classifier"):
        hist = m[phase]["history"]
        assert len(hist) == 4
        assert hist[-1]["train_loss"] < hist[0]["train_loss"], phase
        assert m[phase]["best_val_loss"] <= hist[0]["val_loss_pred"]
    assert "val_loss_gt" in m["classifier"]["history"][0]
    assert m["data"]["test"]["trials"] >= 1
    assert m["data"]["train"]["windows"] > 0
    split = json.loads((run_dir / "split.json").read_text())
    assert not set(split["train"]) & set(split["val"])
    for f in ("actp.pt", "classifier.pt", "actp_state.pt", "classifier_state.pt"):
        assert (run_dir / f).is_file()


def test_training_from_python_never_writes_over_a_finished_run(
    run_dir: Path, trials: list[Trial]
) -> None:
    from slipmpc import InputError
    from slipmpc.models.train import train_models

    before = (run_dir / "actp.pt").read_bytes()
    with pytest.raises(InputError, match=r"already holds a training run \(actp.pt, .*resume=True"):
        train_models(trials, run_dir)
    assert (run_dir / "actp.pt").read_bytes() == before


# Tiny data: its validation windows hold no slip, so the threshold calibration warns.
@pytest.mark.filterwarnings("ignore:no threshold reaches slip recall")
def test_resume_continues_where_the_run_stopped(dataset: Path, tmp_path: Path) -> None:
    base = ["--data", str(dataset), "--out", str(tmp_path), "--hidden", "8"]
    base += ["--classifier-epochs", "1", "--batch-size", "64", "--val-fraction", "0.4"]
    assert train_main([*base, "--epochs", "1"]) == 0
    first = json.loads((tmp_path / "metrics.json").read_text())["actp"]["history"]
    assert train_main([*base, "--epochs", "2", "--resume"]) == 0
    hist = json.loads((tmp_path / "metrics.json").read_text())["actp"]["history"]
    assert [h["epoch"] for h in hist] == [1, 2]
    assert hist[0] == first[0]


def test_export_and_evaluate_trained_models(run_dir: Path, dataset: Path, tmp_path: Path) -> None:
    onnx_dir = tmp_path / "onnx"
    assert export_main(["--run", str(run_dir), "--out", str(onnx_dir), "--data", str(dataset)]) == 0
    for kind in ("actp", "slip_classifier", "actp_slip", "actp_encode", "actp_rollout"):
        assert (onnx_dir / f"{kind}.onnx").is_file()
    out = tmp_path / "eval.json"
    md = tmp_path / "eval.md"
    argv = ["--data", str(dataset), "--onnx-dir", str(onnx_dir), "--out", str(out)]
    argv += ["--markdown", str(md), "--split", str(run_dir / "split.json")]
    assert evaluate_main(argv) == 0
    res = json.loads(out.read_text())["thresholds"]["0.5"]
    split = json.loads((run_dir / "split.json").read_text())
    assert res["objects"], "no objects evaluated"
    for r in res["objects"].values():
        assert len(r["actp_mae_per_step"]) == 10
        assert len(r["classifier_pred"]["per_step"]) == 10
        assert r["actp_mae"] >= 0
        assert r["set"] in ("test", "train-val")
        fa = r["false_alarms_pred"]
        assert (
            sum(b["false_alarms"] for b in fa["by_max_rotation_deg"].values()) == fa["false_alarms"]
        )
        assert fa["by_max_rotation_deg"][">=6"]["negatives"] == 0  # 6° is the slip label
    assert "test" in res["pooled"]
    assert sum(r["trials"] for r in res["objects"].values()) == len(split["val"]) + len(
        split["test"]
    )
    assert "| object |" in md.read_text()


def test_exported_classifier_carries_the_calibrated_threshold(
    run_dir: Path, tmp_path: Path
) -> None:
    # The controller's default slip threshold comes from this metadata key, so both export
    # paths (`train --export` and `export --run`) must write it.
    from slipmpc.model_files import THRESHOLD_KEY, load_session, metadata
    from slipmpc.models.checkpoint import load_model

    _, meta = load_model(run_dir / "classifier.pt", "slip_classifier")
    expected = str(meta[THRESHOLD_KEY])
    assert export_main(["--run", str(run_dir), "--out", str(tmp_path), "--no-extras"]) == 0
    for path in (run_dir / "onnx" / "slip_classifier.onnx", tmp_path / "slip_classifier.onnx"):
        md = metadata(load_session(path, "slip_classifier"))
        assert md[THRESHOLD_KEY] == expected, path
        assert md["trained"] == "true"


def test_export_parity_on_real_windows(run_dir: Path, trials: list[Trial], tmp_path: Path) -> None:
    from slipmpc.models.checkpoint import load_model
    from slipmpc.models.export import export_models

    actp, _ = load_model(run_dir / "actp.pt", "actp")
    clf, _ = load_model(run_dir / "classifier.pt", "slip_classifier")
    report = export_models(actp, clf, tmp_path, windows=make_windows(trials), extras=False)  # type: ignore[arg-type]
    assert report["parity"]["actp"] <= PARITY_TOL
    assert report["parity"]["slip_classifier"] <= PARITY_TOL
    assert set(report["files"]) == {"actp", "slip_classifier"}


def test_bad_data_file_gives_clear_error(tmp_path: Path) -> None:
    from slipmpc import ModelFileError

    with pytest.raises(ModelFileError, match="does not exist"):
        load_trials(tmp_path / "none.h5")
    p = tmp_path / "x.h5"
    p.write_text("not hdf5")
    with pytest.raises(ModelFileError, match="not a readable HDF5"):
        load_trials(p)


def test_threshold_calibration_warns_when_recall_cannot_be_reached() -> None:
    from slipmpc.models.train import recall_threshold

    prob = np.linspace(0.1, 0.9, 20, dtype=np.float32).reshape(4, 5)
    target = np.zeros((4, 5), dtype=bool)
    target[1, 2] = True
    # Slip anywhere in window 1, whose largest probability is 0.479: the largest threshold.
    assert recall_threshold(prob, target)["threshold"] == 0.47
    # No slip in the validation windows: it stored 0.01 without a word.
    with pytest.warns(UserWarning, match=r"no threshold reaches slip recall 0.9 .*0 of 4"):
        out = recall_threshold(prob, np.zeros((4, 5), dtype=bool))
    assert out["threshold"] == 0.01
