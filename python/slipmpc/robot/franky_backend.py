"""A Franka (Panda) through franky as a robot-loop backend: Cartesian velocity, 20 Hz.

``pip install 'slipmpc[franky]'`` brings ``franky-control`` (``import franky``, libfranka
inside) and ``franky-sim`` (a libfranka-protocol server on MuJoCo, for testing without the
arm; :mod:`slipmpc.robot.franky_sim`).

Each control period :meth:`FrankyBackend.send` hands franky one asynchronous
``CartesianVelocityWaypointMotion`` of two waypoints, which replaces the running one:

1. the commanded twist, reached over at least one period (``minimum_time``: the command
   semantics of the simulated world, where the twist ramps to its value over the period) and
   held for ``hold`` periods;
2. zero, reached over the time the controller's acceleration bounds need
   (:func:`~slipmpc.robot.limits.stop_time`).

So the arm is never left moving on its own: if the next command does not come (the loop
stalled, the process hangs), franky's own 1 kHz thread decelerates the arm to rest within the
controller's bounds. If the process dies, libfranka's connection drops and the arm stops by
its own reflex (``communication_constraints_violation``).

Limits: the loop clips every command into the Cartesian limits times franky's relative
dynamics factor (:class:`~slipmpc.robot.limits.CartesianLimits`); ``send`` slows a twist the
joints could not follow along its own direction, to 95 % of the joint speed limits in the
postures of this period, the hold and the deceleration to rest
(:func:`~slipmpc.robot.limits.joint_speed_scale`, from the
arm's kinematic model, as the MuJoCo backend slows it in the simulated world), and refuses
(:class:`~slipmpc.robot.limits.LimitError`) a twist whose least-norm joint velocities,
followed from the measured posture through the period, the hold and the dead man's
deceleration to rest, would still break a joint speed limit or carry a joint out of its range
(:func:`~slipmpc.robot.limits.check_joint_path`; that path also bounds a refusal's safe stop).
The built-in TM-1 passes 0.05 rad from joint 4's limit (docs/robot.md).
franky itself keeps each motion within the robot's velocity, acceleration and jerk limits
(Ruckig).

Observations: the tactile frames from a :class:`~slipmpc.robot.tactile.TactileSource`; the
measured twist is franky's Kalman estimate of the end effector's twist (``O_dP_EE_est``,
default; ``J(q)·q̇`` before the first motion, when franky has none) or ``J(q)·q̇`` from the
measured joint velocities (``twist="jacobian"``); the hand pose
is ``O_T_EE``. Nothing on the arm measures the object's in-hand rotation: ``rotation_deg`` is
NaN.

The Franka Hand holds the force of the grasp made before the run; it takes no force commands
in real time, so controllers that need them (``grip-force``) are refused unless a
:class:`ForceGripper` is given.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from slipmpc.contract import Observation

from .limits import (
    CartesianLimits,
    JointLimits,
    LimitError,
    check_joint_path,
    joint_speed_scale,
    stop_ramp,
    stop_time,
)
from .loop import StopBounds, Task
from .tactile import TactileSource

TWIST_ESTIMATES: tuple[str, ...] = ("kalman", "jacobian")
COMMAND_PORT = 1337
"""libfranka's command port on the arm (franky-sim's too)."""
CONNECT_TIMEOUT = 3.0
"""s to wait for the arm to answer on :data:`COMMAND_PORT` before connecting."""
START_TOLERANCE = 0.005
"""m: how far from the start position the move there may end (else :class:`FrankyError`)."""


class FrankyError(OSError):
    """The arm or its connection failed (franky's error, with what the loop was doing)."""


@runtime_checkable
class ForceGripper(Protocol):
    """A gripper whose force can be commanded in real time (e.g. a pneumatic MHZ2 through a
    pressure regulator): what a driver implements to run the ``grip-force`` controller."""

    def set_force(self, newtons: float) -> None:
        """Command the grip force, N per finger (returns at once)."""
        ...

    def force(self) -> float:
        """The applied force, N per finger (the last measured or commanded)."""
        ...


def _franky() -> Any:
    try:
        import franky
    except ImportError as exc:
        raise FrankyError(
            "the franky backend needs franky-control (`import franky`): "
            "pip install 'slipmpc[franky]'"
        ) from exc
    return franky


def rotation_to_quat(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix [3, 3] (w ≥ 0)."""
    m = np.asarray(r, dtype=np.float64)
    tr = float(np.trace(m))
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array(
            [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        )
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1e-300, 1.0 + m[i, i] - m[j, j] - m[k, k]))
        q = np.empty(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q /= np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return q


@dataclass(frozen=True)
class FrankyConfig:
    """Settings of the franky backend.

    Attributes:
        dynamics_factor: franky's relative dynamics factor (0, 1]: scales the robot's velocity,
            acceleration and jerk limits, and with them the Cartesian limits commands are
            clipped into.
        hold: periods a command is held after it is reached before the arm decelerates on its
            own (the dead man's time, ≥ 0).
        twist: ``kalman`` (franky's estimate) or ``jacobian`` (``J(q)·q̇``).
        start_position: m, [3] TCP position to move to before the task (None: start where the
            arm is); the orientation is kept.
        start_dynamics: relative dynamics factor of that move.
        ignore_realtime: connect without a real-time kernel (``RealtimeConfig.Ignore``: for
            franky-sim and a development PC; a real arm wants a PREEMPT_RT kernel and False).
        joint_limits: the joint limits commands are checked against.
        measure_latency: time each command until the robot's commanded twist starts to change
            (a thread polls the state for up to 20 ms after each send).
        settle_timeout: s to wait for the arm to come to rest after the last command.
    """

    dynamics_factor: float = 0.5
    hold: float = 1.5
    twist: str = "kalman"
    start_position: tuple[float, float, float] | None = None
    start_dynamics: float = 0.1
    ignore_realtime: bool = True
    joint_limits: JointLimits = field(default_factory=JointLimits)
    measure_latency: bool = True
    settle_timeout: float = 5.0

    def __post_init__(self) -> None:
        for name in ("dynamics_factor", "start_dynamics"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0.0 < v <= 1.0):
                raise ValueError(f"FrankyConfig.{name} must be in (0, 1], got {v!r}")
        if not (isinstance(self.hold, int | float) and 0.0 <= self.hold <= 10.0):
            raise ValueError(f"FrankyConfig.hold must be 0..10 periods, got {self.hold!r}")
        if self.twist not in TWIST_ESTIMATES:
            raise ValueError(
                f"FrankyConfig.twist must be one of {list(TWIST_ESTIMATES)}, got {self.twist!r}"
            )
        if self.start_position is not None:
            p = np.asarray(self.start_position, dtype=np.float64)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise ValueError(
                    f"FrankyConfig.start_position must be a finite [x, y, z] in m, got "
                    f"{self.start_position!r}"
                )


class _LatencyProbe:
    """Times commands: from ``send`` until the robot's commanded twist (``O_dP_EE_c``) starts
    to move towards the new target. A daemon thread polls the state for up to ``window`` s
    after each send whose target differs from the running command."""

    def __init__(self, robot: Any, window: float = 0.02, poll: float = 0.0002) -> None:
        self.robot = robot
        self.window = window
        self.poll = poll
        self.samples: list[float] = []
        self._job: tuple[float, NDArray[np.float64]] | None = None
        self._event = threading.Event()
        self._lock = threading.Lock()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="franky-latency", daemon=True)
        self._thread.start()

    def _commanded(self) -> NDArray[np.float64]:
        c = self.robot.state.O_dP_EE_c
        return np.concatenate((np.asarray(c.linear), np.asarray(c.angular)))

    def sent(self, t_send: float, target: NDArray[np.float64]) -> None:
        """A command ``target`` [6] was sent at ``t_send`` (perf_counter)."""
        try:
            before = self._commanded()
        except Exception:
            return
        if float(np.max(np.abs(target - before))) < 1e-6:
            return  # the same twist again: nothing will change
        with self._lock:
            self._job = (t_send, before)
        self._event.set()

    def _run(self) -> None:
        while not self._stop:
            self._event.wait(0.5)
            self._event.clear()
            with self._lock:
                job, self._job = self._job, None
            if job is None:
                continue
            t_send, before = job
            while not self._stop:
                now = time.perf_counter()
                if now - t_send > self.window:
                    break
                try:
                    c = self._commanded()
                except Exception:
                    break
                if float(np.max(np.abs(c - before))) > 1e-9:
                    self.samples.append(time.perf_counter() - t_send)
                    break
                with self._lock:
                    if self._job is not None:  # a newer command: time that one
                        break
                time.sleep(self.poll)

    def close(self) -> None:
        self._stop = True
        self._event.set()
        self._thread.join(timeout=1.0)


class FrankyBackend:
    """A Franka through franky behind the :class:`~slipmpc.robot.loop.Backend` protocol.

    Args:
        host: the robot's (or franky-sim's) FCI address.
        tactile: where the tactile frames come from.
        config: see :class:`FrankyConfig`.
        force_gripper: a force-commandable gripper (None: the Franka Hand's constant force).
        grip_force: N per finger the Franka Hand holds (reported in the observations).
    """

    name = "franky"
    paced = True

    def __init__(
        self,
        host: str,
        tactile: TactileSource,
        config: FrankyConfig | None = None,
        force_gripper: ForceGripper | None = None,
    ) -> None:
        self.host = host
        self.tactile = tactile
        self.config = config or FrankyConfig()
        self.force_gripper = force_gripper
        self.grippers: tuple[str, ...] = ("franka", "mhz2") if force_gripper else ("franka",)
        self.limits = CartesianLimits().scaled(self.config.dynamics_factor)
        self._franky = _franky()
        self.robot: Any = None
        self._probe: _LatencyProbe | None = None
        self._task: Task | None = None
        self._bounds: StopBounds | None = None
        self._grip_force = 0.0
        self._step = 0
        self._t0 = 0.0
        self._sent = np.zeros(6)
        self.q_min = np.full(7, np.inf)
        self.q_max = np.full(7, -np.inf)
        """[7] rad, the joint range the run used (from the observations)."""
        self.server_time: tuple[float, float] = (math.nan, math.nan)
        """(robot clock s, wall clock s) at the start; with :meth:`realtime_factor`."""

    # ------------------------------------------------------------------ life cycle
    def connect(self) -> None:
        """Connect to the arm and clear any earlier error (idempotent)."""
        if self.robot is not None:
            return
        fr = self._franky
        rt = fr.RealtimeConfig.Ignore if self.config.ignore_realtime else fr.RealtimeConfig.Enforce
        # libfranka's own connect to an address where nothing answers waits ~60 s in C++,
        # deaf to Ctrl-C: ask first, briefly.
        try:
            with socket.create_connection((self.host, COMMAND_PORT), timeout=CONNECT_TIMEOUT):
                pass
        except OSError as exc:
            raise FrankyError(
                f"cannot connect to a Franka at {self.host!r}: nothing answers on port "
                f"{COMMAND_PORT} within {CONNECT_TIMEOUT:.0f} s ({exc.strerror or exc}); is the "
                "arm's FCI, or franky-sim, running at that address?"
            ) from None
        try:
            self.robot = fr.Robot(
                self.host,
                relative_dynamics_factor=self.config.dynamics_factor,
                realtime_config=rt,
            )
            self.robot.recover_from_errors()
        except Exception as exc:
            self.robot = None
            hint = (
                "run on a real-time (PREEMPT_RT) kernel, or with ignore_realtime"
                if "realtime" in str(exc)
                else "is the arm's FCI, or franky-sim, running at that address?"
            )
            raise FrankyError(
                f"cannot connect to a Franka at {self.host!r}: {exc} ({hint})"
            ) from exc

    def start(self, task: Task, gripper: str, grip_force: float, bounds: StopBounds) -> Observation:
        """Connect, move to the start position if one is set, open the tactile stream and
        return the first observation."""
        if gripper not in self.grippers:
            raise ValueError(f"the franky backend drives {list(self.grippers)}, not {gripper!r}")
        self.connect()
        self._task, self._bounds, self._grip_force = task, bounds, grip_force
        if self.force_gripper is not None and gripper == "mhz2":
            self.force_gripper.set_force(grip_force)
        if self.config.start_position is not None:
            self._move_to(np.asarray(self.config.start_position, dtype=np.float64))
        self.tactile.start()
        if self.config.measure_latency and self._probe is None:
            self._probe = _LatencyProbe(self.robot)
        self._step = 0
        self._sent = np.zeros(6)
        self.q_min = np.full(7, np.inf)
        self.q_max = np.full(7, -np.inf)
        self._t0 = time.monotonic()
        self.server_time = (self._robot_time(), time.perf_counter())
        return self._observe()

    def _move_to(self, position: NDArray[np.float64]) -> None:
        fr = self._franky
        pose = self.robot.current_pose.end_effector_pose
        target = fr.Affine(position, np.asarray(pose.quaternion))
        motion = fr.CartesianMotion(
            target, fr.ReferenceType.Absolute, relative_dynamics_factor=self.config.start_dynamics
        )
        where = np.round(position, 3).tolist()
        try:
            self.robot.move(motion)
            reached = np.asarray(self.robot.current_pose.end_effector_pose.translation)
        except Exception as exc:
            raise FrankyError(f"the move to the start position {where} m failed: {exc}") from exc
        # A move can end without an error short of its target (a singular pose on the way):
        # the task must not begin from somewhere else.
        off = float(np.linalg.norm(reached - position))
        if off > START_TOLERANCE:
            raise FrankyError(
                f"the arm stopped {off * 1e3:.1f} mm from the start position {where} m, at "
                f"{np.round(reached, 3).tolist()} (at most {START_TOLERANCE * 1e3:.0f} mm is "
                "allowed); give a start the arm can reach on a straight line from its pose"
            )

    def close(self) -> None:
        """Stop the latency thread, close the tactile stream, drop the connection."""
        if self._probe is not None:
            self._probe.close()
            self._probe = None
        try:
            self.tactile.close()
        finally:
            self.robot = None

    # ------------------------------------------------------------------ observing
    def _robot_time(self) -> float:
        return float(self.robot.state.time.to_sec())

    def realtime_factor(self) -> float:
        """Robot seconds per wall second since the start (1 on a real arm; franky-sim runs
        slower on a loaded machine)."""
        r0, w0 = self.server_time
        return (self._robot_time() - r0) / (time.perf_counter() - w0)

    def _observe(self) -> Observation:
        assert self._task is not None
        fr = self._franky
        try:
            self.robot.poll_motion()  # raises what went wrong during the running motion
            s = self.robot.state
        except Exception as exc:
            raise FrankyError(f"the arm reported an error at step {self._step}: {exc}") from exc
        errors = s.current_errors
        if any(errors.__getstate__()):
            raise FrankyError(f"the arm reports errors at step {self._step}: {errors}")
        est = s.O_dP_EE_est if self.config.twist == "kalman" else None
        if est is not None:
            twist = np.concatenate((np.asarray(est.linear), np.asarray(est.angular)))
        else:  # J(q)·q̇; also while franky has no estimate (before its first motion)
            jac = np.asarray(self.robot.model.zero_jacobian(fr.Frame.EndEffector, s))
            twist = jac @ np.asarray(s.dq, dtype=np.float64)
        q = np.asarray(s.q, dtype=np.float64)
        self.q_min = np.minimum(self.q_min, q)
        self.q_max = np.maximum(self.q_max, q)
        m = np.asarray(s.O_T_EE.matrix, dtype=np.float64)
        frames = self.tactile.read().frames
        force = self._grip_force
        if self.force_gripper is not None:
            force = float(self.force_gripper.force())
        return Observation(
            tactile=frames,
            twist=np.asarray(twist, dtype=np.float64),
            hand_pos=m[:3, 3].copy(),
            hand_quat=rotation_to_quat(m[:3, :3]),
            rotation_deg=math.nan,
            slip=False,
            time=time.monotonic() - self._t0,
            step=self._step,
            done=self._step >= self._task.steps,
            dropped=False,
            grip_force=force,
        )

    def read(self) -> Observation:
        """The newest observation; counts a control step."""
        self._step += 1
        return self._observe()

    # ------------------------------------------------------------------ commanding
    def _motion(self, twist: NDArray[np.float64], hold: float) -> Any:
        fr = self._franky
        assert self._task is not None
        assert self._bounds is not None
        dt = self._task.dt
        ms = round(dt * 1e3)
        stop_ms = max(ms, round(stop_time(twist, self._bounds.lower, self._bounds.upper, dt) * 1e3))
        target = fr.CartesianVelocityWaypoint(
            fr.Twist(twist[:3], twist[3:]),
            minimum_time=fr.Duration(ms),
            hold_target_duration=fr.Duration(round(hold * dt * 1e3)),
        )
        rest = fr.CartesianVelocityWaypoint(
            fr.Twist(np.zeros(3), np.zeros(3)), minimum_time=fr.Duration(stop_ms)
        )
        return fr.CartesianVelocityWaypointMotion([target, rest])

    def _jacobian(self, state: Any) -> Any:
        """``q`` [7] → the end effector's zero Jacobian [6, 7] from the arm's kinematic model,
        with the end effector as configured in the robot ``state``."""
        fr = self._franky
        s = state
        model, frame = self.robot.model, fr.Frame.EndEffector
        f_t_ee, ee_t_k = s.F_T_EE, s.EE_T_K

        def jacobian(q: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.asarray(model.zero_jacobian(frame, q, f_t_ee, ee_t_k), dtype=np.float64)

        return jacobian

    def _path(self, twist: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """What the arm follows if no other command comes: ``twist`` through this period and
        the hold, then the dead man's deceleration to rest."""
        assert self._bounds is not None
        hold = math.ceil(self.config.hold)
        return [twist] * (1 + hold) + stop_ramp(twist, self._bounds.lower, self._bounds.upper)

    def slow(self, twist: NDArray[np.float64], state: Any = None) -> NDArray[np.float64]:
        """``twist`` [6] slowed along its own direction so that the joints follow its path
        (:meth:`check`'s) within their speed limits (``joint_limits.margin`` of them) from the
        posture of the robot ``state`` (default: the current one;
        :func:`~slipmpc.robot.limits.joint_speed_scale`); the twist itself where they do.

        Raises:
            LimitError: no slowing fits (the arm at a singularity).
        """
        assert self._task is not None
        s = self.robot.state if state is None else state
        scale = joint_speed_scale(
            np.asarray(s.q, dtype=np.float64),
            lambda k: self._path(k * twist),
            self._task.dt,
            self._jacobian(s),
            self.config.joint_limits,
        )
        return twist * scale if scale < 1.0 else twist

    def check(self, twist: NDArray[np.float64], state: Any = None) -> None:
        """Refuse ``twist`` if the arm, from the posture of the robot ``state`` (default: the
        current one), could only follow it by breaking a joint limit: the posture is followed
        through this period, the hold and the dead man's deceleration to rest
        (:func:`~slipmpc.robot.limits.check_joint_path` with the arm's own kinematic model),
        which also bounds a refusal's safe stop (one period at this twist, then the ramp).

        Raises:
            LimitError: naming the joint, when and what is allowed.
        """
        assert self._task is not None
        s = self.robot.state if state is None else state
        q = np.asarray(s.q, dtype=np.float64)
        path = self._path(twist)
        check_joint_path(q, path, self._task.dt, self._jacobian(s), self.config.joint_limits)

    def send(
        self, twist: NDArray[np.float64], force: float | None, stopping: bool = False
    ) -> NDArray[np.float64]:
        """Send ``twist`` [6] as this period's motion, slowed where the joints could not follow
        it (:meth:`slow`; a stop ramp is sent as it is); returns the twist sent. franky's own
        call is asynchronous (~0.1 ms); the joint check takes ~2 ms, ~8 ms when it slows
        (franky-sim).

        Raises:
            LimitError: a joint limit (not for a stop ramp, which only slows a motion the arm
                was already following).
            FrankyError: franky refused or failed the motion.
        """
        if self.robot is None:
            raise FrankyError("FrankyBackend.send() before start()")
        tw = np.asarray(twist, dtype=np.float64)
        if not stopping:
            state = self.robot.state  # one posture for all: the arm moves on meanwhile
            try:
                self.check(tw, state)  # most commands fit: one walk along the path
            except LimitError:
                slowed = self.slow(tw, state)
                if slowed is tw:  # not a speed the joints lack (a range): refused as it is
                    raise
                self.check(slowed, state)
                tw = slowed
        if force is not None:
            if self.force_gripper is None:
                raise LimitError(
                    f"a grip force command ({force} N) to the Franka Hand, which holds a constant "
                    "force; give the backend a ForceGripper"
                )
            self.force_gripper.set_force(force)
        hold = 0.0 if (stopping and not np.any(tw)) else self.config.hold
        motion = self._motion(tw, hold)
        t = time.perf_counter()
        try:
            self.robot.move(motion, asynchronous=True)
        except Exception as exc:
            raise FrankyError(
                f"franky refused the motion {np.round(tw, 4).tolist()}: {exc}"
            ) from exc
        if self._probe is not None:
            self._probe.sent(t, tw)
        self._sent = tw
        return tw

    def latencies(self) -> list[float]:
        """Command latencies measured so far, s."""
        return list(self._probe.samples) if self._probe is not None else []

    def finish(self) -> None:
        """Wait until the last motion has ended (the arm at rest)."""
        if self.robot is None:
            return
        try:
            done = self.robot.join_motion(timeout=self.config.settle_timeout)
        except Exception as exc:
            raise FrankyError(f"the last motion ended in an error: {exc}") from exc
        if not done:
            raise FrankyError(
                f"the arm was still moving {self.config.settle_timeout} s after the last command"
            )

    def joint_clearance(self) -> NDArray[np.float64]:
        """[7] rad, how close each joint came to either end of its range in the run."""
        lim = self.config.joint_limits
        lo = self.q_min - np.asarray(lim.position_min)
        hi = np.asarray(lim.position_max) - self.q_max
        out: NDArray[np.float64] = np.minimum(lo, hi)
        return out

    def halt(self) -> None:
        """franky's ``stop()``: preempt the motion (the arm's own controller stops it)."""
        if self.robot is not None:
            self.robot.stop()

    def describe(self) -> dict[str, Any]:
        """Host, settings, versions and the server's speed."""
        import importlib.metadata as md

        def version(name: str) -> str | None:
            try:
                return md.version(name)
            except md.PackageNotFoundError:
                return None

        rtf = math.nan
        if self.robot is not None and math.isfinite(self.server_time[0]):
            try:
                rtf = self.realtime_factor()
            except Exception:
                rtf = math.nan
        c = self.config
        return {
            "name": self.name,
            "host": self.host,
            "dynamics_factor": c.dynamics_factor,
            "hold_periods": c.hold,
            "twist_estimate": c.twist,
            "start_position": None if c.start_position is None else list(c.start_position),
            "ignore_realtime": c.ignore_realtime,
            "franky_control": version("franky-control"),
            "franky_sim": version("franky-sim"),
            "robot_realtime_factor": rtf,
            "joint_range_used": {"min": self.q_min.tolist(), "max": self.q_max.tolist()},
            "joint_clearance_rad": self.joint_clearance().tolist(),
            "tactile": self.tactile.describe(),
            "grippers": list(self.grippers),
        }


__all__ = [
    "START_TOLERANCE",
    "TWIST_ESTIMATES",
    "ForceGripper",
    "FrankyBackend",
    "FrankyConfig",
    "FrankyError",
]
