"""Findings of an adversarial review of the core, each pinned by a test that failed before its
fix: huge finite twists returned NaN commands; corrupted, unstamped, NaN-weighted or mislabelled
model files loaded; loose parameter parsing; a controller shared between threads."""

from __future__ import annotations

import hashlib
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import slipmpc
from slipmpc import (
    ConcurrentUseError,
    GaussianBasis,
    InputError,
    ModelFileError,
    NonFiniteError,
    ParameterError,
    ProactiveController,
    SlipMpcError,
)
from slipmpc import model_files as mf
from slipmpc.control.baselines import SlipDetector

SHIPPED = mf.default_models_dir()
ZEROS = (np.zeros((10, 48)), np.zeros((10, 6)))


@pytest.fixture(scope="module")
def controllers() -> dict[str, ProactiveController]:
    return {p: ProactiveController.from_pretrained(precision=p) for p in ("fp32", "int8")}


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Random models exported by the project's export code (needs torch)."""
    pytest.importorskip("torch")
    from slipmpc.models.export import export_random

    out = tmp_path_factory.mktemp("models")
    export_random(out, hidden=16, seed=3)
    return out


def copy_of(src: Path, out: Path, names: tuple[str, ...] | None = None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for p in src.glob("*.onnx"):
        if names is None or p.name in names:
            shutil.copy(p, out / p.name)
    return out


def edit_graph(path: Path, edit, stamp: str = "export") -> None:
    """Edit the ONNX file in place; ``stamp``: "export" (restamp with the project's code),
    "hashlib" (an independent stamp: sha256 of the model serialised without it) or "none"."""
    onnx = pytest.importorskip("onnx")
    model = onnx.load(str(path))
    edit(model)
    keep = [p for p in model.metadata_props if p.key != mf.STAMP_KEY]
    del model.metadata_props[:]
    model.metadata_props.extend(keep)
    if stamp == "hashlib":
        entry = model.metadata_props.add()
        entry.key = mf.STAMP_KEY
        # Hashed before the entry is set: the stamp is of the model without it.
        digest = hashlib.sha256(_without_last(model).SerializeToString()).hexdigest()
        entry.value = digest
    onnx.save(model, str(path))
    if stamp == "export":
        mf.stamp_file(path)


def _without_last(model):
    copy = type(model)()
    copy.CopyFrom(model)
    del copy.metadata_props[-1]
    return copy


def set_meta(key: str, value: str):
    def edit(model) -> None:
        for p in model.metadata_props:
            if p.key == key:
                p.value = value
                return
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value

    return edit


# --- 1. huge finite inputs -------------------------------------------------------------------


@pytest.mark.parametrize("precision", ["fp32", "int8"])
def test_huge_finite_twists_are_errors_not_nan_commands(controllers, precision: str) -> None:
    ctl = controllers[precision]
    # Was: command [nan ...] with optimised=True (the spherical radius overflowed float32).
    with pytest.raises(ParameterError, match=r"^reference: .* got V_x = 2e\+?38 m/s at row 0$"):
        ctl.step(*ZEROS, np.full((10, 6), 2e38), np.zeros(6))
    reference = np.zeros((10, 6))
    reference[:, :2] = 3e38
    with pytest.raises(ParameterError, match=r"V_x = 3e\+?38 m/s at row 0"):
        ctl.step(*ZEROS, reference, np.zeros(6))
    reference = np.zeros((10, 6))
    reference[7, 4] = -40.0  # 16x the Panda's angular limit
    with pytest.raises(ParameterError, match=r"W_y = -40 rad/s at row 7$"):
        ctl.step(*ZEROS, reference, np.zeros(6))
    robot = np.zeros((10, 6))
    robot[9, 2] = 1e30
    with pytest.raises(ParameterError, match=r"^robot_context: .* V_z = 1e\+?30 m/s at row 9"):
        ctl.step(ZEROS[0], robot, np.zeros((10, 6)), np.zeros(6))
    with pytest.raises(ParameterError, match=r"^observed: .* W_z = 100 rad/s$"):
        ctl.step(*ZEROS, np.zeros((10, 6)), [0, 0, 0, 0, 0, 100.0])
    tactile = np.zeros((10, 48))
    tactile[4, 17] = 2e38
    with pytest.raises(ParameterError, match=r"^tactile_context: .*±1000 N.* at row 4, column 17"):
        ctl.step(tactile, ZEROS[1], np.zeros((10, 6)), np.zeros(6))


@pytest.mark.parametrize("precision", ["fp32", "int8"])
def test_bad_but_real_values_pass_with_finite_results(controllers, precision: str) -> None:
    ctl = controllers[precision]
    bound = np.array([slipmpc.MAX_LINEAR_TWIST] * 3 + [slipmpc.MAX_ANGULAR_TWIST] * 3)
    assert (slipmpc.MAX_LINEAR_TWIST, slipmpc.MAX_ANGULAR_TWIST, slipmpc.MAX_TACTILE) == (
        17.0,
        25.0,
        1000.0,
    )
    rng = np.random.default_rng(0)
    for scale in (1e-40, 1.0, 0.999):  # denormals, ordinary, just inside the bound
        tactile = rng.uniform(-1, 1, (10, 48)) * min(scale * slipmpc.MAX_TACTILE, 30)
        robot = rng.uniform(-1, 1, (10, 6)) * bound * scale
        reference = rng.uniform(-1, 1, (10, 6)) * bound * scale
        r = ctl.step(tactile, robot, reference, robot[-1])
        for name in ("command", "plan", "slip_prob"):
            assert np.all(np.isfinite(getattr(r, name))), name
        assert np.isfinite(r.rov)


@settings(max_examples=60, deadline=None)
@given(
    values=hnp.arrays(
        np.float32,
        (10, 6),
        elements=st.floats(width=32, allow_nan=False, allow_infinity=False),
    ),
    tactile=st.sampled_from([0.0, 5.0, 999.0, 1e-38, 3e38]),
)
def test_any_finite_step_input_gives_a_finite_result_or_an_error(values, tactile) -> None:
    ctl = _shared_int8()
    try:
        r = ctl.step(np.full((10, 48), tactile, np.float32), values, values, values[0])
    except ParameterError as e:
        message = str(e)
    else:
        message = ""
    if message:
        assert "must be within" in message
        return
    for name in ("command", "plan", "slip_prob"):
        assert np.all(np.isfinite(getattr(r, name))), (name, values)


_INT8: list[ProactiveController] = []


def _shared_int8() -> ProactiveController:
    if not _INT8:
        _INT8.append(ProactiveController.from_pretrained(precision="int8", samples=16, elites=4))
    return _INT8[0]


def test_spherical_maps_and_modulation_never_return_non_finite_values() -> None:
    x = np.zeros((3, 6), np.float32)
    x[1, :2] = 3e38  # ρ = 4.2e38 overflows float32
    with pytest.raises(ParameterError, match=r"row 1 = \[3e\+?38, 3e\+?38, 0"):
        slipmpc.twist_to_spherical(x)
    with pytest.raises(ParameterError):
        slipmpc.twist_to_spherical(np.array([[1.5e308, 1.5e308, 0, 0, 0, 0]]))
    # The largest that fit map, and back.
    assert np.all(np.isfinite(slipmpc.twist_to_spherical(np.float32([[1.9e38, 1.9e38, 0] * 2]))))
    basis = GaussianBasis()
    reference = np.zeros((10, 6), np.float32)
    reference[3, :2] = 3e38
    with pytest.raises(ParameterError, match=r"^reference: .*row 3 = "):
        slipmpc.modulate(reference, np.zeros((3, 6), np.float32), basis)
    reference = np.full((10, 6), 0.1, np.float32)
    reference[0, 0] = 3e38
    weights = np.zeros((2, 3, 6), np.float32)
    weights[1, :, 0] = 1e38  # ρ + ζ = 4e38
    with pytest.raises(ParameterError, match=r"^weights: .*candidate 1, whose plan overflows"):
        slipmpc.modulate(reference, weights, basis)


@settings(max_examples=200, deadline=None)
@given(
    twist=hnp.arrays(
        np.float32, (4, 6), elements=st.floats(width=32, allow_nan=False, allow_infinity=False)
    ),
    weights=hnp.arrays(
        np.float32, (3, 6), elements=st.floats(width=32, allow_nan=False, allow_infinity=False)
    ),
)
def test_core_maps_are_finite_or_errors_for_any_finite_float32(twist, weights) -> None:
    def finite_or_parameter_error(f, *args) -> None:
        try:
            out = f(*args)
        except ParameterError:
            return
        assert np.all(np.isfinite(out)), (f.__name__, args)

    finite_or_parameter_error(slipmpc.twist_to_spherical, twist)
    finite_or_parameter_error(slipmpc.spherical_to_twist, twist)
    reference = np.tile(twist[:1], (10, 1))
    finite_or_parameter_error(slipmpc.modulate, reference, weights, GaussianBasis())
    # The projection cannot overflow: a clamped step is previous + bound, between the two.
    out = slipmpc.project_acceleration(np.tile(twist, (3, 1))[:10], twist[0], -3e38, 3e38)
    assert np.all(np.isfinite(out))


# --- 2. model files --------------------------------------------------------------------------


def test_shipped_models_carry_a_stamp_anyone_can_recompute() -> None:
    onnx = pytest.importorskip("onnx")
    kinds = {mf.file_name(k, v): k for k in mf.GRAPH_IO for v in mf.VARIANTS}
    files = sorted(SHIPPED.glob("*.onnx"))
    assert len(files) == 16
    int8_kinds = (mf.INT8_KIND, mf.ENSEMBLE_INT8_KIND)
    for path in files:
        data, meta = mf.read_model(path, kinds[path.name])
        assert data == path.read_bytes()
        assert meta[mf.KIND_KEY] == kinds[path.name]
        assert meta[mf.PRECISION_KEY] == ("int8" if kinds[path.name] in int8_kinds else "fp32")
        assert mf.STAMP_KEY not in meta
        # The definition, computed without slipmpc: sha256 of the model serialised without
        # the stamp entry.
        model = onnx.load(str(path))
        (stamp,) = [p.value for p in model.metadata_props if p.key == mf.STAMP_KEY]
        keep = [p for p in model.metadata_props if p.key != mf.STAMP_KEY]
        del model.metadata_props[:]
        model.metadata_props.extend(keep)
        assert stamp == hashlib.sha256(model.SerializeToString()).hexdigest(), path.name


def test_corrupted_weights_are_refused_at_load(tmp_path: Path) -> None:
    d = copy_of(SHIPPED, tmp_path / "m")
    path = d / "actp_encode.onnx"
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(0)
    # 2000 bytes in the weights (the initializers fill the middle of the file): these loaded
    # and ran before.
    for i in rng.choice(np.arange(len(data) // 4, 3 * len(data) // 4), 2000, replace=False):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))
    with pytest.raises(
        ModelFileError, match=r"actp_encode\.onnx: its bytes do not match its slipmpc_sha256"
    ):
        ProactiveController.from_pretrained(d)
    with pytest.raises(ModelFileError, match="do not match"):
        mf.load_session(path, "actp_encode")
    # One flipped bit anywhere, in the classifier SlipDetector runs from Python.
    clf = d / "slip_classifier.onnx"
    data = bytearray(clf.read_bytes())
    data[len(data) // 2] ^= 0x01
    clf.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match=r"slip_classifier\.onnx: its bytes do not match"):
        SlipDetector(d)
    with pytest.raises(ModelFileError, match=r"slip_classifier\.onnx: its bytes do not match"):
        slipmpc.ReactiveTrajectoryController.from_pretrained(d)


def test_unstamped_graphs_are_refused_with_how_to_fix(tmp_path: Path) -> None:
    d = copy_of(SHIPPED, tmp_path / "m", ("actp_encode.onnx", "actp_rollout_slip.onnx"))
    edit_graph(d / "actp_rollout_slip.onnx", lambda m: None, stamp="none")
    with pytest.raises(
        ModelFileError,
        match=r"actp_rollout_slip\.onnx: carries no slipmpc_sha256 stamp.*export the models again",
    ):
        ProactiveController.from_pretrained(d)


def test_non_finite_weights_are_refused_at_load(tmp_path: Path, models: Path) -> None:
    from onnx import numpy_helper

    d = copy_of(models, tmp_path / "m")

    def poison(model) -> None:
        init = max(model.graph.initializer, key=lambda t: len(t.raw_data))
        values = numpy_helper.to_array(init).copy()
        values.flat[5] = np.nan
        init.CopyFrom(numpy_helper.from_array(values, init.name))

    # A valid stamp (computed independently) over NaN weights: refused at load, not at the
    # first step as a NonFiniteError.
    edit_graph(d / "actp_rollout_slip.onnx", poison, stamp="hashlib")
    with pytest.raises(ModelFileError, match=r"initializer .* holds NaN at flat index 5: weights"):
        ProactiveController.from_pretrained(d)
    # And export's stamping refuses to vouch for them.
    with pytest.raises(ModelFileError, match="must be finite"):
        mf.stamp_file(d / "actp_rollout_slip.onnx")


def test_kind_precision_and_horizon_metadata_are_checked(tmp_path: Path, models: Path) -> None:
    split = ("actp_encode.onnx", "actp_rollout_slip.onnx")
    # An fp32 rollout under the int8 file name.
    d = copy_of(models, tmp_path / "int8name", split)
    shutil.copy(d / "actp_rollout_slip.onnx", d / "actp_rollout_slip_int8.onnx")
    with pytest.raises(ModelFileError, match=r'_int8\.onnx: is a "actp_rollout_slip" graph'):
        ProactiveController.from_pretrained(d, precision="int8")
    # ... even when its kind was relabelled: its precision says fp32.
    edit_graph(d / "actp_rollout_slip_int8.onnx", set_meta(mf.KIND_KEY, mf.INT8_KIND))
    with pytest.raises(ModelFileError, match=r"metadata precision is \"fp32\", but a actp_rollou"):
        ProactiveController.from_pretrained(d, precision="int8")
    # A graph exported for another horizon.
    d = copy_of(models, tmp_path / "horizon", split)
    edit_graph(d / "actp_rollout_slip.onnx", set_meta(mf.HORIZON_KEY, "8"))
    with pytest.raises(ParameterError, match=r"horizon: must equal the models' horizon \(8: met"):
        ProactiveController.from_pretrained(d)
    edit_graph(d / "actp_rollout_slip.onnx", set_meta(mf.HORIZON_KEY, "ten"))
    with pytest.raises(ModelFileError, match=r'metadata horizon is "ten", expected a whole num'):
        ProactiveController.from_pretrained(d)
    # A graph under another kind's name, from Python's loader too.
    with pytest.raises(ModelFileError, match=r'is a "actp_encode" graph .* loaded as "actp"'):
        mf.load_session(models / "actp_encode.onnx", "actp")


def test_export_and_quantize_write_verified_stamps(models: Path) -> None:
    for kind in ("actp", "slip_classifier", *mf.EXTRA_KINDS):
        _, meta = mf.read_model(models / mf.file_name(kind), kind, horizon=10)
        assert meta[mf.PRECISION_KEY] == "fp32"
    assert not list(models.glob("*.stamping"))


def test_file_system_faults_name_the_file(tmp_path: Path) -> None:
    good = SHIPPED / "slip_classifier.onnx"
    cases: dict[str, tuple[Path, str]] = {}
    (tmp_path / "dir.onnx").mkdir()
    cases["directory"] = (tmp_path / "dir.onnx", "is a directory")
    os.symlink(tmp_path / "gone.onnx", tmp_path / "dangling.onnx")
    cases["dangling symlink"] = (tmp_path / "dangling.onnx", "is a symlink to .*gone.onnx")
    (tmp_path / "empty.onnx").write_bytes(b"")
    cases["empty"] = (tmp_path / "empty.onnx", "is empty")
    data = good.read_bytes()
    for n in (1, 100, len(data) // 2, len(data) - 1):
        (tmp_path / f"cut{n}.onnx").write_bytes(data[:n])
        cases[f"cut at {n}"] = (
            tmp_path / f"cut{n}.onnx",
            "not an ONNX model|no slipmpc_sha256|do not match",
        )
    os.mkfifo(tmp_path / "fifo.onnx")
    cases["fifo"] = (tmp_path / "fifo.onnx", "not a regular file")
    for name, (path, message) in cases.items():
        with pytest.raises(ModelFileError, match=rf"{path.name}: .*({message})") as e:
            mf.read_model(path, "slip_classifier")
        assert isinstance(e.value, InputError), name
    # A symlink to a good file is followed.
    os.symlink(good, tmp_path / "link.onnx")
    mf.read_model(tmp_path / "link.onnx", "slip_classifier")
    with pytest.raises(ParameterError, match="kind: must be one of actp, "):
        mf.read_model(good, "actp_small")


# --- 3. parameters and threads ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((2**63,), r"n_basis: must be an integer in \[1, 1024\], got 9223372036854775808"),
        ((3, 2**70), r"horizon: must be an integer in \[1, 4096\]"),
        ((True,), r"n_basis: must be an integer in \[1, 1024\], got True"),
        ((3, True), r"horizon: .*got True"),
        ((3, 10, True), r"width: must be a number, got True"),
        ((np.True_,), "n_basis"),
        ((3.0,), r"n_basis: must be an integer"),
    ],
)
def test_basis_reads_its_arguments_like_the_config(args: tuple, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        GaussianBasis(*args)
    assert GaussianBasis(np.int64(4), 12, np.float32(0.02)).n_basis == 4


@pytest.mark.parametrize("value", [-np.inf, np.inf, np.nan, float("-inf")])
def test_non_finite_scalar_bounds_are_refused_like_lists(value: float) -> None:
    for key in ("lower", "upper"):
        with pytest.raises(NonFiniteError, match=rf"^{key}: all values must be finite"):
            ProactiveController.from_pretrained(**{key: value})
        with pytest.raises(NonFiniteError, match=rf"^{key}: all values must be finite"):
            slipmpc.OptimiserConfig(**{key: [value] * 6})
    with pytest.raises(ParameterError, match=r"upper: every component must be finite, within"):
        slipmpc.OptimiserConfig(upper=1e300)


@pytest.mark.parametrize("threads", [True, 0, 65, 2**70, 1.0])
def test_thread_counts_are_integers_in_range(threads) -> None:
    # Found by the adversarial pass: True ran on 1 thread, 2**70 was an OverflowError, and
    # load_session handed 0 to onnxruntime (all cores).
    with pytest.raises(ParameterError, match=r"threads: must be an integer in \[1, 64\]"):
        ProactiveController.from_pretrained(threads=threads)
    with pytest.raises(ParameterError, match=r"threads: must be an integer in \[1, 64\]"):
        mf.load_session(SHIPPED / "slip_classifier.onnx", "slip_classifier", threads)


def test_fuzzed_model_files_are_refused_never_accepted_or_crashing(tmp_path: Path) -> None:
    data = (SHIPPED / "slip_classifier_small.onnx").read_bytes()
    rng = np.random.default_rng(1)
    path = tmp_path / "fuzz.onnx"
    for i in range(300):
        b = bytearray(data)
        if i % 3 == 0:
            for j in rng.integers(0, len(b), 4):
                b[j] ^= int(rng.integers(1, 256))
        elif i % 3 == 1:
            b = b[: int(rng.integers(0, len(b)))]
        else:
            j = int(rng.integers(0, len(b)))
            b[j:j] = bytes(rng.integers(0, 256, 5).astype(np.uint8))
        path.write_bytes(bytes(b))
        with pytest.raises(ModelFileError):
            mf.read_model(path, "slip_classifier")


def test_follow_while_another_thread_steps_says_so() -> None:
    ctl = ProactiveController.from_pretrained(threshold=1e-6, samples=4000, elites=8)
    reference = np.full((10, 6), 0.1)
    busy = threading.Event()

    def run() -> None:
        busy.set()
        for _ in range(3):
            ctl.step(*ZEROS, reference, np.zeros(6))

    worker = threading.Thread(target=run)
    worker.start()
    busy.wait()
    errors: list[ConcurrentUseError] = []
    while worker.is_alive() and not errors:
        try:
            ctl.follow(*ZEROS, reference, np.zeros(6))
        except ConcurrentUseError as e:
            errors.append(e)
    worker.join()
    assert errors, "expected follow to find the controller busy"
    assert "follow: this controller is in use by another thread" in str(errors[0])
    assert np.all(np.isfinite(ctl.follow(*ZEROS, reference, np.zeros(6)).command))


def test_a_controller_shared_between_threads_says_so() -> None:
    # Many samples: a step long enough for the second thread to arrive while it runs.
    ctl = ProactiveController.from_pretrained(threshold=1e-6, samples=4000, elites=8)
    reference = np.full((10, 6), 0.1)
    errors: list[BaseException] = []
    results = []
    start = threading.Barrier(2)

    def run() -> None:
        start.wait()
        for _ in range(3):
            try:
                results.append(ctl.step(*ZEROS, reference, np.zeros(6)))
            except BaseException as e:
                errors.append(e)

    threads = [threading.Thread(target=run) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors, "expected the second thread to find the controller busy"
    for e in errors:
        assert isinstance(e, ConcurrentUseError), repr(e)
        assert isinstance(e, SlipMpcError)
        assert isinstance(e, RuntimeError)  # what pyo3's "Already borrowed" was
        assert "step: this controller is in use by another thread" in str(e)
        assert "each thread needs its own" in str(e)
    # The steps that ran are intact, and the controller still works afterwards.
    assert results
    assert all(np.all(np.isfinite(r.plan)) for r in results)
    assert np.all(np.isfinite(ctl.step(*ZEROS, reference, np.zeros(6)).command))
    ctl.reset()
    # One controller per thread is fine.
    own = [ProactiveController.from_pretrained() for _ in range(2)]
    outs: list[np.ndarray] = []
    workers = [
        threading.Thread(
            target=lambda c=c: outs.append(c.step(*ZEROS, reference, np.zeros(6)).command)
        )
        for c in own
    ]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert len(outs) == 2
    assert np.array_equal(outs[0], outs[1])


# -- a second review of the core, through the public API ------------------------------------


def test_a_tensor_value_of_the_wrong_wire_type_is_a_model_error_not_a_panic() -> None:
    # graph → initializer {DOUBLE, double_data as fixed32}: read at 8 bytes, the checker panicked.
    with pytest.raises(ModelFileError, match="wrong wire type"):
        slipmpc._core.stamped_model(bytes.fromhex("3a092a07100b5500000000"))


def test_a_second_runtime_library_is_refused_not_ignored(tmp_path: Path) -> None:
    from slipmpc.control.runtime_library import onnxruntime_library

    ProactiveController.from_pretrained()  # loads the installed library
    lib = onnxruntime_library()
    encode, rollout = (str(SHIPPED / f) for f in ("actp_encode.onnx", "actp_rollout_slip.onnx"))
    other = tmp_path / lib.name
    shutil.copy(lib, other)
    with pytest.raises(slipmpc.OnnxRuntimeError, match=r"already loaded from .* pass that one"):
        slipmpc._core.ControllerCore(str(other), "split", encode, rollout)
    link = tmp_path / "link.so"
    link.symlink_to(lib)  # the same file by another name is the same library
    slipmpc._core.ControllerCore(str(link), "split", encode, rollout)
    here = os.getcwd()
    os.chdir(lib.parent)  # and by a relative name
    try:
        slipmpc._core.ControllerCore(lib.name, "split", encode, rollout)
    finally:
        os.chdir(here)


def test_a_fused_graph_outside_split_mode_is_refused() -> None:
    from slipmpc.control.runtime_library import onnxruntime_library

    actp, clf = (str(SHIPPED / f) for f in ("actp.onnx", "slip_classifier.onnx"))
    with pytest.raises(ParameterError, match=r'fused: only for mode "split"'):
        slipmpc._core.ControllerCore(
            str(onnxruntime_library()), "contract", actp, clf, fused=str(SHIPPED / "actp_slip.onnx")
        )


def test_messages_name_a_huge_int_as_a_number_out_of_range_and_cut_it_short() -> None:
    with pytest.raises(ParameterError, match=r"within float64's range .*… \(401 characters\)$"):
        slipmpc.OptimiserConfig(shrink=10**400)


def test_step_result_repr_is_python_spelt(controllers: dict[str, ProactiveController]) -> None:
    ctl = controllers["fp32"]
    r = ctl.step(*ZEROS, np.zeros((10, 6)), np.zeros(6))
    text = repr(r)
    assert f"feasible={r.feasible}, optimised={r.optimised}, accepted={r.accepted}" in text, text
    assert "command=[0.0000, 0.0000" in text, text


def test_equal_optimiser_configs_hash_alike() -> None:
    a, b = slipmpc.OptimiserConfig(), slipmpc.OptimiserConfig()
    assert a == b
    assert hash(a) == hash(b)
    assert len({a, b, a.replace(samples=41)}) == 2
    # −0.0 == 0.0, so they must hash alike too.
    z, nz = a.replace(noise_colour=0.0), a.replace(noise_colour=-0.0)
    assert z == nz
    assert hash(z) == hash(nz)
