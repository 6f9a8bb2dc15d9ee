"""The robot loop's parts: limits, stop ramps, pacing, tasks, the safe stop on errors and
signals (against the real MuJoCo world), and the package's layering."""

from __future__ import annotations

import ast
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import slipmpc
from slipmpc.contract import Observation
from slipmpc.control.baselines import OpenLoopController
from slipmpc.control.factory import make_controller
from slipmpc.control.interface import Action, History
from slipmpc.eval import runner
from slipmpc.eval.runner import TrialSpec
from slipmpc.robot import CartesianLimits, LimitError, LoopConfig, RobotLoop, StopBounds, Task
from slipmpc.robot import limits as lim
from slipmpc.robot import loop as robot_loop
from slipmpc.robot.mujoco_backend import MujocoBackend
from slipmpc.robot.timing import Pacer, TimingStats
from slipmpc.robot.trials import trial_task
from slipmpc.sim.env import SlipEnv

SHORT = {"start": (0.4, -0.3, 0.3), "goal": (0.35, -0.19, 0.3)}
PACKAGE = Path(slipmpc.__file__).resolve().parent / "robot"


@pytest.fixture(scope="module")
def env() -> SlipEnv:
    return SlipEnv()


# ------------------------------------------------------------------ limits
def test_saturate_is_the_runners_to_the_bit() -> None:
    rng = np.random.default_rng(0)
    for scale in (0.1, 1.0, 3.0):
        for _ in range(200):
            tw = rng.normal(0.0, scale, 6)
            a, sa = lim.saturate(tw)
            b, sb = runner.saturate(tw)
            assert sa == sb
            assert np.array_equal(a, b)


def test_clip_command_keeps_acceleration_and_jerk_within_the_limits() -> None:
    limits = CartesianLimits()
    dt = 0.05
    # a jump to 1.6 m/s in one period: 32 m/s², beyond 13 m/s²
    c = lim.clip_command(np.array([1.6, 0, 0, 0, 0, 0]), np.zeros(6), np.zeros(6), dt, limits)
    assert c.clipped
    assert not c.saturated
    assert np.linalg.norm(c.acceleration[:3]) <= 0.98 * 13.0 + 1e-9
    # within one 1 ms cycle the acceleration may jump by 6.5 m/s² at most
    assert np.linalg.norm(c.acceleration[:3]) <= 0.98 * 6500.0 * 1e-3 + 1e-9
    np.testing.assert_allclose(c.twist, c.acceleration * dt)
    # an ordinary step passes untouched (bit for bit)
    tw = np.array([0.05, -0.02, 0.0, 0.0, 0.0, 0.1])
    c = lim.clip_command(tw, np.zeros(6), np.zeros(6), dt, limits)
    assert not c.clipped
    assert not c.saturated
    assert np.array_equal(c.twist, tw)


def test_clip_command_refuses_what_is_not_a_twist() -> None:
    with pytest.raises(LimitError, match="6 finite numbers"):
        lim.clip_command(np.array([0.1, np.nan, 0, 0, 0, 0]), np.zeros(6), np.zeros(6), 0.05)
    with pytest.raises(LimitError, match="6 finite numbers"):
        lim.clip_command(np.zeros(5), np.zeros(6), np.zeros(6), 0.05)


def test_stop_ramp_respects_each_bound_and_ends_at_zero() -> None:
    lower, upper = lim.DEFAULT_STOP_BOUNDS
    v0 = np.array([0.4, -0.23, 0.01, 0.0, 0.3, -1.2])
    ramp = lim.stop_ramp(v0, lower, upper)
    assert np.array_equal(ramp[-1], np.zeros(6))
    steps = np.diff(np.vstack([v0, *ramp]), axis=0)
    assert np.all(steps >= np.asarray(lower) - 1e-12)
    assert np.all(steps <= np.asarray(upper) + 1e-12)
    # as short as the bounds allow: the slowest component sets the length
    assert len(ramp) == math.ceil(1.2 / (0.4 / 3))
    assert lim.stop_ramp(np.zeros(6), lower, upper) == []
    with pytest.raises(ValueError, match="lower < 0 < upper"):
        lim.stop_ramp(v0, upper, lower)


def test_joint_check_names_the_joint_and_the_limit() -> None:
    q = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])
    with pytest.raises(LimitError, match=r"joint 2 at \+2\.500 rad/s.*2\.175"):
        lim.check_joint_motion(q, np.array([0.0, 2.5, 0, 0, 0, 0, 0]), 0.1)
    q_edge = q.copy()
    q_edge[3] = -3.0
    with pytest.raises(LimitError, match=r"joint 4 .* would leave its range"):
        lim.check_joint_motion(q_edge, np.array([0, 0, 0, -1.0, 0, 0, 0]), 0.1)
    lim.check_joint_motion(q_edge, np.array([0, 0, 0, +1.0, 0, 0, 0]), 0.1)  # moving away
    with pytest.raises(ValueError, match=r"\(6, 7\)"):
        lim.joint_velocities(np.zeros((7, 6)), np.zeros(6))


def test_joint_speed_scale_slows_a_twist_into_the_limits_at_the_postures_it_visits() -> None:
    q = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])

    def jacobian(qk: np.ndarray) -> np.ndarray:
        # Joint 1 carries v_x, less of it the further it has turned: a fast twist needs the
        # joint faster at the postures it reaches than where it starts.
        j = np.eye(6, 7)
        j[0, 0] = 1.0 / (1.0 + 0.5 * abs(qk[0]))
        return j

    twist = np.array([3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    s = lim.joint_speed_scale(q, lambda k: [k * twist] * 4, 0.05, jacobian)
    start_only = 0.95 * 2.175 / 3.0  # what the starting posture alone would allow
    assert 0.0 < s < start_only
    lim.check_joint_path(q, [s * twist] * 4, 0.05, jacobian)  # slowed, it fits
    # ... and not much slower than it must: the largest factor that fits, by bisection
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        try:
            lim.check_joint_path(q, [mid * twist] * 4, 0.05, jacobian)
            lo = mid
        except LimitError:
            hi = mid
    assert 0.99 * lo <= s <= lo
    assert lim.joint_speed_scale(q, lambda k: [0.2 * k * twist] * 4, 0.05, jacobian) == 1.0


def test_acceleration_bounds_are_the_controllers_own() -> None:
    proactive = make_controller("proactive")
    lower, upper, source = lim.acceleration_bounds(proactive)
    assert source == "controller"
    assert upper == tuple(proactive.core.config.upper)  # type: ignore[attr-defined]
    assert lower == tuple(proactive.core.config.lower)  # type: ignore[attr-defined]
    lower, upper, source = lim.acceleration_bounds(OpenLoopController())
    assert (lower, upper, source) == (*lim.DEFAULT_STOP_BOUNDS, "default")
    assert (
        tuple(slipmpc.OptimiserConfig().lower),
        tuple(slipmpc.OptimiserConfig().upper),
    ) == lim.DEFAULT_STOP_BOUNDS


# ------------------------------------------------------------------ tasks, timing
def test_task_matches_the_runners_trial() -> None:
    assert robot_loop.FINISH_TIME_MIN == runner.FINISH_TIME_MIN
    spec = TrialSpec("Domino", "TM-2", "cubic")
    task = trial_task(spec)
    # the default step limit is the runner's
    assert Task(task.reference).steps == task.steps
    assert task.grip_force == spec.trial_grip_force
    with pytest.raises(ValueError, match=r"shape \(T >= 1, 6\)"):
        Task(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="finite"):
        Task(np.full((3, 6), np.nan))
    with pytest.raises(ValueError, match="max_steps"):
        Task(np.zeros((3, 6)), max_steps=0)


def test_pacer_keeps_the_period_and_counts_an_overrun() -> None:
    # The robot loop's 50 ms period: long beside a busy host's scheduling delays (a 10 ms
    # period here counted an overrun when the other core's jobs held this one).
    p = Pacer(0.05)
    wakes = [p.start()]
    for _ in range(6):
        wakes.append(p.wait())
    periods = np.diff(wakes)
    assert abs(float(np.median(periods)) - 0.05) < 5e-3
    assert p.overruns == 0
    time.sleep(0.125)  # a step that takes 2.5 periods
    late = p.wait()
    assert p.overruns == 1
    assert p.wait() - late == pytest.approx(0.05, abs=1e-2)  # re-anchored, no burst
    with pytest.raises(ValueError, match="period"):
        Pacer(0.0)


def test_timing_stats_summaries() -> None:
    wake = [0.0, 0.05, 0.101, 0.15]
    st = TimingStats.from_series(0.05, True, wake, wake, wake, [0.001] * 4, [0.0] * 4, [], [], 0)
    assert st.jitter["max"] == pytest.approx(1.0)
    assert st.period["n"] == 3
    assert math.isnan(st.latency["p50"])
    assert "paced 4 steps" in st.line()


# ------------------------------------------------------------------ the safe stop
class Failing:
    """A real controller (open loop) that raises ``exc`` at step ``at``."""

    gripper = "franka"

    def __init__(self, exc: BaseException, at: int) -> None:
        self.inner = OpenLoopController()
        self.name = "failing"
        self.exc = exc
        self.at = at

    def start_force(self, trial_force: float) -> float:
        return trial_force

    def reset(self, info: object) -> None:
        self.inner.reset(info)  # type: ignore[arg-type]

    def act(self, history: History) -> Action:
        if history.step == self.at:
            raise self.exc
        return self.inner.act(history)


def _check_ramp(res: robot_loop.LoopResult) -> None:
    ramp = res.stop.ramp
    assert len(ramp) > 0
    assert np.array_equal(ramp[-1], np.zeros(6))
    prev = np.vstack([res.series["command"][-1:], ramp])
    steps = np.diff(prev, axis=0)
    assert np.all(steps >= np.asarray(res.stop.bounds.lower) - 1e-12)
    assert np.all(steps <= np.asarray(res.stop.bounds.upper) + 1e-12)
    assert res.stop.completed


@pytest.mark.parametrize(
    ("exc", "reason"),
    [
        (RuntimeError("the controller broke"), "error"),
        (KeyboardInterrupt(), "interrupted"),
        (robot_loop.StopSignal(), "terminated"),
        (TimeoutError("stale"), "timeout"),
    ],
)
def test_any_failure_mid_motion_ends_in_a_ramp_to_rest(
    env: SlipEnv, exc: BaseException, reason: str
) -> None:
    spec = TrialSpec("Domino", "TM-1", "trapezoid")
    res = RobotLoop(MujocoBackend(spec, env)).run(Failing(exc, 15), trial_task(spec))
    assert res.stop.reason == reason
    assert res.steps == 15
    assert np.linalg.norm(res.series["command"][-1][:3]) > 0.1  # it was moving fast
    _check_ramp(res)
    assert res.stop.bounds.source == "default"
    # the world itself came to rest: the measured twist after the ramp
    assert np.linalg.norm(res.stop.measured[-1][:3]) < 0.02
    if reason == "error":
        assert "the controller broke" in res.stop.message


def test_sigint_stops_the_run_and_is_deferred_during_the_ramp(env: SlipEnv) -> None:
    """A real SIGINT to this process at step 12: the loop stops safely; a second SIGINT sent
    during the ramp is held until the ramp is done."""
    spec = TrialSpec("Domino", "TM-1", "trapezoid")
    sent_second: list[bool] = []

    class Interrupting(MujocoBackend):
        def send(
            self, twist: np.ndarray, force: float | None, stopping: bool = False
        ) -> np.ndarray:
            executed = super().send(twist, force, stopping)
            if stopping and not sent_second:
                sent_second.append(True)
                os.kill(os.getpid(), signal.SIGINT)
            return executed

    class Signalling(Failing):
        def act(self, history: History) -> Action:
            if history.step == self.at:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.01)  # the handler runs here
            return self.inner.act(history)

    before = signal.getsignal(signal.SIGINT)
    res = RobotLoop(Interrupting(spec, env)).run(
        Signalling(KeyboardInterrupt(), 12), trial_task(spec)
    )
    assert signal.getsignal(signal.SIGINT) is before
    assert res.stop.reason == "interrupted"
    assert res.steps == 12
    assert res.stop.deferred_signals == ["SIGINT"]
    _check_ramp(res)


def test_a_stop_between_a_command_and_its_observation_leaves_whole_steps(env: SlipEnv) -> None:
    spec = TrialSpec("Domino", "TM-1", "trapezoid")

    commands: list[int] = []

    class InterruptedRead(MujocoBackend):
        def send(
            self, twist: np.ndarray, force: float | None, stopping: bool = False
        ) -> np.ndarray:
            if not stopping:
                commands.append(0)
            return super().send(twist, force, stopping)

        def read(self) -> Observation:
            if len(commands) == 10:  # step 10's command went out, its reading never came
                commands.append(0)
                raise KeyboardInterrupt
            return super().read()

    res = RobotLoop(InterruptedRead(spec, env)).run(OpenLoopController(), trial_task(spec))
    assert res.stop.reason == "interrupted"
    lengths = {k: len(v) for k, v in res.series.items() if k in res.JSON_SERIES}
    assert set(lengths.values()) == {res.steps} == {9}, lengths


def test_an_interrupt_during_the_start_preempts_the_backend(env: SlipEnv) -> None:
    spec = TrialSpec("Domino", "TM-1", "trapezoid")
    halted: list[bool] = []

    class MovingToStart(MujocoBackend):
        def start(self, *args: object, **kwargs: object) -> Observation:
            raise KeyboardInterrupt  # Ctrl-C during the move to the start position

        def halt(self) -> None:
            halted.append(True)

    with pytest.raises(KeyboardInterrupt):
        RobotLoop(MovingToStart(spec, env)).run(OpenLoopController(), trial_task(spec))
    assert halted == [True]


def test_an_ignored_sigint_stays_ignored_during_the_stop(env: SlipEnv) -> None:
    spec = TrialSpec("Domino", "TM-1", "trapezoid", **SHORT)  # type: ignore[arg-type]

    class Signalling(MujocoBackend):
        def send(
            self, twist: np.ndarray, force: float | None, stopping: bool = False
        ) -> np.ndarray:
            if stopping:
                os.kill(os.getpid(), signal.SIGINT)  # as under nohup: ignored
            return super().send(twist, force, stopping)

    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        res = RobotLoop(Signalling(spec, env)).run(OpenLoopController(), trial_task(spec))
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
    assert res.stop.reason == "completed"
    assert res.stop.deferred_signals == []


def test_a_step_over_its_budget_is_not_sent(env: SlipEnv) -> None:
    spec = TrialSpec("Domino", "TM-1", "trapezoid", **SHORT)  # type: ignore[arg-type]

    class Slow(Failing):
        def act(self, history: History) -> Action:
            if history.step == self.at:
                time.sleep(0.05)
            return self.inner.act(history)

    cfg = LoopConfig(step_timeout=0.03)
    res = RobotLoop(MujocoBackend(spec, env), cfg).run(
        Slow(KeyboardInterrupt(), 6), trial_task(spec)
    )
    assert res.stop.reason == "timeout"
    assert "budget" in res.stop.message
    assert res.steps == 6  # step 6's late command was dropped
    _check_ramp(res)


def test_a_sink_says_what_it_sent_and_an_older_sink_is_taken_at_its_word(env: SlipEnv) -> None:
    spec = TrialSpec("Domino", "TM-1", "trapezoid", **SHORT)  # type: ignore[arg-type]

    class Older(MujocoBackend):  # written before send returned the twist it sent
        def send(  # type: ignore[override]
            self, twist: np.ndarray, force: float | None, stopping: bool = False
        ) -> None:
            super().send(twist, force, stopping)

    class Broken(MujocoBackend):
        def send(
            self, twist: np.ndarray, force: float | None, stopping: bool = False
        ) -> np.ndarray:
            super().send(twist, force, stopping)
            return np.full(6, np.nan)

    res = RobotLoop(Older(spec, env)).run(OpenLoopController(), trial_task(spec))
    assert res.stop.reason == "completed", res.stop.message
    np.testing.assert_array_equal(res.series["command"], res.series["raw_command"])
    res = RobotLoop(Broken(spec, env)).run(OpenLoopController(), trial_task(spec))
    assert res.stop.reason == "error"
    assert "must return the twist it sent" in res.stop.message
    assert res.steps == 0


def test_the_controllers_bounds_set_the_ramp(env: SlipEnv) -> None:
    spec = TrialSpec("Domino", "TM-1", "trapezoid")
    bounds = StopBounds((-0.01,) * 6, (0.01,) * 6)
    res = RobotLoop(MujocoBackend(spec, env), LoopConfig(stop_bounds=bounds)).run(
        Failing(RuntimeError("x"), 12), trial_task(spec)
    )
    v = float(np.max(np.abs(res.series["command"][-1])))
    assert len(res.stop.ramp) == math.ceil(v / 0.01 - 1e-9)
    _check_ramp(res)


def test_a_gripper_the_backend_lacks_is_refused_before_anything_moves(env: SlipEnv) -> None:
    spec = TrialSpec("Domino", "TM-1", "trapezoid")
    backend = MujocoBackend(spec, env)
    backend.grippers = ("franka",)
    with pytest.raises(ValueError, match=r"needs the 'mhz2' gripper; the mujoco backend drives"):
        RobotLoop(backend).run(make_controller("grip-force"), trial_task(spec))


def test_the_result_is_strict_json(env: SlipEnv, tmp_path: Path) -> None:
    import json

    spec = TrialSpec("Domino", "TM-1", "trapezoid", **SHORT)  # type: ignore[arg-type]
    res = RobotLoop(MujocoBackend(spec, env)).run(OpenLoopController(), trial_task(spec))
    assert res.completed
    path = res.save(tmp_path / "run.json")
    data = json.loads(path.read_text())
    assert data["stop_reason"] == "completed"
    assert data["steps"] == res.steps
    assert len(data["series"]["command"]) == res.steps
    assert data["timing"]["paced"] is False
    assert (
        data["rts"] == res.summary()["rts"] == int(np.sum(np.abs(res.series["rotation_deg"]) > 6))
    )


# ------------------------------------------------------------------ layering
SIM_FREE = ("__init__", "loop", "limits", "timing", "tactile", "franky_backend", "franky_sim")


def test_the_robot_core_never_imports_the_simulation() -> None:
    """Only the MuJoCo backend and the built-in trials may import slipmpc.sim (and eval)."""
    bad = []
    for name in SIM_FREE:
        tree = ast.parse((PACKAGE / f"{name}.py").read_text())
        for node in ast.walk(tree):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                mods = [node.module or ""]
            bad += [f"{name}: {m}" for m in mods if m.startswith(("slipmpc.sim", "slipmpc.eval"))]
    assert not bad


def test_the_real_arm_path_loads_without_mujoco() -> None:
    code = (
        "import sys, slipmpc.robot, slipmpc.robot.tactile, slipmpc.robot.franky_sim, "
        "slipmpc.robot.limits; "
        "loaded = [m for m in ('mujoco', 'slipmpc.sim', 'slipmpc.eval', 'torch') "
        "if m in sys.modules]; assert not loaded, loaded"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
