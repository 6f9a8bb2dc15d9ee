"""Findings of a second review of bad input, each pinned by a test that failed before its fix:
results written over the data, models or object files they came from; a malformed split file
that ended in a traceback; thresholds and counts the model commands took unchecked; output
places only root's failed writes found unwritable; empty paths taken for the current directory;
configuration errors that named the wrong range or field; gym arguments split into characters;
an empty name in an object list dropped without a word; a video of size 0 that replaced an
earlier one with nothing; a reset that failed half-way and left a world to step on; a goal
with a negative x read as an option; a reference that carries nothing; an optimiser that could
sample nothing but the reference."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import slipmpc
from cli_checks import one_line_error
from slipmpc.cli import main
from slipmpc.gym import CarryEnv
from slipmpc.result_files import OutputPathError, check_output, check_output_dir

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def data_file(path: Path) -> bytes:
    """A file that starts like a data set (the checks refuse it before reading any of it)."""
    content = HDF5_SIGNATURE + b"collected trials"
    path.write_bytes(content)
    return content


def test_evaluate_models_never_writes_over_its_data(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "trials.h5"
    content = data_file(data)
    assert main(["evaluate-models", "--data", str(data), "--out", str(data)]) == 2
    assert "same file as the input --data" in one_line_error(
        capsys.readouterr().err, "evaluate-models"
    )
    other = tmp_path / "other.h5"  # another data set is refused too
    data_file(other)
    assert main(["evaluate-models", "--data", str(data), "--out", str(other)]) == 2
    assert "existing .h5 file" in capsys.readouterr().err
    link = tmp_path / "report.json"  # the same file under a results name
    link.symlink_to(data)
    assert main(["evaluate-models", "--data", str(data), "--markdown", str(link)]) == 2
    assert "same file as the input --data" in capsys.readouterr().err
    assert data.read_bytes() == content


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("hello", "cannot read it"),
        ("[1, 2]", "not a JSON object"),
        ('{"train": 5, "val": [], "test": []}', "'train' is missing or not a list"),
        ('{"train": ["a"], "val": ["b"]}', "'test' is missing"),
        ('{"train": [1], "val": [], "test": []}', "'train' is missing or not a list of strings"),
    ],
)
def test_a_malformed_split_file_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, why: str
) -> None:
    data = tmp_path / "trials.h5"
    data_file(data)
    split = tmp_path / "split.json"
    split.write_text(text)
    argv = ["evaluate-models", "--data", str(data), "--split", str(split), "--threshold", "0.5"]
    assert main(argv) == 2
    line = one_line_error(capsys.readouterr().err, "evaluate-models")
    assert why in line
    assert "split.json" in line


@pytest.mark.parametrize(
    "argv",
    [
        ["--threshold", "nan"],
        ["--threshold", "1.5"],
        ["--threshold", "-0.1"],
        ["--threshold", "0"],
        ["--threads", "0"],
    ],
)
def test_evaluate_models_checks_thresholds_and_threads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    data = tmp_path / "trials.h5"
    data_file(data)
    with pytest.raises(SystemExit) as exc:
        main(["evaluate-models", "--data", str(data), *argv])
    assert exc.value.code == 2
    assert f"argument {argv[0]}: expected" in capsys.readouterr().err


def test_quantize_never_writes_its_report_over_a_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("torch")
    models = tmp_path / "models"
    models.mkdir()
    actp = models / "actp.onnx"
    actp.write_bytes(b"a model")
    assert main(["quantize", "--models", str(models), "--json", str(actp)]) == 2
    assert "same file as the input --models" in one_line_error(capsys.readouterr().err, "quantize")
    link = tmp_path / "report.json"
    link.symlink_to(actp)
    assert main(["quantize", "--models", str(models), "--json", str(link)]) == 2
    assert "same file as the input --models" in capsys.readouterr().err
    assert actp.read_bytes() == b"a model"


@pytest.mark.parametrize("trials", ["0", "-5"])
def test_quantize_takes_a_positive_number_of_trials(
    capsys: pytest.CaptureFixture[str], trials: str
) -> None:
    pytest.importorskip("torch")
    with pytest.raises(SystemExit) as exc:
        main(["quantize", "--trials", trials])
    assert exc.value.code == 2
    assert "argument --trials: expected a positive integer" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".h5", ".onnx", ".toml"])
def test_results_are_not_written_over_data_models_or_objects(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], suffix: str
) -> None:
    target = tmp_path / f"input{suffix}"
    target.write_bytes(b"not a result")
    argv = ["run", "--controller", "open-loop", "--object", "Domino", "--json", str(target)]
    assert main(argv) == 2
    assert f"existing {suffix} file" in one_line_error(capsys.readouterr().err, "run")
    assert target.read_bytes() == b"not a result"
    # A new file of such a name, or an existing result file, is written as before.
    assert check_output(tmp_path / f"new{suffix}") == tmp_path / f"new{suffix}"
    (tmp_path / "old.json").write_text("{}")
    assert check_output(tmp_path / "old.json") == tmp_path / "old.json"


@pytest.mark.skipif(
    os.geteuid() != 0 or not Path("/sys/kernel").is_dir(),
    reason="root, for whom os.access says yes to /sys, and a mounted sysfs",
)
def test_places_where_no_file_can_be_created_are_found_before_the_work() -> None:
    with pytest.raises(OutputPathError, match="cannot create files in '/sys'"):
        check_output("/sys/result.json", "--json")
    with pytest.raises(OutputPathError, match=r"cannot create files in '/sys'.*a directory"):
        check_output_dir("/sys/results", "--out")
    assert not Path("/sys/result.json").exists()


def test_empty_paths_are_refused_not_taken_for_here(
    capsys: pytest.CaptureFixture[str],
) -> None:
    for argv in (
        ["experiment", "table2", "--out", ""],
        ["run", "--controller", "proactive", "--object", "Domino", "--models-dir", ""],
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert "expected a path, got an empty one" in capsys.readouterr().err
    with pytest.raises(OutputPathError, match="an empty path"):
        check_output_dir("", "--out")
    with pytest.raises(slipmpc.ModelFileError, match="models_dir is empty"):
        slipmpc.ProactiveController.from_pretrained(models_dir="")


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("threshold", 5e-324, "must be in [1e-6, 1], got 5e-324"),
        ("momentum", 0.9995, "must be in [0, 0.999], got 0.9995"),
        ("lower", [0.1] * 6, "lower: every component must be < 0"),
        ("upper", [-0.1] * 6, "upper: every component must be > 0"),
    ],
)
def test_config_errors_say_the_real_range_and_the_field(
    field: str, value: object, says: str
) -> None:
    with pytest.raises(slipmpc.ParameterError) as exc:
        slipmpc.OptimiserConfig(**{field: value})
    assert says in str(exc.value)


def test_gym_arguments_are_checked_and_one_name_is_one_name() -> None:
    env = CarryEnv(objects="Domino", motions="TM-1", profiles="cubic")
    assert (env.motions, env.profiles) == (("tm1",), ("cubic",))
    with pytest.raises(TypeError, match="reward must be a RewardWeights"):
        CarryEnv(reward={"drop": 1.0})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="rate_limit must be True or False"):
        CarryEnv(rate_limit="no")  # type: ignore[arg-type]
    env.reset(seed=0)
    for action in (np.zeros(6, dtype=complex), np.zeros(6, dtype=bool)):
        with pytest.raises(ValueError, match="finite real numbers, got dtype"):
            env.step(action)
    env.step(np.zeros(6, dtype=np.int64))  # integers are numbers
    env.close()


def test_an_empty_name_in_an_object_list_is_refused_not_dropped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "trials.h5"
    argv = ["collect", "--trials", "1", "--out", str(out), "--objects", "Domino,,Carrs"]
    assert main(argv) == 2
    assert "an empty name in 'Domino,,Carrs'" in one_line_error(capsys.readouterr().err, "collect")
    assert not out.exists()


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--motions", "TM-1,,TM-3"),
        ("--profiles", "cubic,"),
        ("--controllers", ","),
        ("--motions", "TM-1,tm1"),
    ],
)
def test_an_empty_name_in_a_list_option_is_refused_not_dropped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str
) -> None:
    name = "tune" if option == "--controllers" else "table1"
    assert main(["experiment", name, "--out", str(tmp_path / "out"), option, value]) == 2
    line = one_line_error(capsys.readouterr().err, "experiment")
    assert line.endswith(
        "more than once in 'TM-1,tm1'" if value == "TM-1,tm1" else "separated by single commas"
    )
    assert not (tmp_path / "out").exists()


def test_a_bad_video_size_quality_or_rate_is_refused_and_keeps_the_old_file(
    tmp_path: Path,
) -> None:
    from slipmpc.video import VideoError, VideoWriter

    keep = tmp_path / "keep.mp4"
    keep.write_bytes(b"an earlier video")
    for size in ((0, 0), (-2, 4), (10**6, 10**6), "64x48", (64.0, 48.0), (True, 2)):
        with pytest.raises(VideoError, match=r"size must be \(width, height\), integers"):
            VideoWriter(keep, 20, size)  # type: ignore[arg-type]
    for quality in (0, -5, 100, float("nan")):
        with pytest.raises(VideoError, match=r"quality must be a number in \[1, 10\]"):
            VideoWriter(keep, 20, (64, 48), quality)
    for fps in (True, "20", 0.0):
        with pytest.raises(VideoError, match="fps must be a number"):
            VideoWriter(keep, fps, (64, 48))  # type: ignore[arg-type]
    assert keep.read_bytes() == b"an earlier video"
    # A GIF's delays are hundredths of a second: 30 fps would play at 33.3, 200 at 100.
    for fps in (30, 200):
        with pytest.raises(VideoError, match="100/n fps"):
            VideoWriter(tmp_path / "x.gif", fps, (64, 48))
    with VideoWriter(tmp_path / "x.gif", 20, (64, 48)) as gif:
        gif.write(np.zeros((48, 64, 3), np.uint8))
    # No frame: an error, the old file kept and nothing left beside it.
    writer = VideoWriter(keep, 20, (64, 48))
    with pytest.raises(VideoError, match="no frame was written"):
        writer.close()
    assert keep.read_bytes() == b"an earlier video"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.mp4", "x.gif"]


def test_a_reset_that_fails_half_way_leaves_nothing_to_step_on() -> None:
    from slipmpc.sim.env import EnvError, SlipEnv

    env = SlipEnv()
    env.reset("Domino")
    for _ in range(5):
        env.step(np.zeros(6))
    spin = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 2.4], (5, 1))  # beyond the arm's wrist
    with pytest.raises(EnvError):
        env.reset("Rice", yaw=1.0, reference=spin)
    with pytest.raises(EnvError, match=r"the last reset\(\) failed \(.*\); call reset\(\) again"):
        env.step(np.zeros(6))
    env.reset("Domino")  # a good reset makes it usable again
    env.step(np.zeros(6))
    for reference in (np.zeros((5, 6), complex), np.zeros((5, 6), bool), [["0.01"] * 6] * 5):
        with pytest.raises(EnvError, match=r"reference must be real numbers \[T, 6\], got dtype"):
            env.reset("Domino", reference=reference)  # type: ignore[arg-type]


def test_time_stretch_has_an_upper_bound() -> None:
    from slipmpc.sim.trajectories import TrajectoryError, reference_twists

    with pytest.raises(TrajectoryError, match=r"time_stretch must be a finite number in \[0.2"):
        reference_twists("tm1", "trapezoid", time_stretch=1e9)


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("seed", None, "seed must be a non-negative integer"),
        ("seed", -1, "seed must be a non-negative integer"),
        ("grip_force", float("nan"), "grip_force must be a positive number"),
        ("grip_force", "10", "grip_force must be a positive number"),
        ("grip_force", 0.0, "grip_force must be a positive number"),
        ("effects", "x", "effects must be a slipmpc.sim.randomise.TrialEffects"),
    ],
)
def test_a_trial_spec_checks_its_fields_when_built(field: str, value: object, says: str) -> None:
    from slipmpc.eval.runner import TrialSpec

    with pytest.raises(ValueError, match=says):
        TrialSpec("Domino", **{field: value})  # type: ignore[arg-type]
    assert TrialSpec("Domino", seed=np.int64(3), grip_force=12).seed == 3


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "--plot", "plots/"],
        ["run", "--controller", "open-loop", "--json", ""],
        ["run", "--controller", "open-loop", "--video", "."],
        ["robot", "--json", "results/"],
    ],
)
def test_a_file_option_given_a_directory_path_is_refused(
    capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "expected the path of a file (e.g. plots/trial.png)" in capsys.readouterr().err


def test_a_position_with_a_negative_first_coordinate_is_a_value_not_an_option(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from slipmpc.arguments import join_negative_positions

    assert join_negative_positions(["run", "--goal", "-0.1,0.4,0.3", "--start", ".5,0,.3"]) == [
        "run",
        "--goal=-0.1,0.4,0.3",
        "--start",
        ".5,0,.3",
    ]
    # Not a position: left for argparse to refuse; after `--` nothing is touched.
    assert join_negative_positions(["--goal", "--seed", "1"]) == ["--goal", "--seed", "1"]
    assert join_negative_positions(["--", "--goal", "-1"]) == ["--", "--goal", "-1"]
    # Parsed as the goal, so the error is about the goal's value, not "expected one argument".
    argv = ["run", "--controller", "open-loop", "--object", "Domino", "--goal", "-5,0,0.3"]
    assert main(argv) == 2
    assert "goal (-5, 0, 0.3) m is beyond the arm's reach" in one_line_error(
        capsys.readouterr().err, "run"
    )


@pytest.mark.parametrize(
    ("motion", "goal"),
    [("tm1", (0.5, 0.0, 0.3)), ("tm2", (0.5, 0.0009, 0.3)), ("tm3", (0.5, 0.0, 0.3))],
)
def test_a_reference_that_carries_nothing_is_refused(
    motion: str, goal: tuple[float, float, float]
) -> None:
    from slipmpc.sim.trajectories import TrajectoryError, reference_twists

    start = (0.5, 0.0, 0.3)
    lift = {"lift": 0.0} if motion == "tm3" else {}
    with pytest.raises(TrajectoryError, match="must carry the object at least 1 mm"):
        reference_twists(motion, "trapezoid", start, goal, **lift)  # type: ignore[arg-type]
    # 1 mm is enough (and TM-3's lift alone makes a path).
    far = (0.501, 0.0, 0.3) if motion != "tm3" else goal
    assert reference_twists(motion, "trapezoid", start, far).shape[1] == 6


def test_an_optimiser_that_can_sample_nothing_but_the_reference_is_refused() -> None:
    with pytest.raises(ValueError, match="at least one component > 0"):
        slipmpc.OptimiserConfig(initial_std=0.0)
    assert slipmpc.OptimiserConfig(initial_std=[0.03, 0, 0, 0, 0, 0]).initial_std[0] == 0.03


# --------------------------------------------------------------- a review of the Python API
def test_env_config_bounds_its_rates_and_checks_its_parts() -> None:
    from slipmpc.sim.env import EnvConfig, EnvError, SlipEnv

    with pytest.raises(EnvError, match=r"timestep must be in \[0.0001, 0.01\] s"):
        EnvConfig(timestep=1e-6)  # 50 000 MuJoCo steps a period: a reset that never ends
    with pytest.raises(EnvError, match=r"tactile must be a slipmpc\.sim\.tactile\.TactileConfig"):
        EnvConfig(tactile=None)  # type: ignore[arg-type]
    with pytest.raises(EnvError, match="config must be an EnvConfig"):
        SlipEnv({"timestep": 0.002})  # type: ignore[arg-type]
    with pytest.raises(EnvError, match=r"grasp_depth 0\.2 m must be less than Domino's height"):
        SlipEnv(EnvConfig(grasp_depth=0.2)).reset("Domino")
    with pytest.raises(EnvError, match="check_reference must be True or False"):
        SlipEnv().reset("Domino", check_reference="no")  # type: ignore[arg-type]


def test_the_mhz2_with_no_force_given_says_which_force_it_could_not_take() -> None:
    from slipmpc.sim.env import SlipEnv
    from slipmpc.sim.gripper import GripperError

    with pytest.raises(GripperError, match=r"Domino's gentle grasp, .* N \(the grip force when"):
        SlipEnv().reset("Domino", gripper="mhz2")


def test_joint_speed_helpers_check_the_twist_they_are_given() -> None:
    from slipmpc.sim.env import EnvError, SlipEnv

    env = SlipEnv()
    env.reset("Domino")
    with pytest.raises(EnvError, match="twist must be finite"):
        env.slow_to_joint_limits(np.full(6, np.nan))  # was passed on as "not slowed"
    with pytest.raises(EnvError, match=r"margin must be a number in \(0, 1\]"):
        env.joint_speed_scale(np.full(6, 0.1), margin=float("nan"))
    with pytest.raises(EnvError, match=r"shape \(6,\)"):
        env.joint_speed_scale(np.zeros(5))
    slowed, was = env.slow_to_joint_limits([0.1, 0, 0, 0, 0, 0])
    assert isinstance(slowed, np.ndarray)
    assert not was
    # Beyond the Cartesian limits is not an error here: slowing it is what brings it within.
    slowed, was = env.slow_to_joint_limits([2.0, 0, 0, 0, 0, 0])
    assert was
    assert 0.0 < slowed[0] < 1.7


def test_a_reference_is_bounded_in_time_and_its_params_typed() -> None:
    from slipmpc.sim.trajectories import TrajectoryError, TrapezoidParams, reference_twists

    with pytest.raises(TrajectoryError, match="at most 600 s"):
        reference_twists(params=TrapezoidParams(v_max=1e-6))  # 600 MB of twists, before
    with pytest.raises(TrajectoryError, match="params must be a TrapezoidParams"):
        reference_twists(params={"v_max": 0.3})  # type: ignore[arg-type]
    with pytest.raises(TrajectoryError, match=r"yaw must be a finite angle in \[-2π, 2π\]"):
        reference_twists("tm2", yaw=1e6)
    assert TrapezoidParams(v_max=np.float32(0.25)).v_max == pytest.approx(0.25)


def test_random_motions_check_their_arguments() -> None:
    from slipmpc.sim.trajectories import TrajectoryError, random_smooth_motion

    start = np.array([0.4, -0.3, 0.3])
    with pytest.raises(TrajectoryError, match=r"rng must be a numpy\.random\.Generator"):
        random_smooth_motion(0, start)  # type: ignore[arg-type]
    with pytest.raises(TrajectoryError, match="start must have shape"):
        random_smooth_motion(np.random.default_rng(0), np.array([0.4, 0.3]))
    with pytest.raises(TrajectoryError, match="dt must be"):
        random_smooth_motion(np.random.default_rng(0), start, dt=0.0)


def test_a_robot_task_checks_every_field() -> None:
    from slipmpc.robot import Task

    ref = np.zeros((3, 6))
    for kwargs, says in (
        ({"reference": ref * (1 + 2j)}, "must be real numbers"),
        ({"reference": [["1"] * 6]}, "must be real numbers"),
        ({"reference": np.zeros((3, 6), bool)}, "must be real numbers"),
        ({"grip_force": float("nan")}, "grip_force must be a finite number of N >= 0"),
        ({"grip_force": -5.0}, "grip_force must be a finite number of N >= 0"),
        ({"safe_force": float("nan")}, "safe_force must be a number of N > 0"),
        ({"seed": -1}, "seed must be an integer >= 0"),
        ({"dt": 1e-300}, r"dt must be a control period in \[0.001, 1\] s"),
        ({"dt": True}, r"dt must be a control period"),
        ({"object_name": 5}, "object_name must be a str"),
    ):
        args = {"reference": ref, **kwargs}
        with pytest.raises(ValueError, match=says):
            Task(**args)  # type: ignore[arg-type]
    task = Task(ref, dt=np.float32(0.05), max_steps=np.int64(5), seed=np.int64(2))
    assert (task.dt, task.steps, task.seed) == (pytest.approx(0.05), 5, 2)


def test_loop_config_flags_are_strict() -> None:
    from slipmpc.robot import LoopConfig

    with pytest.raises(ValueError, match="handle_signals must be True or False"):
        LoopConfig(handle_signals="no")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="step_timeout"):
        LoopConfig(step_timeout=True)
    with pytest.raises(ValueError, match="stop_bounds must be a StopBounds"):
        LoopConfig(stop_bounds={})  # type: ignore[arg-type]


def test_an_object_size_must_be_written_in_order() -> None:
    from slipmpc.sim.objects import ObjectSpec, ObjectSpecError

    with pytest.raises(ObjectSpecError, match=r"size must be a list \[x, y, z\]"):
        ObjectSpec("B", {0.12, 0.05, 0.18}, 0.3)  # type: ignore[arg-type]
    assert ObjectSpec("B", np.array([0.12, 0.05, 0.18]), 0.3).size == (0.12, 0.05, 0.18)


def test_a_broken_model_file_is_an_error_not_a_quiet_fallback(tmp_path: Path) -> None:
    from slipmpc.model_files import ModelFileError, default_models_dir

    for f in default_models_dir().glob("*.onnx"):
        (tmp_path / f.name).symlink_to(f)
    ensemble = tmp_path / "actp_rollout_slip_ensemble_int8.onnx"
    ensemble.unlink()
    ensemble.symlink_to(tmp_path / "nowhere.onnx")
    with pytest.raises(ModelFileError, match="is a link to nothing"):
        slipmpc.ProactiveController.from_pretrained(tmp_path)
    ensemble.unlink()
    ensemble.mkdir()
    with pytest.raises(ModelFileError, match="is not a file"):
        slipmpc.ProactiveController.from_pretrained(tmp_path)
    with pytest.raises(ModelFileError, match="models_dir must be a directory path"):
        slipmpc.ProactiveController.from_pretrained(5)  # type: ignore[arg-type]


def test_a_masked_input_with_masked_entries_is_refused() -> None:
    ctl = slipmpc.ReactiveTrajectoryController.from_pretrained()
    t, r, x, o = np.zeros((10, 48)), np.zeros((10, 6)), np.zeros((10, 6)), np.zeros(6)
    with pytest.raises(slipmpc.DTypeError, match="a masked array with 480 masked entries"):
        ctl.step(np.ma.masked_array(t, mask=True), r, x, o)
    assert ctl.step(np.ma.masked_array(t), r, x, o).command.shape == (6,)  # nothing masked


def test_video_quality_and_unreadable_videos_are_video_errors(tmp_path: Path) -> None:
    from slipmpc.video import VideoError, VideoWriter, probe_video

    with pytest.raises(VideoError, match=r"quality must be a number in \[1, 10\]"):
        VideoWriter(tmp_path / "q.gif", 20, (64, 48), quality=0.5)
    text = tmp_path / "t.gif"
    text.write_text("not a picture")
    with pytest.raises(VideoError, match=r"does not decode as a \.gif video"):
        probe_video(text)
    with pytest.raises(VideoError, match="no video at"):
        probe_video(tmp_path / "none.gif")


def test_gym_refuses_options_and_lists_of_the_wrong_type() -> None:
    with pytest.raises(TypeError, match="options must be a dict"):
        CarryEnv().reset(options="Domino")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="objects must be a name or a list of names"):
        CarryEnv(objects=5)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="render_config must be a RenderConfig"):
        CarryEnv(render_config="x")  # type: ignore[arg-type]


# --------------------------------------------------------------- a review of the command line
def status(argv: list[str]) -> int | str | None:
    """``slipmpc argv``'s exit status, whether main returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--lr", "inf"),
        ("--lr", "0"),
        ("--pos-weight", "nan"),
        ("--classifier-epochs", "-1"),
        ("--time-budget", "-1"),
        ("--classifier-hidden", "0"),
        ("--threads", "100000"),
        ("--hidden", "100000000"),
        ("--seed", "99999999999999999999999"),
        ("--limit-trials", "0"),
    ],
)
def test_train_refuses_nonsense_settings_before_reading_data(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str
) -> None:
    pytest.importorskip("torch")
    argv = ["train", "--data", str(tmp_path / "none.h5"), "--out", str(tmp_path / "run")]
    assert status([*argv, option, value]) == 2
    assert f"argument {option}" in capsys.readouterr().err


def test_training_configs_check_their_ranges() -> None:
    pytest.importorskip("torch")
    from slipmpc.models.ensemble import EnsembleTrainConfig
    from slipmpc.models.train import TrainConfig

    with pytest.raises(slipmpc.InputError, match=r"TrainConfig.classifier_hidden must be"):
        TrainConfig(classifier_hidden=0)
    with pytest.raises(slipmpc.InputError, match=r"TrainConfig.pos_weight must be a finite"):
        TrainConfig(pos_weight=float("nan"))
    with pytest.raises(slipmpc.InputError, match="kappa must be a finite number >= 0"):
        EnsembleTrainConfig(kappa=float("nan"))
    with pytest.raises(slipmpc.InputError, match=r"dropout must be in \[0, 1\)"):
        EnsembleTrainConfig(dropout=1.5)


def test_train_never_writes_over_a_finished_run_and_checks_export_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("torch")
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text("{}")
    argv = ["train", "--data", str(tmp_path / "none.h5"), "--out", str(run)]
    assert main(argv) == 2
    assert "already holds a training run (metrics.json); --resume it" in one_line_error(
        capsys.readouterr().err, "train"
    )
    (run / "metrics.json").unlink()
    assert main([*argv, "--export", "/proc/e"]) == 2  # before the (missing) data are read
    assert "--export" in one_line_error(capsys.readouterr().err, "train")


def test_train_ensemble_never_writes_over_a_finished_ensemble(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("torch")
    (tmp_path / "ensemble.pt").write_bytes(b"trained")
    argv = ["train-ensemble", "--run", str(tmp_path), "--data", str(tmp_path / "none.h5")]
    assert main(argv) == 2  # before the run's ACTP or the (missing) data are read
    assert "already holds a training run (ensemble.pt); --resume it" in one_line_error(
        capsys.readouterr().err, "train-ensemble"
    )
    assert (tmp_path / "ensemble.pt").read_bytes() == b"trained"


def test_random_weights_are_never_exported_over_trained_models(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("torch")
    from slipmpc.model_files import default_models_dir

    shipped = default_models_dir() / "actp.onnx"
    (tmp_path / "actp.onnx").symlink_to(shipped)
    assert main(["export", "--random", "--out", str(tmp_path)]) == 2
    assert "holds trained models (actp.onnx)" in one_line_error(capsys.readouterr().err, "export")
    assert (tmp_path / "actp.onnx").resolve() == shipped.resolve()
    assert status(["export", "--random", "--run", str(tmp_path), "--out", str(tmp_path)]) == 2
    assert "takes no --run" in capsys.readouterr().err
    assert status(["export", "--random"]) == 2  # no default --out (it was the shipped models')
    assert "--out" in capsys.readouterr().err


def test_the_same_data_set_twice_is_refused(tmp_path: Path) -> None:
    from slipmpc.model_files import ModelFileError
    from slipmpc.models.data import load_trials

    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    data_file(a)
    data_file(b)
    with pytest.raises(ModelFileError, match="hold the same bytes"):
        load_trials([a, b])
    with pytest.raises(ModelFileError, match="hold the same bytes"):
        load_trials([a, a])
    (tmp_path / "other").mkdir()
    c = tmp_path / "other" / "a.h5"  # other bytes, the same name: the ids would collide
    c.write_bytes(b"\x89HDF\r\n\x1a\nother trials")
    with pytest.raises(ModelFileError, match="have the same name: trial ids are"):
        load_trials([a, c])


def test_a_user_object_may_not_take_a_catalogue_name(tmp_path: Path) -> None:
    from slipmpc.sim.objects import (
        ObjectSpecError,
        get_object,
        load_objects_toml,
        resolve_objects,
    )

    mine = tmp_path / "mine.toml"
    mine.write_text('name = "domino"\nsize = [0.08, 0.05, 0.15]\nmass = 0.25\n')
    with pytest.raises(ObjectSpecError, match="has the name of the catalogue's 'Domino'"):
        load_objects_toml(mine)
    d = get_object("Domino")
    same = tmp_path / "same.toml"  # the catalogue's own parameters: the same object
    same.write_text(
        f'name = "Domino"\nsize = {list(d.size)}\nmass = {d.mass}\n'
        f"com_offset = {list(d.com_offset)}\nfriction = {d.friction}\n"
        f"safe_force = {d.safe_force}\n"
    )
    assert load_objects_toml(same) == [d]
    tea = tmp_path / "tea.toml"
    tea.write_text('name = "Tea"\nsize = [0.08, 0.05, 0.15]\nmass = 0.25\n')
    other = tmp_path / "other_tea.toml"
    other.write_text('name = "tea"\nsize = [0.08, 0.05, 0.15]\nmass = 0.3\n')
    with pytest.raises(ObjectSpecError, match="two different objects share the name 'tea'"):
        resolve_objects(f"{tea},{other}")


def test_options_a_run_was_given_are_used_or_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from slipmpc.arguments import join_negative_positions

    assert join_negative_positions(["--goal", "-inf,0,0"]) == ["--goal=-inf,0,0"]
    argv = ["run", "--controller", "open-loop", "--object", "Domino"]
    assert main([*argv, "--models-dir", str(tmp_path / "nope")]) == 2  # was ignored
    assert "nope" in one_line_error(capsys.readouterr().err, "run")
    paper_actp = str(slipmpc.model_files.default_models_dir() / "actp.onnx")
    data = tmp_path / "d.h5"
    data_file(data)
    ev = ["evaluate-models", "--data", str(data), "--variant", "small", "--actp", paper_actp]
    assert main(ev) == 2
    assert "come from different exports" in one_line_error(
        capsys.readouterr().err, "evaluate-models"
    )


def test_an_experiment_with_a_bad_models_dir_is_one_line(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    argv = ["experiment", "--quiet", "table2", "--out", str(tmp_path / "e")]
    assert main([*argv, "--workers", "2", "--models-dir", str(tmp_path / "nope")]) == 2
    err = capfd.readouterr().err  # the workers' stderr too
    assert "Traceback" not in err
    assert "slip_classifier.onnx: does not exist" in one_line_error(err, "experiment")
    assert not (tmp_path / "e").exists()  # nothing written: no empty folder left behind
    kept = tmp_path / "kept"
    kept.mkdir()
    assert main(["experiment", "--quiet", "table2", "--out", str(kept), "--models-dir", "/x"]) == 2
    assert kept.is_dir()  # a folder that was there stays


def test_one_object_options_say_what_they_take(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", "--controller", "open-loop", "--object", "train"]) == 2
    assert "--object takes one object" in one_line_error(capsys.readouterr().err, "run")
    two = tmp_path / "two.toml"
    two.write_text(
        '[[object]]\nname = "A1"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\n'
        '[[object]]\nname = "B2"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\n'
    )
    assert main(["demo", "--object", str(two)]) == 2
    assert "--object takes one" in one_line_error(capsys.readouterr().err, "demo")
    assert main(["robot", "--object", str(two)]) == 2
    assert "catalogue object's name here, not a file" in one_line_error(
        capsys.readouterr().err, "robot"
    )
