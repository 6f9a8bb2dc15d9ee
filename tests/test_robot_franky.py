"""The robot loop on a Franka through franky, end to end against franky-sim.

franky-sim (a libfranka-protocol server on MuJoCo) runs as a child process for this module
(:class:`slipmpc.robot.franky_sim.FrankySimServer`: a free loopback address, a start timeout,
SIGINT → SIGTERM → SIGKILL of its process group at the end). franky-control connects to it as
to a real arm (``RealtimeConfig.Ignore``: no real-time kernel here). The server has no tactile
sensor: the frames are a replayed trial. Skipped only when franky-sim or franky-control is not
installed (``pip install 'slipmpc[franky]'``; CI installs both through the Makefile's EXTRAS).

Set ``SLIPMPC_ROBOT_JSON=DIR`` to keep the runs' JSON results (docs/robot.md quotes them).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from slipmpc.control.baselines import OpenLoopController
from slipmpc.control.interface import Action, History
from slipmpc.eval.runner import TrialSpec
from slipmpc.robot import JointLimits, LoopResult, RobotLoop, Task
from slipmpc.robot import franky_sim as fsim
from slipmpc.robot.limits import clip_command
from slipmpc.robot.trials import trial_task

pytestmark = pytest.mark.skipif(
    not fsim.available(), reason="franky-sim / franky-control not installed (slipmpc[franky])"
)

SPEC = TrialSpec("Domino", "TM-1", "trapezoid")


@pytest.fixture(scope="module")
def server() -> Iterator[fsim.FrankySimServer]:
    srv = fsim.FrankySimServer(start_timeout=90.0, stop_timeout=5.0)
    srv.start()
    try:
        yield srv
    finally:
        pid = srv.pid
        srv.stop()
        assert pid is not None
        with pytest.raises(ProcessLookupError):
            os.killpg(pid, 0)  # the server's whole process group is gone


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from slipmpc.data import collect
    from slipmpc.sim.objects import get_object

    out = tmp_path_factory.mktemp("franky") / "replay.h5"
    collect(trials=1, out=out, objects=[get_object("Domino")], seed=1, workers=1, progress=False)
    return out


def _backend(server: fsim.FrankySimServer, recording: Path, **kw: object) -> object:
    from slipmpc.robot.franky_backend import FrankyBackend, FrankyConfig
    from slipmpc.robot.tactile import ReplayTactile

    cfg = FrankyConfig(**{"start_position": SPEC.start, **kw})  # type: ignore[arg-type]
    assert server.host is not None
    return FrankyBackend(server.host, ReplayTactile(recording), cfg)


def _keep(res: LoopResult, name: str) -> None:
    where = os.environ.get("SLIPMPC_ROBOT_JSON")
    if where:
        res.save(Path(where) / f"{name}.json")


def _assert_at_rest(backend: object) -> None:
    """No error reported, no motion running, the arm still. franky-sim's joint 7 chatters
    at ±0.1 rad/s even at rest (its position hold), so joints 1–6 are checked."""
    robot = backend.robot  # type: ignore[attr-defined]
    state = robot.state
    assert not any(state.current_errors.__getstate__())
    assert not any(state.last_motion_errors.__getstate__())
    assert not robot.is_in_control
    assert str(state.robot_mode) == "RobotMode.Idle"
    dq = np.asarray(state.dq)
    assert np.max(np.abs(dq[:6])) < 0.01, dq


def _task() -> Task:
    """The trial, with 10 s more to reach the goal: franky-sim runs slower than the wall clock
    on a loaded machine (robot seconds per wall second ≈ 0.6–0.9 here), so the arm covers
    less of the plan per wall-clock period and the pull back to the path takes longer."""
    task = trial_task(SPEC)
    return replace(task, max_steps=task.steps + 200)


def test_a_built_in_trial_runs_at_20_hz_without_reflex_or_limit_errors(
    server: fsim.FrankySimServer, recording: Path
) -> None:
    backend = _backend(server, recording)
    task = _task()
    try:
        res = RobotLoop(backend).run(OpenLoopController(), task)  # type: ignore[arg-type]
        _assert_at_rest(backend)
        described = backend.describe()  # type: ignore[attr-defined]
    finally:
        backend.close()  # type: ignore[attr-defined]
    _keep(res, "franky_sim_tm1_open_loop")
    assert res.stop.reason == "completed", res.stop.message
    assert res.stop.completed
    assert res.steps >= len(task.reference)  # the whole plan, then at rest at the goal
    assert not res.series["clipped"].any()
    assert not res.series["saturated"].any()
    # the hand went from the start to the goal of the plan
    np.testing.assert_allclose(res.series["hand_pos"][0], SPEC.start, atol=0.01)
    assert np.linalg.norm(res.series["hand_pos"][-1] - np.asarray(SPEC.goal)) < 0.01
    t = res.timing
    assert t.paced
    assert t.overruns == 0
    # The loop keeps its 50 ms period (a pacing fault shows as tens of ms). The 5 ms jitter
    # target is a measured figure of an idle machine (docs/robot.md), not a test's bound: on a
    # loaded CI machine the command jitter's p99 has reached 6 ms with the pacer intact.
    half_period = 25.0
    assert t.jitter["p99"] <= half_period, t.line()
    assert t.command_jitter["p99"] <= half_period, t.line()
    assert t.send["p99"] < half_period, t.line()
    # each changed command reached the robot's motion generator, and soon
    assert t.latency["n"] > 0.5 * res.steps, t.line()
    assert t.latency["p99"] < 20.0, t.line()
    assert min(described["joint_clearance_rad"]) > 0.0
    assert 0.3 < described["robot_realtime_factor"] <= 1.05
    # the arm followed the commands (measured at the end of each period)
    err = np.linalg.norm(res.series["measured"][:, :3] - res.series["command"][:, :3], axis=1)
    assert float(np.median(err)) < 0.02
    assert float(np.max(np.linalg.norm(res.series["measured"][:, :3], axis=1))) > 0.35


def test_a_command_beyond_a_joint_limit_is_refused_and_the_arm_stops(
    server: fsim.FrankySimServer, recording: Path
) -> None:
    """Joint 1 turns by about 1 rad in TM-1; with its range narrowed (in software) to 0.25 rad
    past the start the backend refuses the command that would carry it out, and the loop
    brings the arm to rest within the controller's bounds."""
    limits = JointLimits(position_max=(0.25, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973))
    backend = _backend(server, recording, joint_limits=limits)
    try:
        res = RobotLoop(backend).run(OpenLoopController(), _task())  # type: ignore[arg-type]
        _assert_at_rest(backend)
        q1 = float(backend.robot.state.q[0])  # type: ignore[attr-defined]
    finally:
        backend.close()  # type: ignore[attr-defined]
    _keep(res, "franky_sim_joint_limit")
    assert res.stop.reason == "limit"
    assert "joint 1" in res.stop.message
    assert "would leave its range" in res.stop.message
    assert res.stop.completed
    assert np.array_equal(res.stop.ramp[-1], np.zeros(6))
    assert q1 < 0.25


def test_a_command_beyond_a_joint_speed_limit_is_slowed_and_the_trial_completes(
    server: fsim.FrankySimServer, recording: Path
) -> None:
    """With joint 1's speed limit narrowed (in software) below what TM-1 asks of it, the
    backend slows the commands along their own direction instead of refusing them: the
    trial reaches the goal and the slowed steps are flagged (the Cartesian speed limits are
    far from this motion, so every flagged step is a joint's)."""
    speed = (0.4, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
    limits = JointLimits(speed=speed)
    backend = _backend(server, recording, joint_limits=limits)
    task = _task()
    try:
        res = RobotLoop(backend).run(OpenLoopController(), task)  # type: ignore[arg-type]
        _assert_at_rest(backend)
    finally:
        backend.close()  # type: ignore[attr-defined]
    _keep(res, "franky_sim_joint_speed")
    assert res.stop.reason == "completed", res.stop.message
    slowed = res.series["saturated"]
    assert slowed.any()
    # Each sent twist is the loop's clip of the controller's (from the last twist sent), and
    # where flagged that clip slowed along its own direction.
    sent, raw = res.series["command"], res.series["raw_command"]
    limits_cartesian = backend.limits  # type: ignore[attr-defined]
    last, accel = np.zeros(6), np.zeros(6)
    for t in range(res.steps):
        clipped = clip_command(raw[t], last, accel, task.dt, limits_cartesian).twist
        if slowed[t]:
            scale = float(np.linalg.norm(sent[t]) / np.linalg.norm(clipped))
            assert 0.0 < scale < 1.0
            np.testing.assert_allclose(sent[t], scale * clipped, atol=1e-9)
        else:
            np.testing.assert_array_equal(sent[t], clipped)
        accel, last = (sent[t] - last) / task.dt, sent[t]
    assert np.linalg.norm(res.series["hand_pos"][-1] - np.asarray(SPEC.goal)) < 0.01


def test_ctrl_c_mid_motion_decelerates_within_the_bounds(
    server: fsim.FrankySimServer, recording: Path
) -> None:
    class CtrlC(OpenLoopController):
        def act(self, history: History) -> Action:
            if history.step == 20:  # at cruise, 0.4 m/s
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.005)
            return super().act(history)

    backend = _backend(server, recording)
    try:
        res = RobotLoop(backend).run(CtrlC(), _task())  # type: ignore[arg-type]
        _assert_at_rest(backend)
    finally:
        backend.close()  # type: ignore[attr-defined]
    _keep(res, "franky_sim_ctrl_c")
    assert res.stop.reason == "interrupted"
    assert res.steps == 20
    ramp = np.vstack([res.series["command"][-1:], res.stop.ramp])
    steps = np.diff(ramp, axis=0)
    assert np.all(np.abs(steps[:, :3]) <= 0.05 + 1e-12)  # the default bounds, per step
    assert len(res.stop.ramp) >= 7  # 0.4 m/s at 0.05 m/s a step
    assert np.array_equal(res.stop.ramp[-1], np.zeros(6))
    assert res.stop.completed


def test_a_stalled_loop_is_caught_by_the_arms_dead_man(
    server: fsim.FrankySimServer, recording: Path
) -> None:
    """The controller hangs for 1.5 s at cruise (0.4 m/s): no command comes, and franky's own
    thread decelerates the arm to rest (each motion ends in a deceleration to zero); the loop,
    allowed 3 s a step here, then goes on."""
    from slipmpc.robot import LoopConfig

    class Hang(OpenLoopController):
        def act(self, history: History) -> Action:
            if history.step == 20:
                time.sleep(1.5)
            return super().act(history)

    backend = _backend(server, recording)
    try:
        res = RobotLoop(backend, LoopConfig(step_timeout=3.0)).run(Hang(), _task())  # type: ignore[arg-type]
        _assert_at_rest(backend)
    finally:
        backend.close()  # type: ignore[attr-defined]
    speed = np.linalg.norm(res.series["measured"][:, :3], axis=1)
    assert speed[19] > 0.3  # observed at the start of step 20, before the hang: cruising
    assert speed[20] < 0.05  # observed after it (the next command just sent): at rest
    assert res.timing.overruns >= 1
    assert res.stop.reason == "completed", res.stop.message


def test_connection_errors_and_a_taken_address_are_clear(server: fsim.FrankySimServer) -> None:
    from slipmpc.robot.franky_backend import FrankyBackend, FrankyError
    from slipmpc.robot.tactile import ReplayTactile

    free = fsim.free_loopback(first=200)
    backend = FrankyBackend.__new__(FrankyBackend)
    FrankyBackend.__init__(backend, free, ReplayTactile.__new__(ReplayTactile))
    with pytest.raises(FrankyError, match=f"cannot connect to a Franka at '{free}'"):
        backend.connect()
    second = fsim.FrankySimServer(host=server.host, start_timeout=60.0)
    with pytest.raises(fsim.FrankySimError, match="exited with status"):
        second.start()
    assert second.proc is None


def _running(pid: int) -> bool:
    """The process exists and is not a zombie (a container's init may not reap it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_a_server_dies_with_an_owner_that_is_killed_before_it_can_stop_it() -> None:
    import subprocess
    import sys

    owner = subprocess.run(
        [
            sys.executable,
            "-c",
            "import os, signal\n"
            "from slipmpc.robot.franky_sim import FrankySimServer\n"
            "s = FrankySimServer(start_timeout=90.0)\n"
            "s.start()\n"
            "print(s.pid, flush=True)\n"
            "os.kill(os.getpid(), signal.SIGKILL)\n",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert owner.returncode == -signal.SIGKILL, owner.stderr
    pid = int(owner.stdout.split()[0])
    end = time.monotonic() + 10.0
    while _running(pid) and time.monotonic() < end:
        time.sleep(0.1)
    assert not _running(pid), f"franky-sim {pid} outlived its killed owner"


def test_an_arm_that_does_not_answer_is_a_run_time_error_not_a_bad_argument(
    recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from slipmpc.cli import main

    free = fsim.free_loopback(first=210)
    argv = ["robot", "--backend", "franky", "--host", free, "--tactile-replay", str(recording)]
    assert main([*argv, "--controller", "open-loop"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"slipmpc robot: error: cannot connect to a Franka at '{free}'")
    assert "nothing answers on port 1337" in err[-1]


def test_a_start_position_the_move_does_not_reach_is_refused_before_the_trial(
    server: fsim.FrankySimServer, recording: Path
) -> None:
    from slipmpc.robot import LoopConfig
    from slipmpc.robot.franky_backend import FrankyError

    backend = _backend(server, recording, start_position=(0.0, 0.0, 0.9))  # above the base
    loop = RobotLoop(backend, LoopConfig(handle_signals=False))  # type: ignore[arg-type]
    try:
        with pytest.raises(FrankyError, match=r"the arm stopped [\d.]+ mm from the start position"):
            loop.run(OpenLoopController(), _task())
    finally:
        backend.close()  # type: ignore[attr-defined]
