"""A grasp that turns or loses its object before the motion, and settings that were accepted
and then ignored or failed mid-trial, each pinned by a test that failed before its fix."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cli_checks import one_line_error
from slipmpc.cli import main
from slipmpc.control.baselines import GripForceConfig, SlipDetector
from slipmpc.control.factory import ControllerSettings, make_controller
from slipmpc.eval.experiments import ExperimentConfig, robustness_draws, run_experiment
from slipmpc.eval.runner import TrialSpec, run_trial
from slipmpc.sim.env import GraspError, SlipEnv
from slipmpc.sim.objects import ObjectSpec, get_object

OFF_CENTRE = ObjectSpec("OffCentre", (0.2, 0.05, 0.15), 0.6, (0.03, 0.0, 0.0), 0.6, 30.0)


def toml_of(spec: ObjectSpec, path: Path) -> Path:
    """``spec`` as a user object file."""
    path.write_text(
        f'name = "{spec.name}"\nsize = {list(spec.size)}\nmass = {spec.mass}\n'
        f"com_offset = {list(spec.com_offset)}\nfriction = {spec.friction}\n"
        f"safe_force = {spec.max_grip_force}\n"
    )
    return path


# ------------------------------------------------------------------------ the grasp's turn
def test_the_grasp_turn_is_measured() -> None:
    env = SlipEnv()
    env.reset(get_object("Kleenex"))
    assert abs(env.grasp_turn_deg) < 0.5
    env.reset(OFF_CENTRE)  # 30 mm off centre in a grasp set by its weight: it pivots
    assert abs(env.grasp_turn_deg) > 20.0


def test_run_warns_of_an_object_that_turned_in_the_grasp(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # It reported "RTS 0, MOR 5.65 deg" for an object turned 28.7° before the motion.
    obj = toml_of(OFF_CENTRE, tmp_path / "off.toml")
    out = tmp_path / "t.json"
    argv = ["run", "--controller", "open-loop", "--object", str(obj), "--json", str(out)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "warning: OffCentre turned -28." in err
    assert "in the hand while it was grasped and lifted, past the 6 deg" in err
    assert json.loads(out.read_text())["grasp_turn_deg"] == pytest.approx(-28.7, abs=0.5)


def test_an_object_lost_before_the_motion_is_an_error_not_a_trial(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Held with a margin of 1.02 over its weight, the lift dropped it; the run scored
    # "RTS 51, MOR 0.00 deg, object DROPPED" and exited 0.
    ice = ObjectSpec("Ice", (0.08, 0.05, 0.15), 0.2, friction=0.05, safe_force=20.0)
    with pytest.raises(GraspError, match="the grasp did not hold Ice: it fell from the pads"):
        run_trial(SlipEnv(), make_controller("open-loop"), TrialSpec(ice, "tm1", "trapezoid"))
    assert (
        main(
            ["run", "--controller", "open-loop", "--object", str(toml_of(ice, tmp_path / "i.toml"))]
        )
        == 2
    )
    assert "before the motion started" in one_line_error(capsys.readouterr().err, "run")


def test_a_long_object_is_picked_from_a_table_that_holds_it() -> None:
    # A 0.4 m box whose centre of mass overhung the fixed 0.24 m table tipped off it before
    # the fingers closed.
    long = ObjectSpec("Long", (0.4, 0.05, 0.15), 0.5, (0.18, 0.0, 0.0), 0.6, 20.0)
    obs = SlipEnv().reset(long)
    assert not obs.dropped


def test_robustness_draws_replace_a_turned_grasp_in_place(monkeypatch: pytest.MonkeyPatch) -> None:
    import slipmpc.contract

    draws = robustness_draws(12, 0)
    env = SlipEnv()
    for s in draws:
        env.reset(s.object_spec, s.motion, s.profile, start=s.start, goal=s.goal)
        assert abs(env.grasp_turn_deg) <= 6.0, s.object_name
    # Without the rule (a threshold nothing passes), draws R000, R008, R011 turn 18°, 8.5°
    # and 7.7° in the grasp; the rule replaces those three and leaves the other nine as is.
    monkeypatch.setattr(slipmpc.contract, "SLIP_THRESHOLD_DEG", float("inf"))
    unruled = robustness_draws(12, 0)
    differ = [a.object_name for a, b in zip(draws, unruled, strict=True) if a != b]
    assert differ == ["R000", "R008", "R011"]
    assert [d.seed for d in draws] == list(range(12))
    # ... not from the main stream's next draws (drawn again under another name)
    later = {(s.object_spec.size, s.start) for s in robustness_draws(30, 0)}
    for i in (0, 8, 11):
        assert (draws[i].object_spec.size, draws[i].start) not in later


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n": -5}, r"n must be an integer in \[1, 100,000\], got -5"),
        ({"n": float("nan")}, "n must be an integer"),
        ({"n": "2"}, "n must be an integer"),
        ({"n": 2, "seed": -1}, r"seed must be an integer in \[0, 2\*\*32\)"),
        ({"n": 2, "ranges": {"mass": (0.1, 0.2)}}, "ranges must be an ObjectRanges, got dict"),
    ],
)
def test_robustness_draws_check_their_arguments(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        robustness_draws(**kwargs)


# ------------------------------------------------------------------ the grip-force baseline
@pytest.mark.parametrize(
    ("frames", "message"),
    [
        (np.full((10, 48), np.nan, np.float32), "must be finite and within ±1000 N, got nan"),
        (np.full((10, 48), np.inf, np.float32), "got inf at flat index 0"),
        (np.full((10, 48), 1e6, np.float32), r"got 1000000\.0 at flat index 0"),
        (np.zeros((1, 48), np.float32), r"frames must have shape \[10, 48\].*got \[1, 48\]"),
    ],
)
def test_the_slip_detector_refuses_what_no_sensor_reads(frames: np.ndarray, message: str) -> None:
    # NaN frames read as "no slip" (p 0.037) and held the grasp as it was.
    with pytest.raises(ValueError, match=message):
        SlipDetector().probability(frames)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_force": 1e6}, r"6\.8 <= min_force < max_force <= 47\.6 N"),
        ({"max_force": float("inf")}, "finite numbers"),
        ({"force_step": float("inf")}, "finite numbers"),
        ({"release_step": float("nan")}, "finite numbers"),
        ({"min_force": 1.0}, r"6\.8 <= min_force"),
        ({"cap_at_safe_force": "no"}, "cap_at_safe_force must be a bool"),
    ],
)
def test_grip_force_settings_outside_the_gripper_are_refused(kwargs: dict, message: str) -> None:
    # They failed in the gripper at the first detected slip, mid-trial.
    with pytest.raises(ValueError, match=message):
        GripForceConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"precision": "bogus"}, r"precision must be one of \['fp32', 'int8'\] or None"),
        ({"variant": "huge"}, r"variant must be one of \['paper', 'small'\]"),
        ({"ensemble": 1}, "ensemble must be True, False or None"),
        ({"threads": 0}, "threads must be a positive integer"),
        ({"trajectory": {"samples": 0}}, r"samples: must be an integer in \[1, 65536\]"),
        ({"trajectory": {"nope": 1}}, 'unknown key "nope"'),
        ({"grip": {"force_step": -1.0}}, "force_step > 0"),
        ({"grip": {"nope": 1}}, "grip settings: .*nope"),
    ],
)
def test_controller_settings_are_checked_for_every_controller(kwargs: dict, message: str) -> None:
    # Settings a controller does not use were never looked at: make_controller("grip-force")
    # took precision="bogus" and trajectory={"samples": 0}.
    with pytest.raises(ValueError, match=message):
        ControllerSettings(**kwargs)


def test_the_grip_force_name_decides_its_cap() -> None:
    # grip={"cap_at_safe_force": False} built the capped baseline all the same.
    with pytest.raises(ValueError, match="for the uncapped one use grip-force-uncapped"):
        make_controller("grip-force", ControllerSettings(grip={"cap_at_safe_force": False}))
    with pytest.raises(ValueError, match="for the capped one use grip-force,"):
        make_controller("grip-force-uncapped", ControllerSettings(grip={"cap_at_safe_force": True}))


# ------------------------------------------------------------------------- run, experiments
@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            ["--controller", "grip-force", "--precision", "fp32"],
            "--precision chooses the proactive",
        ),
        (["--controller", "open-loop", "--tactile"], "--tactile adds the tactile frames to the"),
    ],
)
def test_run_refuses_settings_it_would_ignore(
    extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", "--object", "Domino", *extra]) == 2
    assert message in one_line_error(capsys.readouterr().err, "run")


@pytest.mark.skipif(shutil.which("xelatex") is not None, reason="xelatex is installed here")
def test_a_pgf_figure_without_tex_is_refused_before_the_trial(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The trial ran, then matplotlib's PGF backend failed with a traceback.
    argv = [
        "run",
        "--controller",
        "open-loop",
        "--object",
        "Domino",
        "--plot",
        str(tmp_path / "f.pgf"),
    ]
    assert main(argv) == 2
    assert "a .pgf figure is written through xelatex" in one_line_error(
        capsys.readouterr().err, "run"
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"repeats": 0}, "repeats must be a positive integer or None, got 0"),
        ({"repeats": -1}, "repeats must be a positive integer"),
        ({"workers": 0}, "workers must be a positive integer"),
        ({"videos": -1}, "videos must be an integer >= 0"),
        (
            {"objects": "Domino"},
            "objects must be a non-empty sequence of names or None, got 'Domino'",
        ),
        ({"out": 3}, "out must be a path"),
    ],
)
def test_experiment_config_is_checked(tmp_path: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ExperimentConfig(**{"out": tmp_path, **kwargs})


def test_tune_refuses_what_its_grid_would_override(tmp_path: Path) -> None:
    # --no-ensemble was overridden by half the proactive rows and recorded anyway; a controller
    # without a grid ran open loop alone and reported it as the best setting.
    with pytest.raises(ValueError, match="it takes no --ensemble / --no-ensemble"):
        run_experiment("tune", ExperimentConfig(tmp_path, ControllerSettings(ensemble=False)))
    cfg = ExperimentConfig(tmp_path, controllers=("grip-force-uncapped",))
    with pytest.raises(
        ValueError, match=r"no grid for \['grip-force-uncapped'\]; it tunes .*always"
    ):
        run_experiment("tune", cfg)
    assert not any(tmp_path.iterdir())


def test_an_experiment_records_what_each_controller_ran_with(tmp_path: Path) -> None:
    # The header's trajectory_config is what was asked for (threshold null, margin 0.05);
    # the reactive controller ran at 0.5 / 0.0 and that was recorded nowhere.
    cfg = ExperimentConfig(tmp_path, workers=1, repeats=1, progress=False)
    payload = run_experiment("reactive-vs-proactive", cfg)
    configs = {c["controller"]: c["config"] for c in payload["controller_configs"]}
    assert set(configs) == {"open-loop", "reactive-traj", "proactive"}
    reactive, proactive = configs["reactive-traj"], configs["proactive"]
    assert reactive["threshold"] == 0.5
    assert reactive["min_risk_reduction"] == 0.0
    assert proactive["min_risk_reduction"] == 0.05
    assert proactive["threshold"] is not None
    stored = json.loads((tmp_path / "reactive_vs_proactive.json").read_text())
    assert stored["controller_configs"] == payload["controller_configs"]


@pytest.mark.parametrize("during_import", [False, True])
def test_ctrl_c_while_the_cli_starts_is_an_interrupt_not_a_traceback(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], during_import: bool
) -> None:
    # build_parser imports MuJoCo and ONNX Runtime outside main's handlers: a Ctrl-C in that
    # second was a traceback, or MuJoCo's "ImportError: initialization failed".
    import slipmpc.cli

    def interrupted() -> None:
        if not during_import:
            raise KeyboardInterrupt
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(slipmpc.cli, "build_parser", interrupted)
    assert main(["run", "--object", "Domino", "--controller", "open-loop"]) == 130
    assert capsys.readouterr().err.strip() == "slipmpc: interrupted"


def test_the_gym_env_reports_the_grasp_turn() -> None:
    from slipmpc.gym import CarryEnv

    env = CarryEnv(objects=[OFF_CENTRE])
    _, info = env.reset(seed=0)
    assert info["grasp_turn_deg"] == pytest.approx(env.unwrapped.sim.grasp_turn_deg)
    assert abs(info["grasp_turn_deg"]) > 20.0
    _, _, _, _, info = env.step(np.zeros(6, np.float32))
    assert info["grasp_turn_deg"] == pytest.approx(env.unwrapped.sim.grasp_turn_deg)
    env.close()


def test_a_randomised_world_the_grasp_loses_is_recorded_not_raised() -> None:
    # An experiment with --randomise stopped at the first such trial, losing every other one:
    # the robot grasps the nominal object's way, and a heavier, slipperier draw it cannot lift
    # is an outcome of the randomisation.
    from dataclasses import replace

    from slipmpc.sim.randomise import TrialEffects

    rice = get_object("Rice")
    world = replace(rice, mass=rice.mass * 1.2, friction=rice.friction * 0.8)
    spec = TrialSpec(rice, "tm1", "trapezoid", effects=TrialEffects(object=world))
    log = run_trial(SlipEnv(), make_controller("open-loop"), spec)
    assert log.dropped


def test_numpy_numbers_and_iterables_are_taken(tmp_path: Path) -> None:
    assert GripForceConfig(force_step=np.float32(5.0), max_force=np.float64(40.0)).max_force == 40
    cfg = ExperimentConfig(tmp_path, repeats=np.int64(2), objects=(o for o in ["Domino"]))
    assert cfg.repeats == 2
    assert cfg.objects == ("Domino",)  # a generator was used up by the check and ran defaults
    with pytest.raises(ValueError, match="objects must be a non-empty sequence of names"):
        ExperimentConfig(tmp_path, objects=())
    assert len(robustness_draws(np.int64(1), np.uint32(0))) == 1


def test_a_failed_reset_leaves_no_grasp_turn_of_the_last_object() -> None:
    env = SlipEnv()
    env.reset(OFF_CENTRE)
    with pytest.raises(ValueError, match="beyond"):
        env.reset(get_object("Domino"), start=(0.9, 0.0, 0.3))
    assert np.isnan(env.grasp_turn_deg)


def test_output_into_a_closed_pipe_ends_quietly() -> None:
    # `slipmpc demo | head -1` ended with "slipmpc demo: error: [Errno 32] Broken pipe", exit 2.
    import subprocess
    import sys

    argv = [sys.executable, "-m", "slipmpc.cli", "run", "--controller", "open-loop"]
    p = subprocess.Popen(
        [*argv, "--object", "Domino"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert p.stdout is not None
    assert p.stderr is not None
    p.stdout.close()  # the reader goes away at once, as `| head -c 0` does
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141, err
    assert err == ""


def test_an_experiment_says_which_earlier_results_it_replaces(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "tune.json").write_text("{}")
    assert main(["experiment", "tune", "--ensemble", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"tune.json in {tmp_path} will be replaced by this run's results" in err
    assert (tmp_path / "tune.json").read_text() == "{}"  # an experiment that fails keeps them
