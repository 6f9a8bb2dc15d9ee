"""Short closed-loop runs of each controller with tiny random models (real MuJoCo + ORT)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slipmpc.contract import HORIZON, MHZ2_MIN_FORCE
from slipmpc.control.baselines import GripForceController, SlipDetector
from slipmpc.control.factory import CONTROLLERS, ControllerSettings, make_controller
from slipmpc.control.interface import Controller, History, TrialInfo
from slipmpc.control.proactive import per_step_bounds
from slipmpc.control.reference import feasible_pace, motion_steps, plan_progress
from slipmpc.control.trajectory import TrajectoryModulationController
from slipmpc.eval.parallel import Job, run_jobs
from slipmpc.eval.runner import TrialSpec, run_trial
from slipmpc.sim.env import SlipEnv
from slipmpc.sim.objects import get_object

# A short TM-1 (0.12 m): about 13 control steps.
SHORT = {"start": (0.4, -0.3, 0.3), "goal": (0.35, -0.19, 0.3)}


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from slipmpc.models import export_random

    out = tmp_path_factory.mktemp("tiny_models")
    export_random(out, hidden=16, seed=3)
    return out


@pytest.fixture(scope="module")
def env() -> SlipEnv:
    return SlipEnv()


def _spec(**kw: object) -> TrialSpec:
    args: dict[str, object] = {"profile": "trapezoid", "seed": 1, **SHORT, **kw}
    return TrialSpec("Domino", "TM-1", **args)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", CONTROLLERS)
def test_each_controller_runs_a_short_trial(name: str, models: Path, env: SlipEnv) -> None:
    ctl = make_controller(name, ControllerSettings(models_dir=str(models)))
    assert isinstance(ctl, Controller)
    log = run_trial(env, ctl, _spec(), SlipDetector(models))
    t = len(log.time)
    # the trial runs the plan (with its hold) and, if the hand is not at the goal yet, on
    # until it is or the time limit (log.steps) comes
    assert len(env.reference) < log.steps
    assert t <= log.steps
    assert t >= len(env.reference) or log.dropped or log.metrics.fault
    assert 8 <= t <= 30
    assert log.command.shape == log.reference.shape == log.measured.shape == (t, 6)
    assert log.tactile.shape == (t, 2, 48)
    assert log.slip_pred.shape == (t, HORIZON)
    assert np.all((log.slip_now >= 0.0) & (log.slip_now <= 1.0))
    missing = log.steps - t if log.dropped else 0
    assert log.metrics.rts == int(np.sum(np.abs(log.rotation_deg) > 6.0)) + missing
    assert log.metrics.mor_deg == pytest.approx(np.abs(log.rotation_deg).max())
    if name == "open-loop":
        np.testing.assert_allclose(log.command, log.reference)
        assert log.metrics.drt == pytest.approx(0.0, abs=1e-9)
    if name in ("proactive", "reactive-traj"):
        assert np.all(log.elapsed_ms > 0.0)
        assert log.controller_config["threshold"] == pytest.approx(0.5)
    if name in ("proactive", "reactive-traj"):
        assert np.all(np.isfinite(log.slip_pred))
    else:
        assert np.all(np.isnan(log.slip_pred))


def test_grip_force_rises_to_the_limit_when_slip_is_always_detected(
    models: Path, env: SlipEnv
) -> None:
    ctl = make_controller(
        "grip-force",
        ControllerSettings(models_dir=str(models), grip={"threshold": 1e-6, "force_step": 5.0}),
    )
    assert isinstance(ctl, GripForceController)
    log = run_trial(env, ctl, _spec())
    assert log.detected.all()
    cmds = log.grip_command[~np.isnan(log.grip_command)]
    # A Domino's gentle grasp (5.7 N) is below the MHZ2's least force: it starts at 6.8 N.
    assert log.controller_config["grip_force"] == MHZ2_MIN_FORCE
    np.testing.assert_allclose(cmds[:3], [11.8, 16.8, 21.8])
    # capped at the packet's safe force (30 N), below the gripper's limit
    safe = get_object("Domino").max_grip_force
    assert safe < ctl.config.max_force
    assert cmds.max() == pytest.approx(safe)
    # the applied force lags the command (dead time, lag, rate limit) but rises
    assert log.grip_force[0] < 11.8
    assert log.grip_force[-1] > 25.0
    assert np.all(np.diff(log.grip_force) >= -1e-9)
    assert not log.metrics.crushed


def test_grip_force_never_detected_keeps_the_force(models: Path, env: SlipEnv) -> None:
    ctl = make_controller(
        "grip-force", ControllerSettings(models_dir=str(models), grip={"threshold": 0.999999})
    )
    log = run_trial(env, ctl, _spec())
    assert not log.detected.any()
    assert np.all(np.isnan(log.grip_command))
    np.testing.assert_allclose(log.grip_force, MHZ2_MIN_FORCE)


def test_trials_start_in_the_objects_gentle_grasp_or_the_one_asked_for(
    models: Path, env: SlipEnv
) -> None:
    ctl = make_controller("open-loop", ControllerSettings(models_dir=str(models)))
    gentle = get_object("Domino").gentle_grip_force
    assert _spec().trial_grip_force == gentle
    log = run_trial(env, ctl, _spec())
    np.testing.assert_allclose(log.grip_force, gentle)
    assert log.controller_config["grip_force"] == gentle
    log = run_trial(env, ctl, _spec(grip_force=9.0))
    np.testing.assert_allclose(log.grip_force, 9.0)
    assert log.spec.to_dict()["grip_force"] == 9.0


def test_proactive_optimises_when_the_threshold_is_low(models: Path, env: SlipEnv) -> None:
    ctl = make_controller(
        "proactive", ControllerSettings(models_dir=str(models), trajectory={"threshold": 0.01})
    )
    log = run_trial(env, ctl, _spec())
    assert log.optimised.any()
    assert log.evaluations[log.optimised].min() > 1
    assert log.metrics.drt > 0.0


@pytest.mark.parametrize("name", ["proactive", "reactive-traj"])
def test_trajectory_controllers_bend_only_while_the_plan_moves(
    name: str, models: Path, env: SlipEnv
) -> None:
    """With slip predicted at every step, the controller optimises while the plan moves (by
    its own clock, which its slowing bends hold back) and follows the reference (the pull to
    the goal) once the plan has come to rest."""
    settings = ControllerSettings(models_dir=str(models), trajectory={"threshold": 0.001})
    ctl = make_controller(name, settings)
    assert isinstance(ctl, TrajectoryModulationController)
    phases = [0.0]  # the clock's phase before each step

    def record(_env: object, _obs: object, info: object) -> None:
        if info is not None:
            phases.append(ctl.clock.phase)

    log = run_trial(env, ctl, _spec(), on_step=record)
    moving = motion_steps(env.reference)
    phase = np.asarray(phases[: len(log.time)])
    assert 0 < moving < len(log.time)
    steps = np.diff(phase)
    assert np.all(steps >= 0.5 - 1e-12)
    assert np.all(steps <= 1.0 + 1e-12)
    assert phase[-1] > moving
    assert log.optimised[phase < moving].any()
    assert not log.optimised[phase >= moving].any()
    assert not log.accepted[phase >= moving].any()
    if name == "proactive":  # the models predict slip there, and the reference is followed
        assert not log.feasible[phase >= moving].all()
    assert log.metrics.goal_error_mm < 10.0


@pytest.mark.parametrize("name", ["proactive", "reactive-traj"])
def test_a_plan_beyond_the_bounds_is_followed_at_its_feasible_pace(
    name: str, models: Path, env: SlipEnv
) -> None:
    """Bounds far below the plan's accelerations: the clock runs at the plan's feasible pace,
    never faster, and the hand still reaches the goal, later by at least the time scaling."""
    bounds = per_step_bounds(0.01)
    ctl = make_controller(name, ControllerSettings(models_dir=str(models), trajectory=bounds))
    assert isinstance(ctl, TrajectoryModulationController)
    phases = [0.0]

    def record(_env: object, _obs: object, info: object) -> None:
        if info is not None:
            phases.append(ctl.clock.phase)

    log = run_trial(env, ctl, _spec(), on_step=record)
    pace = feasible_pace(env.reference, bounds["lower"], bounds["upper"])
    assert 0.3 < pace < 0.9
    assert ctl.clock.pace == pace
    assert np.all(np.diff(phases) <= pace + 1e-12)
    change = np.abs(log.command[1:] - log.measured[:-1])  # from the twist each step observed
    assert np.all(change <= np.asarray(bounds["upper"]) + 1e-6)
    m = log.metrics
    assert m.goal_error_mm < 10.0
    assert m.overrun >= 1.0 / pace - 1.0 - 0.1


def test_trajectory_controller_replays_the_plan_by_its_clock(models: Path, env: SlipEnv) -> None:
    """A clock held back by slowing bends gives the core the plan from its own phase, at its
    schedule of rates, plus the pull to the path's pose at that phase, not the plan at the
    time step; the clock then moves on by the share of the planned twist the command ran."""
    spec = _spec()
    ctl = make_controller("reactive-traj", ControllerSettings(models_dir=str(models)))
    assert isinstance(ctl, TrajectoryModulationController)
    obs = env.reset("Domino", "tm1", "trapezoid", spec.start, spec.goal, seed=1)
    ctl.reset(TrialInfo("Domino", "tm1", "trapezoid", env.reference))
    hist = History(env.reference, [obs] * 7)  # step 6, the hand still at the start
    ctl.clock.phase, ctl.clock.rate = 4.25, 0.5
    phases, rates = ctl.clock.schedule(HORIZON)
    np.testing.assert_allclose(rates[:6], [0.55, 0.6, 0.65, 0.7, 0.75, 0.8])  # ramp 0.05
    np.testing.assert_allclose(phases[:3], [4.25, 4.8, 5.4])
    planned = hist.path.planned_twists(phases)
    pull = hist.path.correction(4.25, obs.hand_pos, obs.hand_quat)
    expected = (rates[:, None] * planned + pull).astype(np.float32)
    assert not np.allclose(expected, hist.reference_window(), atol=1e-4)  # not the time-indexed one
    core = ctl.core
    core.reset()
    want = core.step(
        hist.tactile_context(), hist.robot_context(), expected, obs.twist.astype(np.float32)
    )
    core.reset()
    action = ctl.act(hist)
    np.testing.assert_allclose(action.twist, np.asarray(want.command), rtol=0, atol=0)
    rate = min(max(plan_progress(action.twist, pull, planned[0]), 0.5), 1.0)
    assert ctl.clock.rate == pytest.approx(rate)
    assert ctl.clock.phase == pytest.approx(4.25 + rate)


def test_run_jobs_in_two_processes_keeps_job_order(models: Path) -> None:
    jobs = [
        Job("open-loop", _spec(seed=0)),
        Job("proactive", _spec(seed=1), keep_series=True),
        Job("open-loop", _spec(profile="quintic")),
        Job("grip-force", _spec(seed=2), '{"grip": {"force_step": 2.0}}', tag="fs2"),
    ]
    res = run_jobs(jobs, ControllerSettings(models_dir=str(models)), workers=2, progress=False)
    assert [r.job for r in res] == jobs
    assert res[1].series is not None
    assert res[0].series is None
    assert res[3].config["force_step"] == 2.0
    assert res[3].row()["tag"] == "fs2"
    assert {"rts", "mor_deg", "drt", "rov", "et_ms"} <= set(res[2].metrics)
