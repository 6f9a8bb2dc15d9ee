"""The slip-classifier ensemble: bootstrap members, calibration, ONNX export, int8 graph."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

import torch  # noqa: E402

from model_factories import random_normalisation  # noqa: E402
from slipmpc import InputError, ModelFileError, ShapeError  # noqa: E402
from slipmpc import model_files as mf  # noqa: E402
from slipmpc.cli import main as cli_main  # noqa: E402
from slipmpc.models.actp import ACTP  # noqa: E402
from slipmpc.models.checkpoint import save_model  # noqa: E402
from slipmpc.models.classifier import SlipClassifier  # noqa: E402
from slipmpc.models.ensemble import (  # noqa: E402
    ENSEMBLE_FILE,
    ENSEMBLE_ID_KEY,
    ENSEMBLE_METRICS_FILE,
    EnsembleConfig,
    EnsembleNormalisation,
    EnsembleTrainConfig,
    RolloutSlipEnsemble,
    SlipEnsemble,
    bootstrap_index,
    calibrate,
    import_ensemble,
    load_ensemble,
    predict_members,
    train_ensemble,
)
from slipmpc.models.export import (  # noqa: E402
    PARITY_TOL,
    export_ensemble,
    export_models,
    export_random,
    export_random_ensemble,
    random_models,
)
from slipmpc.models.train import predict_frames  # noqa: E402
from slipmpc.models.windows import Trial, make_windows  # noqa: E402

K = 3
ENS_THRESHOLD = 0.37


def tiny_models(seed: int = 0) -> tuple[ACTP, SlipClassifier, SlipEnsemble]:
    """Random ACTP (hidden 16), classifier (12) and a 3-member ensemble (hidden 8), all with
    non-trivial normalisation."""
    actp, clf = random_models(16, seed, classifier_hidden=12)
    norm = random_normalisation(clf.feature_index.tolist(), seed)
    actp.set_normalisation(norm)
    clf.set_normalisation(norm)
    torch.manual_seed(seed + 100)
    ens = SlipEnsemble(EnsembleConfig(members=K, hidden=8, fc_hidden=6)).eval()
    rng = np.random.default_rng(seed)
    ens.set_normalisation(
        EnsembleNormalisation(
            feature_mean=rng.normal(0, 1, 32).tolist(),
            feature_std=rng.uniform(0.5, 2, 32).tolist(),
            action_mean=rng.normal(0, 0.1, 6).tolist(),
            action_std=rng.uniform(0.1, 0.5, 6).tolist(),
        )
    )
    return actp, clf.eval(), ens


def synthetic_trials(n: int = 14, steps: int = 32, seed: int = 0) -> list[Trial]:
    """Trials of two training objects whose slip label follows the commanded x speed."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        action = (rng.normal(size=(steps, 6)) * 0.2).astype(np.float32)
        action[:, 0] += np.linspace(0, rng.uniform(-0.6, 0.6), steps, dtype=np.float32)
        tactile = (rng.normal(size=(steps, 48)) + np.cumsum(action[:, :1], axis=0)).astype(
            np.float32
        )
        out.append(
            Trial(
                trial_id=f"syn/trial_{i:03d}",
                object_name=("Grissini", "Cornflour")[i % 2],
                tactile=tactile,
                robot=action + 0.01,
                action=action,
                slip=np.abs(action[:, 0]) > 0.3,
            )
        )
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, dict, tuple]:
    """Tiny models exported (contract + extras) with the ensemble graphs beside them."""
    out = tmp_path_factory.mktemp("ensemble_onnx")
    actp, clf, ens = tiny_models()
    base = export_models(actp, clf, out, meta={mf.THRESHOLD_KEY: "0.5"})
    emeta = {mf.THRESHOLD_KEY: ENS_THRESHOLD, "kappa": 1.0}
    report = export_ensemble(
        actp, clf, ens, out, meta={mf.THRESHOLD_KEY: "0.5"}, ensemble_meta=emeta
    )
    return out, base, report, (actp, clf, ens)


def state_feeds(actp: ACTP, batch: int, seed: int = 1) -> dict[str, np.ndarray]:
    g = torch.Generator().manual_seed(seed)
    tc = actp.tactile_center + actp.tactile_scale * torch.randn(batch, 10, 48, generator=g)
    rc = actp.twist_mean + actp.twist_std * torch.randn(batch, 10, 6, generator=g)
    with torch.no_grad():
        state = actp.encode(tc, rc)
    return {n: s.numpy() for n, s in zip(mf.STATE_NAMES, state, strict=True)}


def random_actions(actp: ACTP, n: int, seed: int = 2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m, d = actp.twist_mean.numpy(), actp.twist_std.numpy()
    return (m + d * rng.normal(size=(n, 10, 6))).astype(np.float32)


# -- members, bootstrap, calibration -------------------------------------------------------


def test_bootstrap_resamples_trials_not_windows() -> None:
    trial_index = np.repeat(np.arange(10), 7)  # 10 trials of 7 windows
    a, ca = bootstrap_index(trial_index, 10, seed=0)
    b, cb = bootstrap_index(trial_index, 10, seed=1)
    assert ca.sum() == cb.sum() == 10
    assert not np.array_equal(ca, cb)
    # Whole trials: each trial's windows appear exactly as often as the trial was drawn.
    for index, counts in ((a, ca), (b, cb)):
        assert len(index) == 7 * counts.sum()
        np.testing.assert_array_equal(np.bincount(trial_index[index], minlength=10), 7 * counts)
    with pytest.raises(InputError, match="zero trials"):
        bootstrap_index(trial_index, 0, seed=0)


def test_calibrated_threshold_reaches_recall_on_its_data() -> None:
    rng = np.random.default_rng(0)
    target = rng.random((300, 10)) < 0.08
    members = np.clip(0.3 * target[:, None, :] + rng.uniform(0, 0.6, (300, K, 10)), 0, 1).astype(
        np.float32
    )
    thresholds = calibrate(members, target)
    assert set(thresholds) == {"0", "0.5", "1", "2", "3"}
    anywhere = target.any(axis=1)
    previous = 0.0
    for kappa in (0.0, 0.5, 1.0, 2.0, 3.0):
        th = thresholds[f"{kappa:g}"]["threshold"]
        assert th is not None
        hit = (mf.ensemble_bound(members, kappa) >= th).any(axis=1)
        assert hit[anywhere].mean() >= 0.9
        # A larger κ raises the bound everywhere, so its threshold cannot be lower.
        assert th >= previous
        previous = th


def test_bound_is_monotone_in_kappa(exported: tuple[Path, dict, dict, tuple]) -> None:
    out, _, _, (actp, _, _) = exported
    sess = mf.load_session(out / mf.file_name(mf.ENSEMBLE_KIND), mf.ENSEMBLE_KIND)
    _, members = sess.run(None, {**state_feeds(actp, 1), "actions": random_actions(actp, 40)})
    assert members.shape == (40, K, 10)
    np.testing.assert_allclose(mf.ensemble_bound(members, 0.0), members.mean(axis=1), atol=1e-7)
    bounds = [mf.ensemble_bound(members, k) for k in (0.0, 0.5, 1.0, 2.0, 3.0)]
    for lo, hi in itertools.pairwise(bounds):
        assert np.all(hi >= lo)
    assert np.any(bounds[-1] > bounds[0])
    np.testing.assert_allclose(
        bounds[2], members.mean(axis=1) + members.std(axis=1, ddof=0), atol=1e-6
    )
    with pytest.raises(ShapeError, match=r"\[N, K, T\]"):
        mf.ensemble_bound(members[:, 0])
    with pytest.raises(InputError, match="kappa"):
        mf.ensemble_bound(members, -1.0)


def test_members_differ_and_training_writes_a_run(tmp_path: Path) -> None:
    trials = synthetic_trials()
    actp, _, _ = tiny_models()
    cfg = EnsembleTrainConfig(members=K, hidden=8, fc_hidden=6, epochs=3, patience=2)
    ens, metrics = train_ensemble(actp, trials[:10], trials[10:], tmp_path, cfg)
    assert (tmp_path / ENSEMBLE_FILE).is_file()
    assert (tmp_path / ENSEMBLE_METRICS_FILE).is_file()
    rows = metrics["members"]
    assert [r["member"] for r in rows] == list(range(K))
    assert len({r["seed"] for r in rows}) == K
    assert all(np.isfinite(r["best_val_loss"]) and r["epochs_run"] >= 1 for r in rows)
    assert all(r["distinct_trials"] < 10 for r in rows)  # a bootstrap rarely draws every trial
    # Own seed, own resample, own initialisation: the members' weights and outputs differ.
    w = [ens.member(k).lstm.weight_ih_l0.detach() for k in range(K)]
    assert not torch.allclose(w[0], w[1])
    assert not torch.allclose(w[1], w[2])
    wv = make_windows(trials[10:])
    probs = predict_members(ens, predict_frames(actp, wv), wv.actions)
    assert probs.shape == (len(wv), K, 10)
    assert probs.std(axis=1).max() > 1e-3
    # The calibrated bound reaches recall 0.9 on the validation windows it was calibrated on.
    loaded, meta = load_ensemble(tmp_path / ENSEMBLE_FILE)
    th = meta[mf.THRESHOLD_KEY]
    assert th == metrics["threshold_recall90"]["threshold"]
    bound = mf.ensemble_bound(predict_members(loaded, predict_frames(actp, wv), wv.actions), 1.0)
    anywhere = wv.slip_target.any(axis=1)
    assert anywhere.sum() > 0
    assert (bound >= th).any(axis=1)[anywhere].mean() >= 0.9
    saved = json.loads((tmp_path / ENSEMBLE_METRICS_FILE).read_text())
    assert saved["members"][0]["wall_time_s"] >= 0
    # Training again without resume would replace the ensemble: refused, the file kept.
    before = (tmp_path / ENSEMBLE_FILE).read_bytes()
    with pytest.raises(InputError, match=r"already holds a training run \(ensemble.pt, "):
        train_ensemble(actp, trials[:10], trials[10:], tmp_path, cfg)
    assert (tmp_path / ENSEMBLE_FILE).read_bytes() == before
    # Resuming a finished run retrains nothing and gives the same ensemble.
    again, _ = train_ensemble(actp, trials[:10], trials[10:], tmp_path, cfg, resume=True)
    for k, v in ens.state_dict().items():
        torch.testing.assert_close(again.state_dict()[k], v, rtol=0, atol=0)


def test_config_and_checkpoint_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="members must be >= 1"):
        EnsembleConfig(members=0)
    with pytest.raises(InputError, match="kappa must be a finite number >= 0"):
        EnsembleTrainConfig(kappa=-1)
    with pytest.raises(ModelFileError, match="slipmpc train-ensemble"):
        load_ensemble(tmp_path / "missing.pt")
    torch.save({"x": 1}, tmp_path / "foreign.pt")
    with pytest.raises(ModelFileError, match="not a slipmpc ensemble"):
        load_ensemble(tmp_path / "foreign.pt")
    _, _, ens = tiny_models()
    with pytest.raises(ShapeError, match=r"actions must have shape \[2, 10, 6\]"):
        ens(torch.zeros(2, 10, 48), torch.zeros(2, 9, 6))


# -- export --------------------------------------------------------------------------------


def test_export_contract_names_shapes_and_dynamic_batch(
    exported: tuple[Path, dict, dict, tuple],
) -> None:
    out, _, report, (actp, _, _) = exported
    for kind in (mf.ENSEMBLE_KIND, mf.ENSEMBLE_CONTRACT_KIND):
        path = out / mf.file_name(kind)
        assert report["files"][kind] == str(path)
        onnx.checker.check_model(onnx.load(str(path)), full_check=True)
        sess = mf.load_session(path, kind)
        ins, outs = mf.GRAPH_IO[kind]
        assert [i.name for i in sess.get_inputs()] == list(ins)
        assert [o.name for o in sess.get_outputs()] == list(outs)
        for i in sess.get_inputs():
            assert i.type == "tensor(float)"
            assert isinstance(i.shape[0], str), f"{kind}: {i.name} batch axis must be dynamic"
        members = sess.get_outputs()[1]
        assert isinstance(members.shape[0], str)
        assert members.shape[1:] == [K, 10]
    rollout = mf.load_session(out / mf.file_name(mf.ENSEMBLE_KIND), mf.ENSEMBLE_KIND)
    assert [i.shape[1:] for i in rollout.get_inputs()][-1] == [10, 6]
    for state_batch, n in ((1, 1), (1, 17), (5, 5)):
        feeds = {**state_feeds(actp, state_batch), "actions": random_actions(actp, n)}
        pred, members = mf.run(rollout, feeds)
        assert pred.shape == (n, 10, 48)
        assert members.shape == (n, K, 10)
        assert members.dtype == np.float32
        assert np.all((members > 0) & (members < 1))
    contract = mf.load_session(out / mf.file_name(mf.ENSEMBLE_CONTRACT_KIND), "actp_ensemble")
    for b in (1, 6):
        rng = np.random.default_rng(b)
        feeds = {
            "tactile_context": rng.normal(size=(b, 10, 48)),
            "robot_context": rng.normal(size=(b, 10, 6)) * 0.1,
            "actions": rng.normal(size=(b, 10, 6)) * 0.1,
        }
        pred, members = mf.run(contract, feeds)
        assert pred.shape == (b, 10, 48)
        assert members.shape == (b, K, 10)


def test_parity_with_torch_and_broadcast(exported: tuple[Path, dict, dict, tuple]) -> None:
    out, _, report, (actp, _, ens) = exported
    assert set(report["parity"]) == {mf.ENSEMBLE_KIND, mf.ENSEMBLE_CONTRACT_KIND}
    assert report["max_abs_err"] <= PARITY_TOL
    sess = mf.load_session(out / mf.file_name(mf.ENSEMBLE_KIND), mf.ENSEMBLE_KIND)
    one = state_feeds(actp, 1, seed=7)
    actions = random_actions(actp, 9, seed=8)
    got = sess.run(None, {**one, "actions": actions})
    tiled = {k: np.repeat(v, 9, axis=0) for k, v in one.items()}
    same = sess.run(None, {**tiled, "actions": actions})
    with torch.no_grad():
        want = RolloutSlipEnsemble(actp, ens)(
            *(torch.from_numpy(v) for v in tiled.values()), torch.from_numpy(actions)
        )
    for g, s, w in zip(got, same, want, strict=True):
        np.testing.assert_allclose(g, s, rtol=0, atol=1e-6)  # state batch 1 == tiled state
        np.testing.assert_allclose(g, w.numpy(), rtol=0, atol=PARITY_TOL)


def test_metadata_belongs_with_the_export(exported: tuple[Path, dict, dict, tuple]) -> None:
    out, base, report, (_, _, ens) = exported
    kinds = ("actp", *mf.SPLIT_KINDS, mf.ENSEMBLE_KIND, mf.ENSEMBLE_CONTRACT_KIND)
    metas = mf.ensure_one_export({out / mf.file_name(k): k for k in kinds})  # one model id
    assert report["model_id"] == base["model_id"]
    for kind in (mf.ENSEMBLE_KIND, mf.ENSEMBLE_CONTRACT_KIND):
        meta = metas[out / mf.file_name(kind)]
        assert meta[mf.MODEL_ID_KEY] == base["model_id"]
        assert meta[mf.KIND_KEY] == kind
        assert meta[mf.ENSEMBLE_MEMBERS_KEY] == str(K)
        assert meta[mf.ENSEMBLE_KAPPA_KEY] == "1.0"
        assert mf.slip_threshold(meta) == ENS_THRESHOLD  # the bound's, not the classifier's
        assert mf.ensemble_info(meta) == (K, 1.0)
        assert meta[ENSEMBLE_ID_KEY] == report["ensemble_id"]
        assert meta["ensemble_hidden"] == str(ens.config.hidden)
    assert mf.slip_threshold(metas[out / mf.file_name("actp_rollout_slip")]) == 0.5
    with pytest.raises(ModelFileError, match="not an ensemble graph"):
        mf.ensemble_info(metas[out / "actp.onnx"])


def test_file_names_and_missing_graphs(tmp_path: Path) -> None:
    assert mf.file_name(mf.ENSEMBLE_KIND) == "actp_rollout_slip_ensemble.onnx"
    assert mf.file_name(mf.ENSEMBLE_KIND, "small") == "actp_rollout_slip_ensemble_small.onnx"
    assert mf.file_name(mf.ENSEMBLE_CONTRACT_KIND, "small") == "actp_ensemble_small.onnx"
    assert mf.file_name(mf.ENSEMBLE_INT8_KIND) == "actp_rollout_slip_ensemble_int8.onnx"
    assert (
        mf.file_name(mf.ENSEMBLE_INT8_KIND, "small") == "actp_rollout_slip_ensemble_small_int8.onnx"
    )
    assert set(mf.ENSEMBLE_KINDS) <= set(mf.GRAPH_IO)
    with pytest.raises(ModelFileError, match="slipmpc train-ensemble"):
        mf.ensemble_rollout(tmp_path)
    with pytest.raises(ModelFileError, match="slipmpc quantize"):
        mf.ensemble_rollout(tmp_path, "small", "int8")


def test_export_checks_the_ensemble_belongs_to_the_actp(tmp_path: Path) -> None:
    actp, clf, ens = tiny_models()
    other, _, _ = tiny_models(seed=1)
    meta = {mf.THRESHOLD_KEY: 0.4, "actp_id": "0123456789abcdef"}
    with pytest.raises(InputError, match="another ACTP"):
        export_ensemble(actp, clf, ens, tmp_path, ensemble_meta=meta)
    with pytest.raises(InputError, match="not calibrated"):
        export_ensemble(other, clf, ens, tmp_path, ensemble_meta={})


def test_import_rebuilds_the_ensemble(exported: tuple[Path, dict, dict, tuple]) -> None:
    out, _, _, (actp, _, ens) = exported
    rebuilt, meta = import_ensemble(out / mf.file_name(mf.ENSEMBLE_KIND), actp)
    assert meta[mf.ENSEMBLE_MEMBERS_KEY] == str(K)
    want = ens.state_dict()
    assert rebuilt.state_dict().keys() == want.keys()
    for k, v in rebuilt.state_dict().items():
        torch.testing.assert_close(v, want[k], rtol=0, atol=0, msg=k)
    other, _, _ = tiny_models(seed=1)
    with pytest.raises(ModelFileError, match="do not reproduce the graph"):
        import_ensemble(out / mf.file_name(mf.ENSEMBLE_KIND), other)


def test_random_ensemble_belongs_with_the_random_export(tmp_path: Path) -> None:
    export_random(tmp_path, hidden=16, seed=4)
    report = export_random_ensemble(tmp_path, hidden=16, seed=4, members=2, ensemble_hidden=8)
    assert report["members"] == 2
    kinds = (*mf.SPLIT_KINDS, mf.ENSEMBLE_KIND)
    metas = mf.ensure_one_export({tmp_path / mf.file_name(k): k for k in kinds})
    meta = metas[tmp_path / mf.file_name(mf.ENSEMBLE_KIND)]
    assert mf.threshold_or_default(meta) == mf.DEFAULT_SLIP_THRESHOLD
    assert mf.ensemble_info(meta) == (2, 1.0)


def test_export_removes_ensemble_graphs_of_other_weights(tmp_path: Path) -> None:
    actp, clf, ens = tiny_models()
    export_models(actp, clf, tmp_path, extras=False)
    export_ensemble(actp, clf, ens, tmp_path, ensemble_meta={mf.THRESHOLD_KEY: 0.3})
    # The same weights again: the ensemble graphs stay.
    assert export_models(actp, clf, tmp_path, extras=False)["removed_stale"] == []
    other, clf2, _ = tiny_models(seed=3)
    report = export_models(other, clf2, tmp_path, extras=False)
    assert sorted(report["removed_stale"]) == [
        "actp_ensemble.onnx",
        "actp_rollout_slip_ensemble.onnx",
    ]


# -- int8, command line --------------------------------------------------------------------


@pytest.mark.slow
def test_int8_ensemble_graph_is_close_to_fp32(
    exported: tuple[Path, dict, dict, tuple], tmp_path: Path
) -> None:
    import shutil

    out, base, _, _ = exported
    models = tmp_path / "m"
    shutil.copytree(out, models)
    assert cli_main(["quantize", "--models", str(models), "--json", str(tmp_path / "q.json")]) == 0
    path = models / mf.file_name(mf.ENSEMBLE_INT8_KIND)
    sess = mf.load_session(path, mf.ENSEMBLE_INT8_KIND)
    meta = mf.metadata(sess)
    assert meta["precision"] == "int8"
    assert meta[mf.KIND_KEY] == mf.ENSEMBLE_INT8_KIND
    assert meta[mf.MODEL_ID_KEY] == base["model_id"]
    assert mf.slip_threshold(meta) == ENS_THRESHOLD
    ops = {n.op_type for n in onnx.load(str(path)).graph.node}
    assert {"DynamicQuantizeLSTM", "MatMulInteger"} <= ops
    assert "LSTM" not in ops
    report = json.loads((tmp_path / "q.json").read_text())["ensemble"]
    assert report["float_parity"] <= PARITY_TOL
    for name in ("random_b1", "random_b64"):
        assert 0 < report[name]["members_max_abs"] < 0.1
        assert report[name]["bound_mean_abs"] < 0.02
    fp32 = mf.load_session(models / mf.file_name(mf.ENSEMBLE_KIND), mf.ENSEMBLE_KIND)
    actp = exported[3][0]
    feeds = {**state_feeds(actp, 1), "actions": random_actions(actp, 16)}
    np.testing.assert_allclose(sess.run(None, feeds)[1], fp32.run(None, feeds)[1], atol=0.1)
    assert not (models / (path.name + ".partial")).exists()


@pytest.mark.slow
def test_command_line_train_export_quantize(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``slipmpc train-ensemble`` → ``slipmpc export --run`` → ``slipmpc quantize``."""
    import slipmpc.models.data as data

    trials = synthetic_trials()
    run = tmp_path / "run"
    actp, clf, _ = tiny_models()
    save_model(run / "actp.pt", actp)
    save_model(run / "classifier.pt", clf, {mf.THRESHOLD_KEY: 0.5})
    ids = {"train": [t.trial_id for t in trials[:10]], "val": [t.trial_id for t in trials[10:]]}
    (run / "split.json").write_text(json.dumps({**ids, "test": []}))
    fake = tmp_path / "syn.h5"
    fake.write_bytes(b"stand-in: load_trials is patched")
    monkeypatch.setattr(data, "load_trials", lambda paths, **kw: trials)
    argv = ["train-ensemble", "--run", str(run), "--data", str(fake), "--members", "2"]
    assert cli_main([*argv, "--hidden", "8", "--epochs", "2"]) == 0
    metrics = json.loads((run / ENSEMBLE_METRICS_FILE).read_text())
    assert len(metrics["members"]) == 2
    assert metrics["config"]["hidden"] == 8
    out = tmp_path / "onnx"
    assert cli_main(["export", "--run", str(run), "--out", str(out), "--variant", "small"]) == 0
    names = {p.name for p in out.glob("*.onnx")}
    assert {"actp_rollout_slip_ensemble_small.onnx", "actp_ensemble_small.onnx"} <= names
    meta = mf.read_metadata(out / "actp_rollout_slip_ensemble_small.onnx", mf.ENSEMBLE_KIND)
    _, emeta = load_ensemble(run / ENSEMBLE_FILE)
    assert mf.slip_threshold(meta) == emeta[mf.THRESHOLD_KEY]
    assert cli_main(["quantize", "--models", str(out), "--variant", "small"]) == 0
    assert (out / "actp_rollout_slip_ensemble_small_int8.onnx").is_file()
    # A split that names trials the data does not hold: a clear error (exit 2).
    (run / "split.json").write_text(json.dumps({"train": ["x/1"], "val": ["x/2"], "test": []}))
    assert cli_main(argv) == 2
