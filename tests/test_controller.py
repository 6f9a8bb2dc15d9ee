"""The Rust controller against onnxruntime called from Python, on models exported by the
project's own export code; determinism; bad inputs and missing or malformed models."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

import slipmpc
from slipmpc import (
    ModelFileError,
    NonFiniteError,
    OnnxRuntimeError,
    ParameterError,
    ProactiveController,
    ReactiveTrajectoryController,
    ShapeError,
)

STATE = ("lstm1_h", "lstm1_c", "lstm2_h", "lstm2_c", "last_tactile", "robot_state")


def export_random(out: Path, hidden: int, seed: int) -> None:
    """Random models of the real architecture (needs torch: the `train` extra)."""
    pytest.importorskip("torch")
    from slipmpc.models.export import export_random as export

    export(out, hidden=hidden, seed=seed)


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("models")
    export_random(out, hidden=32, seed=3)
    return out


@pytest.fixture(scope="module")
def contract_models(models: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("contract")
    for name in ("actp.onnx", "slip_classifier.onnx"):
        shutil.copy(models / name, out / name)
    return out


def inputs(seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    tactile = rng.normal(scale=0.5, size=(10, 48)).astype(np.float32)
    robot = rng.normal(scale=0.05, size=(10, 6)).astype(np.float32)
    reference = np.tile(np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.2], np.float32), (10, 1))
    observed = robot[-1].copy()
    return tactile, robot, reference, observed


def session(path: Path) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def python_slip(models: Path, tactile, robot, plans: np.ndarray) -> np.ndarray:
    """Slip probabilities [N, 10] of plans [N, 10, 6] through the contract graphs."""
    n = plans.shape[0]
    pred = session(models / "actp.onnx").run(
        ["tactile_pred"],
        {
            "tactile_context": np.repeat(tactile[None], n, 0),
            "robot_context": np.repeat(robot[None], n, 0),
            "actions": plans.astype(np.float32),
        },
    )[0]
    return session(models / "slip_classifier.onnx").run(["slip_prob"], {"tactile": pred})[0]


def python_split_slip(models: Path, tactile, robot, plans: np.ndarray) -> np.ndarray:
    state = session(models / "actp_encode.onnx").run(
        list(STATE), {"tactile_context": tactile[None], "robot_context": robot[None]}
    )
    feeds = dict(zip(STATE, state, strict=True)) | {"actions": plans.astype(np.float32)}
    return session(models / "actp_rollout_slip.onnx").run(["slip_prob"], feeds)[0]


def test_fast_path_agrees_with_onnxruntime_from_python(models: Path, contract_models: Path):
    tactile, robot, reference, observed = inputs()
    # Without gentle bends the fast path's plan is the reference projected onto the bounds
    # alone (with them, also onto the caps: test_follow_executes_the_projected_reference).
    split = ProactiveController.from_pretrained(models, threshold=1.0, gentle_bends=False)
    contract = ProactiveController.from_pretrained(
        contract_models, threshold=1.0, gentle_bends=False
    )
    assert (split.mode, contract.mode) == ("split", "contract")
    a = split.step(tactile, robot, reference, observed)
    b = contract.step(tactile, robot, reference, observed)
    assert not a.optimised
    assert a.feasible
    assert a.evaluations == 1
    # The executed plan is the reference projected onto the default bounds from `observed`.
    expected_plan = slipmpc.project_acceleration(
        reference, observed, split.config.lower, split.config.upper
    )
    np.testing.assert_allclose(a.plan, expected_plan, atol=1e-6)
    np.testing.assert_array_equal(a.command, a.plan[0])
    reference_py = python_slip(models, tactile, robot, a.plan[None])[0]
    np.testing.assert_allclose(a.slip_prob, reference_py, atol=1e-5)
    np.testing.assert_allclose(b.slip_prob, reference_py, atol=1e-5)
    np.testing.assert_allclose(
        python_split_slip(models, tactile, robot, a.plan[None])[0], reference_py, atol=1e-5
    )


def test_full_optimisation_is_consistent_and_bounded(models: Path):
    tactile, robot, reference, observed = inputs(1)
    # A threshold below the random model's output forces the full search.
    ctl = ProactiveController.from_pretrained(models, threshold=0.05, samples=32, elites=4)
    r = ctl.step(tactile, robot, reference, observed)
    assert r.optimised
    assert r.iterations == 3
    assert r.evaluations == 1 + 32 + 21 + 14
    assert r.plan.shape == (10, 6)
    assert r.slip_prob.shape == (10,)
    assert r.elapsed_ms > 0
    assert r.rov >= 0
    # The reported probabilities are the model's for the returned plan, and so is feasibility.
    np.testing.assert_allclose(
        r.slip_prob, python_slip(models, tactile, robot, r.plan[None])[0], atol=1e-5
    )
    assert r.feasible == bool(np.all(r.slip_prob < 0.05))
    steps = np.diff(np.vstack([observed, r.plan]), axis=0)
    assert np.all(steps >= np.array(ctl.config.lower) - 1e-6)
    assert np.all(steps <= np.array(ctl.config.upper) + 1e-6)


def test_bends_are_never_faster_than_the_reference(models: Path):
    """By default (``hasten`` off) no step of a plan is faster than the reference's; the
    option that allows it is passed through (its effect: the core's
    ``bends_hasten_only_when_allowed``)."""
    tactile, robot, _, _ = inputs(1)
    reference = np.tile(np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.2], np.float32), (10, 1))
    observed = reference[0].copy()  # a reference the bounds can follow from here
    cap = float(np.linalg.norm(reference[0, :3]))
    assert ProactiveController.from_pretrained(models, hasten=True).config.hasten
    for seed in range(4):
        ctl = ProactiveController.from_pretrained(
            models, threshold=0.05, samples=32, elites=4, seed=seed, min_risk_reduction=0.0
        )
        assert not ctl.config.hasten
        r = ctl.step(tactile, robot, reference, observed)
        assert r.optimised
        assert np.all(np.linalg.norm(r.plan[:, :3], axis=1) <= cap + 1e-5)


@pytest.mark.parametrize("gentle", [False, True])
def test_follow_executes_the_projected_reference(models: Path, gentle: bool):
    """Where ``step`` bends, ``follow`` executes the reference projected onto the bounds (never
    onto the gentle caps, which would slow the first steps here) and reports the slip
    predicted for it."""
    tactile, robot, reference, observed = inputs(1)
    ctl = ProactiveController.from_pretrained(
        models, threshold=0.05, min_risk_reduction=0, gentle_bends=gentle
    )
    assert ctl.step(tactile, robot, reference, observed).optimised
    r = ctl.follow(tactile, robot, reference, observed)
    assert (r.optimised, r.accepted, r.iterations, r.evaluations) == (False, False, 0, 1)
    lb, ub = ctl.config.lower, ctl.config.upper
    projected = slipmpc.project_acceleration(reference[None], observed, lb=lb, ub=ub)[0]
    np.testing.assert_allclose(r.plan, projected, atol=1e-6)
    np.testing.assert_allclose(r.command, projected[0], atol=1e-6)
    if gentle:  # the caps would bind here: the gap to the reference is 0.3 m/s
        caps = _gentle_caps(reference, ctl.config)
        assert np.any(_peak_change(r.plan, observed) > caps * 1.01)
    np.testing.assert_allclose(
        r.slip_prob, python_slip(models, tactile, robot, projected[None])[0], atol=1e-5
    )
    assert r.feasible == bool(np.all(r.slip_prob < 0.05))
    with pytest.raises(ShapeError, match="reference"):
        ctl.follow(tactile, robot, reference[:5], observed)
    bad = tactile.copy()
    bad[0, 0] = np.nan
    with pytest.raises(NonFiniteError):
        ctl.follow(bad, robot, reference, observed)


def _peak_change(plan: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """[linear m/s, angular rad/s]: the largest norm of a step's twist change."""
    d = np.diff(np.vstack([observed, plan]).astype(np.float64), axis=0)
    return np.array(
        [np.linalg.norm(d[:, :3], axis=1).max(), np.linalg.norm(d[:, 3:], axis=1).max()]
    )


def _gentle_caps(reference: np.ndarray, config: slipmpc.OptimiserConfig) -> np.ndarray:
    """The caps of the first step (no last reference): the reference's own largest change
    between rows + 25 %, at least a fifth of the smallest bound of each part."""
    bound = np.minimum(np.array(config.upper), -np.array(config.lower))
    floor = 0.2 * np.array([bound[:3].min(), bound[3:].min()])
    return np.maximum(_peak_change(reference[1:], reference[0]) * 1.25, floor)


def test_gentle_bends_never_accelerate_harder_than_the_reference(models: Path):
    """Bends accepted at margin 0 on random contexts: with gentle bends no plan changes its
    twist per step beyond the gentle caps (the reference's own largest change, +25 %); without,
    some do."""
    harder = 0
    for seed in range(8):
        tactile, robot, _, observed = inputs(seed)
        # A reference that speeds up and turns, from the observed twist.
        ramp = np.linspace(0.0, 1.0, 10, dtype=np.float32)[:, None]
        reference = observed + ramp * np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.3], np.float32)
        for gentle in (True, False):
            ctl = ProactiveController.from_pretrained(
                models, threshold=0.05, min_risk_reduction=0, gentle_bends=gentle, seed=seed
            )
            r = ctl.step(tactile, robot, reference, observed)
            assert r.optimised
            assert r.accepted
            want = _gentle_caps(reference, ctl.config)
            got = _peak_change(r.plan, observed)
            if gentle:
                assert np.all(got <= want * (1 + 1e-5) + 1e-6), (seed, got, want)
            else:
                harder += bool(np.any(got > want * (1 + 1e-5) + 1e-6))
    assert harder > 0


def test_same_seed_same_result_and_reset(models: Path):
    tactile, robot, reference, observed = inputs(2)

    def run(ctl: ProactiveController) -> list[np.ndarray]:
        return [ctl.step(tactile, robot, reference, observed).plan for _ in range(3)]

    # min_risk_reduction 0: the best plan found is executed, so the sampler's seed shows
    a = ProactiveController.from_pretrained(models, threshold=0.05, seed=11, min_risk_reduction=0)
    b = ProactiveController.from_pretrained(models, threshold=0.05, seed=11, min_risk_reduction=0)
    first = run(a)
    for x, y in zip(first, run(b), strict=True):
        np.testing.assert_array_equal(x, y)
    a.reset()
    for x, y in zip(first, run(a), strict=True):
        np.testing.assert_array_equal(x, y)
    c = ProactiveController.from_pretrained(models, threshold=0.05, seed=12, min_risk_reduction=0)
    assert not np.array_equal(run(c)[0], first[0])


def test_reactive_controller_acts_only_on_detected_slip(models: Path):
    tactile, robot, reference, observed = inputs(3)
    prob_now = session(models / "slip_classifier.onnx").run(
        ["slip_prob"], {"tactile": tactile[None]}
    )[0][0, -1]
    threshold = min(1.0, prob_now + 0.1)
    calm = ReactiveTrajectoryController.from_pretrained(models, threshold=threshold)
    r = calm.step(tactile, robot, reference, observed)
    assert not r.optimised
    assert r.feasible
    # Steps that keep accelerating carry the current slip probability, the others 0.
    assert set(np.unique(r.slip_prob)) <= {0.0, np.float32(prob_now)}
    # Gentle bends off: the rule scores the steps that accelerate, and from this random observed
    # twist the gentle caps (the constant reference plans no change) leave none that does.
    alarmed = ReactiveTrajectoryController.from_pretrained(
        models, threshold=prob_now / 2, gentle_bends=False
    )
    r = alarmed.step(tactile, robot, reference, observed)
    assert r.optimised
    # at the optimiser's default bounds (±0.05 m/s per step: the caps' floor is a fifth of it)
    default = slipmpc.OptimiserConfig()
    gentle = ReactiveTrajectoryController.from_pretrained(
        models, threshold=prob_now / 2, lower=default.lower, upper=default.upper
    )
    r = gentle.step(tactile, robot, reference, observed)
    assert not r.optimised
    assert np.all(
        np.linalg.norm(np.diff(np.vstack([observed, r.plan])[:, :3], axis=0), axis=1) <= 0.01 + 1e-6
    )
    assert alarmed.mode == "reactive"


def test_config_round_trip_and_bad_config(models: Path):
    ctl = ProactiveController.from_pretrained(models, samples=40, lower=-0.02, upper=[0.03] * 6)
    cfg = ctl.config
    assert isinstance(cfg, slipmpc.OptimiserConfig)
    assert cfg.samples == 40
    assert cfg.lower == [-0.02] * 6
    assert cfg.upper == [0.03] * 6
    assert cfg.horizon == 10
    assert cfg.to_dict()["samples"] == 40
    # a config object and keyword settings compose; the defaults are one set of values
    base = slipmpc.OptimiserConfig(samples=40, elites=5)
    ctl2 = ProactiveController.from_pretrained(models, config=base, threshold=0.3)
    assert (ctl2.config.samples, ctl2.config.elites, ctl2.config.threshold) == (40, 5, 0.3)
    assert base.threshold is None  # replace() copies
    default = slipmpc.OptimiserConfig()
    assert default == slipmpc.OptimiserConfig(**default.to_dict())
    with pytest.raises(ParameterError, match=r"config must be a slipmpc\.OptimiserConfig"):
        ProactiveController.from_pretrained(models, config={"samples": 3})  # type: ignore[arg-type]
    with pytest.raises(
        ParameterError, match=r"config: valid keys are samples, .*, got unknown key \"sample\""
    ):
        ProactiveController.from_pretrained(models, sample=3)
    with pytest.raises(ParameterError, match="elites"):
        ProactiveController.from_pretrained(models, samples=4, elites=8)
    with pytest.raises(ParameterError, match="lower: every component must be < 0"):
        ProactiveController.from_pretrained(models, lower=0.1)
    with pytest.raises(ParameterError, match="threads"):
        ProactiveController.from_pretrained(models, threads=0)
    with pytest.raises(ParameterError, match="horizon"):
        ProactiveController.from_pretrained(models, horizon=8)
    assert default.gentle_bends is True  # both trajectory controllers' default
    assert default.replace(gentle_bends=False).gentle_bends is False
    assert ReactiveTrajectoryController.from_pretrained(models).config.gentle_bends
    assert ProactiveController.from_pretrained(models).config.gentle_bends
    assert not default.hasten
    assert default.replace(hasten=True).hasten
    # the reactive controller starts from its own tuned settings, each of which can be given
    reactive = ReactiveTrajectoryController.from_pretrained(models).config
    assert reactive.threshold == 0.5
    assert reactive.min_risk_reduction == 0.0
    np.testing.assert_allclose(reactive.upper, [0.05] * 3 + [0.05 * 8 / 3] * 3, rtol=1e-6)
    np.testing.assert_allclose(reactive.lower, [-0.05] * 3 + [-0.05 * 8 / 3] * 3, rtol=1e-6)
    # threshold=None: the classifier's calibrated one (the shipped models carry one, 0.25)
    shipped = slipmpc.model_files.models_dir_or_default(None) / "slip_classifier.onnx"
    meta = slipmpc.model_files.read_metadata(shipped, "slip_classifier")
    calibrated = ReactiveTrajectoryController.from_pretrained(threshold=None).config.threshold
    assert calibrated == slipmpc.model_files.threshold_or_default(meta, shipped)
    assert calibrated != 0.5
    assert default.min_risk_reduction == 0.05  # the proactive margin, tuned
    with pytest.raises(ParameterError, match="gentle_bends"):
        default.replace(gentle_bends="yes")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("config", "message"),
    [
        # These aborted the process (allocation failure) or raised a PanicException.
        ({"samples": 10**12}, r"samples: must be an integer in \[1, 65536\], got 1000000000000"),
        ({"samples": 2**62, "elites": 2**62}, r"samples: must be an integer in \[1, 65536\]"),
        ({"samples": 2**70}, r"samples: must be an integer in \[1, 65536\], got 11805916207174"),
        ({"iterations": 10**6}, r"iterations: must be an integer in \[1, 1000\]"),
        ({"n_basis": 2**40}, r"n_basis: must be an integer in \[1, 1024\]"),
        # These raised OverflowError / TypeError, or were taken as numbers.
        ({"seed": -1}, r"seed: must be an integer in \[0, 2⁶⁴\), got -1"),
        ({"upper": True}, r"upper: must be a number or 6 numbers, got True"),
        ({"samples": True}, r"samples: must be an integer in \[1, 65536\], got True"),
        ({"threshold": np.True_}, r"threshold: must be a number, got np.True_"),
        ({"threshold": "0.5"}, r"threshold: must be a number, got '0.5'"),
        ({"warm_start": "yes"}, r"warm_start: must be True or False, got 'yes'"),
        ({"lower": ["-0.1"] * 6}, r"lower: expected numbers \(.*\), got a list"),
    ],
)
def test_config_values_of_the_wrong_kind_or_size(models: Path, config: dict, message: str):
    with pytest.raises(slipmpc.InputError, match=message):
        ProactiveController.from_pretrained(models, **config)


def test_bad_step_inputs(models: Path):
    ctl = ProactiveController.from_pretrained(models)
    tactile, robot, reference, observed = inputs()
    with pytest.raises(
        ShapeError, match=r"tactile_context: expected shape \[10, 48\], got \[10, 47\]"
    ):
        ctl.step(tactile[:, :47], robot, reference, observed)
    with pytest.raises(ShapeError, match="robot_context"):
        ctl.step(tactile, robot[:9], reference, observed)
    with pytest.raises(ShapeError, match=r"reference: expected shape \[10, 6\]"):
        ctl.step(tactile, robot, reference[:5], observed)
    with pytest.raises(ShapeError, match="observed"):
        ctl.step(tactile, robot, reference, observed[:3])
    bad = tactile.copy()
    bad[2, 5] = np.nan
    with pytest.raises(NonFiniteError, match=r"tactile_context: .*NaN at flat index 101"):
        ctl.step(bad, robot, reference, observed)
    with pytest.raises(slipmpc.DTypeError, match="got float16"):
        ctl.step(tactile, robot.astype(np.float16), reference, observed)
    # float64 inputs are accepted (converted to the models' float32)...
    r = ctl.step(tactile.astype(np.float64), robot, reference.astype(np.float64), observed)
    assert r.command.dtype == np.float32
    # ...unless a value does not fit float32, which would become inf.
    big = reference.astype(np.float64)
    big[3, 1] = 1e39
    with pytest.raises(ParameterError, match=r"reference: .*float32's range.*at flat index 19"):
        ctl.step(tactile, robot, big, observed)


def test_step_reads_any_memory_layout(models: Path):
    # Fortran-ordered inputs were read in memory order: another context, another verdict.
    tactile, robot, reference, observed = inputs()
    want = ProactiveController.from_pretrained(models).step(tactile, robot, reference, observed)
    f = np.asfortranarray
    got = ProactiveController.from_pretrained(models).step(
        f(tactile), f(robot), f(reference), observed
    )
    for name in ("command", "plan", "slip_prob"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert (got.optimised, got.feasible) == (want.optimised, want.feasible)


def _edit_graph(src: Path, dst: Path, edit, stamp: bool = True) -> None:
    """``src`` edited into ``dst``, stamped again (as export would have written it) unless
    ``stamp`` is False (as a hand edit leaves it)."""
    import onnx

    from slipmpc.model_files import stamp_file

    model = onnx.load(str(src))
    edit(model)
    onnx.save(model, str(dst))
    if stamp:
        stamp_file(dst)


def _split_dir(models: Path, out: Path) -> Path:
    out.mkdir(exist_ok=True)
    for name in ("actp_encode.onnx", "actp_rollout_slip.onnx"):
        shutil.copy(models / name, out / name)
    return out


@pytest.mark.slow
def test_graphs_of_different_exports_are_not_combined(models: Path, tmp_path: Path):
    # An encoder of one export fed another's rollout, and the threshold came from the latter.
    other = tmp_path / "other"
    export_random(other, hidden=32, seed=4)
    mixed = _split_dir(models, tmp_path / "mixed")
    shutil.copy(other / "actp_rollout_slip.onnx", mixed / "actp_rollout_slip.onnx")
    with pytest.raises(ModelFileError, match=r"come from different exports \(model ids "):
        ProactiveController.from_pretrained(mixed)
    # So is a stale fused graph, which the fp32 fast path would check the reference with.
    shutil.copy(models / "actp_rollout_slip.onnx", mixed / "actp_rollout_slip.onnx")
    shutil.copy(other / "actp_slip.onnx", mixed / "actp_slip.onnx")
    with pytest.raises(ModelFileError, match=r"actp_slip\.onnx: "):
        ProactiveController.from_pretrained(mixed)
    (mixed / "actp_slip.onnx").unlink()
    ctl = ProactiveController.from_pretrained(mixed)
    assert [p.name for p in ctl.models] == ["actp_encode.onnx", "actp_rollout_slip.onnx"]
    assert len(ProactiveController.from_pretrained(models).models) == 3  # + actp_slip.onnx


@pytest.mark.slow
def test_export_removes_the_graphs_it_makes_stale(tmp_path: Path):
    out = tmp_path / "m"
    export_random(out, hidden=32, seed=3)
    (out / "actp_rollout_slip_int8.onnx").write_bytes(b"an int8 graph of earlier models")
    from slipmpc.models.export import export_models, random_models

    actp, clf = random_models(32, 5)
    report = export_models(actp, clf, out, extras=False)
    stale = ["actp_rollout_slip_int8.onnx", "actp_encode.onnx", "actp_rollout_slip.onnx"]
    stale += ["actp_rollout.onnx", "actp_slip.onnx"]
    assert sorted(report["removed_stale"]) == sorted(stale)
    assert sorted(p.name for p in out.glob("*.onnx")) == ["actp.onnx", "slip_classifier.onnx"]
    assert ProactiveController.from_pretrained(out).mode == "contract"  # the new models
    # Graphs of the same weights (and threshold) are not stale: they stay.
    export_random(out, hidden=32, seed=5)
    again = export_models(*random_models(32, 5), out, extras=False)
    assert again["removed_stale"] == []
    assert ProactiveController.from_pretrained(out).mode == "split"


def test_graphs_fixed_to_the_batch_they_are_fed_load(models: Path, tmp_path: Path):
    # The encoder and the state inputs are fed one context: a fixed batch of 1 is fine there.
    d = _split_dir(models, tmp_path / "fixed1")

    def batch_one(model) -> None:
        for i in model.graph.input:
            i.type.tensor_type.shape.dim[0].dim_value = 1

    _edit_graph(d / "actp_encode.onnx", d / "actp_encode.onnx", batch_one)
    ctl = ProactiveController.from_pretrained(d, threshold=0.01)  # optimises every step
    assert ctl.step(*inputs()).optimised


def test_a_graph_with_a_fixed_batch_is_rejected_at_load(models: Path, tmp_path: Path):
    # It loaded, and failed on the first step that optimised (a batch of candidates).
    d = _split_dir(models, tmp_path / "fixed")

    def fix_batch(model) -> None:
        for i in model.graph.input:
            if i.name == "actions":
                i.type.tensor_type.shape.dim[0].dim_value = 1

    _edit_graph(d / "actp_rollout_slip.onnx", d / "actp_rollout_slip.onnx", fix_batch)
    with pytest.raises(
        ModelFileError, match=r"input actions has shape \[1, 10, 6\], expected \[dynamic, 10, 6\]"
    ):
        ProactiveController.from_pretrained(d)


def test_a_graph_whose_output_is_not_a_probability_is_an_error(models: Path, tmp_path: Path):
    # A graph returning logits (slip_prob 2.1, 2.3, ..., -0.7) had them taken as probabilities.
    import onnx
    from onnx import helper, numpy_helper

    d = _split_dir(models, tmp_path / "logits")

    def shift_output(model) -> None:  # slip_prob = sigmoid(x) + 1.5, outside [0, 1]
        for node in model.graph.node:
            if node.output[0] == "slip_prob":
                node.output[0] = "sigmoid_out"
        model.graph.initializer.append(numpy_helper.from_array(np.float32(1.5), "offset"))
        model.graph.node.append(helper.make_node("Add", ["sigmoid_out", "offset"], ["slip_prob"]))
        onnx.checker.check_model(model)

    _edit_graph(d / "actp_rollout_slip.onnx", d / "actp_rollout_slip.onnx", shift_output)
    ctl = ProactiveController.from_pretrained(d)
    with pytest.raises(OnnxRuntimeError, match=r"returned \d\.\d+ at flat index 0, not a probab"):
        ctl.step(*inputs())


def test_missing_and_malformed_models(models: Path, tmp_path: Path, monkeypatch):
    with pytest.raises(ModelFileError, match="does not exist"):
        ProactiveController.from_pretrained(tmp_path / "nope")
    with pytest.raises(ModelFileError, match=r"holds neither .*found: none"):
        ProactiveController.from_pretrained(tmp_path)
    with pytest.raises(ModelFileError, match="unknown model variant 'tiny'"):
        ProactiveController.from_pretrained(models, variant="tiny")
    (tmp_path / "actp_encode.onnx").write_bytes(b"not an onnx model")
    shutil.copy(models / "actp_rollout_slip.onnx", tmp_path / "actp_rollout_slip.onnx")
    with pytest.raises(ModelFileError, match=r"actp_encode\.onnx: is not an ONNX model"):
        ProactiveController.from_pretrained(tmp_path)
    # Another graph under the file name: its kind says so.
    shutil.copy(models / "slip_classifier.onnx", tmp_path / "actp_encode.onnx")
    with pytest.raises(ModelFileError, match=r'is a "slip_classifier" graph \(metadata slipmpc_k'):
        ProactiveController.from_pretrained(tmp_path)

    # A valid, stamped ONNX file of the right kind with the wrong I/O contract.
    def claim_encoder(model) -> None:
        for p in model.metadata_props:
            if p.key == "slipmpc_kind":
                p.value = "actp_encode"

    _edit_graph(models / "slip_classifier.onnx", tmp_path / "actp_encode.onnx", claim_encoder)
    with pytest.raises(
        ModelFileError,
        match=r'inputs are \["tactile"\], expected \["tactile_context", "robot_context"\]',
    ):
        ProactiveController.from_pretrained(tmp_path)
    with pytest.raises(ModelFileError, match=r"slip_classifier\.onnx: does not exist"):
        ReactiveTrajectoryController.from_pretrained(tmp_path)
    monkeypatch.setenv("SLIPMPC_ORT_LIBRARY", str(tmp_path / "libonnxruntime.so.9"))
    with pytest.raises(OnnxRuntimeError, match="not a file"):
        ProactiveController.from_pretrained(models)


def test_precision_and_ensemble_defaults_follow_the_files(tmp_path: Path) -> None:
    """int8 and the ensemble where the shipped models have their graphs; fp32 and the single
    classifier where a directory lacks them; an explicit choice is kept."""
    from slipmpc import model_files as mf

    shipped = mf.default_models_dir()
    assert mf.resolve_precision_and_ensemble(shipped, "paper", None, None) == ("int8", True)
    assert mf.resolve_precision_and_ensemble(shipped, "paper", "fp32", None) == ("fp32", True)
    assert mf.resolve_precision_and_ensemble(shipped, "paper", None, False) == ("int8", False)
    # The small models ship no ensemble.
    assert mf.resolve_precision_and_ensemble(shipped, "small", None, None)[1] is False
    for name in ("actp_encode.onnx", "actp_rollout_slip.onnx"):
        shutil.copy(shipped / name, tmp_path / name)
    assert mf.resolve_precision_and_ensemble(tmp_path, "paper", None, None) == ("fp32", False)
