"""The robot loop: one 20 Hz loop from a source to a controller to a sink, and a safe stop.

A :class:`Backend` is where the loop's observations come from (its *source*: tactile frames,
the measured twist and the hand's pose) and where its commands go (its *sink*: the twist, and
the grip force where the gripper takes one). Backends: the MuJoCo world
(:class:`~slipmpc.robot.mujoco_backend.MujocoBackend`), a Franka through franky
(:class:`~slipmpc.robot.franky_backend.FrankyBackend`, with tactile frames from a
:class:`~slipmpc.robot.tactile.TactileSource`).

:meth:`RobotLoop.run` drives any :class:`~slipmpc.control.interface.Controller` (open loop,
grip force, reactive or proactive trajectory modulation) exactly as the simulation's runner
(:func:`slipmpc.eval.runner.run_trial`) does: it asks for the starting grip force, starts the
backend, resets the controller with a :class:`~slipmpc.control.interface.TrialInfo`, then each
step calls ``act`` on the :class:`~slipmpc.control.interface.History`, clips the twist into the
Cartesian limits (:func:`~slipmpc.robot.limits.clip_command`) and sends it. The trial ends as
the runner's does: when the backend says it is over (``Observation.done``), or when the plan
(with its hold) has been executed and the hand rests at the goal.

Timing. A paced backend (a real arm) runs on the wall clock: each step wakes at its deadline
(:class:`~slipmpc.robot.timing.Pacer`), reads the newest observation, decides and sends. A
lock-step backend (the simulation) advances the world on each ``send``, so the loop runs as
fast as the world allows, as the runner does. :class:`~slipmpc.robot.timing.TimingStats`
reports period jitter, overruns, controller, send and step times, and the sink's command
latency where it measures one.

Safe stop. Whatever ends the run — the trial's end, an error of the controller, source or
sink, a refused command (:class:`~slipmpc.robot.limits.LimitError`), a step over its time
budget or a stale source (``timeout``), Ctrl-C (SIGINT) or SIGTERM — the loop brings the
commanded twist to rest over as many control steps as the controller's acceleration bounds
need (:func:`~slipmpc.robot.limits.stop_ramp`: every component changes by at most the
controller's per-step bound), then lets the sink settle (``finish``). SIGINT and SIGTERM are
deferred while it does so. If the ramp itself fails (the sink is gone), the backend's ``halt``
is the last resort. :meth:`RobotLoop.run` returns a :class:`LoopResult` in every case; its
``stop.reason`` says why the run ended (``completed``, ``done``, ``error``, ``limit``,
``timeout``, ``interrupted``, ``terminated``).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from slipmpc.contract import SLIP_THRESHOLD_DEG, Observation
from slipmpc.control.baselines import SlipDetector
from slipmpc.control.interface import Controller, History, TrialInfo
from slipmpc.control.reference import motion_steps
from slipmpc.result_files import write_json
from slipmpc.values import is_integer, is_real

from .limits import CartesianLimits, LimitError, acceleration_bounds, clip_command, stop_ramp
from .timing import Pacer, TimingStats

FINISH_TIME_MIN = 2.0
"""s, the least time a task may run beyond its plan for the hand to reach the goal (the
runner's :data:`slipmpc.eval.runner.FINISH_TIME_MIN`; a test checks they agree)."""

STOP_REASONS: tuple[str, ...] = (
    "completed",
    "done",
    "error",
    "limit",
    "timeout",
    "interrupted",
    "terminated",
)


class LoopTimeoutError(TimeoutError):
    """A step took longer than its budget, or a source's data went stale."""


class StopSignal(KeyboardInterrupt):
    """SIGTERM during a run: raised where the loop is, so that it stops safely as on Ctrl-C."""


#: The control periods a :class:`Task` takes, s.
MIN_TASK_DT, MAX_TASK_DT = 1e-3, 1.0


@dataclass(frozen=True)
class Task:
    """What the arm is to do: a reference twist trajectory and the grasp it carries.

    Attributes:
        reference: [T, 6] planned twists (m/s, rad/s, base frame); row ``k`` is the twist to
            reach at the end of control period ``k``.
        dt: control period, s.
        max_steps: control steps after which the task is over; None: the plan plus the time to
            reach the goal, as the runner allows (``T + max(FINISH_TIME_MIN / dt, moving steps)``).
        object_name, motion, profile, seed: what the controller is told (TrialInfo).
        grip_force: the grasp's force, N per finger.
        safe_force: the largest grip force the object takes, N per finger (inf: unknown).
    """

    reference: NDArray[np.float64]
    dt: float = 0.05
    max_steps: int | None = None
    object_name: str = "object"
    motion: str = "custom"
    profile: str = "custom"
    seed: int = 0
    grip_force: float = 0.0
    safe_force: float = float("inf")

    def __post_init__(self) -> None:
        try:
            raw = np.asarray(self.reference)
        except (TypeError, ValueError):  # ragged
            raw = np.asarray(None)
        if raw.dtype.kind not in "iuf":  # complex, bools, strings: no silent cast
            raise ValueError(
                f"a task's reference must be real numbers (twists in m/s, rad/s), got "
                f"{type(self.reference).__name__} of dtype {raw.dtype}"
            )
        ref = raw.astype(np.float64)
        if ref.ndim != 2 or ref.shape[1] != 6 or ref.shape[0] < 1:
            raise ValueError(f"a task's reference must have shape (T >= 1, 6), got {ref.shape}")
        if not np.all(np.isfinite(ref)):
            raise ValueError("a task's reference must be finite")
        object.__setattr__(self, "reference", ref)
        if not (is_real(self.dt) and MIN_TASK_DT <= self.dt <= MAX_TASK_DT):
            raise ValueError(
                f"a task's dt must be a control period in [{MIN_TASK_DT:g}, {MAX_TASK_DT:g}] s, "
                f"got {self.dt!r}"
            )
        object.__setattr__(self, "dt", float(self.dt))
        for key in ("object_name", "motion", "profile"):
            if not isinstance(getattr(self, key), str):
                raise ValueError(f"a task's {key} must be a str, got {getattr(self, key)!r}")
        if not is_integer(self.seed, 0):
            raise ValueError(f"a task's seed must be an integer >= 0, got {self.seed!r}")
        if not (is_real(self.grip_force) and 0.0 <= self.grip_force < math.inf):
            raise ValueError(
                f"a task's grip_force must be a finite number of N >= 0, got {self.grip_force!r}"
            )
        if not (is_real(self.safe_force) and self.safe_force > 0.0):  # NaN fails too
            raise ValueError(
                f"a task's safe_force must be a number of N > 0 (inf: unknown), got "
                f"{self.safe_force!r}"
            )
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "grip_force", float(self.grip_force))
        object.__setattr__(self, "safe_force", float(self.safe_force))
        if self.max_steps is None:
            finish = max(round(FINISH_TIME_MIN / self.dt), motion_steps(ref))
            object.__setattr__(self, "max_steps", len(ref) + finish)
        elif not is_integer(self.max_steps, 1):
            raise ValueError(f"max_steps must be a positive integer, got {self.max_steps!r}")
        else:
            object.__setattr__(self, "max_steps", int(self.max_steps))

    @property
    def steps(self) -> int:
        """The task's step limit (``max_steps`` resolved)."""
        assert self.max_steps is not None
        return self.max_steps

    def trial_info(self, grip_force: float) -> TrialInfo:
        """What the controller is told at its reset, with the grasp's actual force."""
        return TrialInfo(
            self.object_name,
            self.motion,
            self.profile,
            self.reference,
            self.dt,
            self.seed,
            grip_force=grip_force,
            safe_force=self.safe_force,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (without the reference's rows)."""
        return {
            "object": self.object_name,
            "motion": self.motion,
            "profile": self.profile,
            "seed": self.seed,
            "dt": self.dt,
            "reference_steps": len(self.reference),
            "max_steps": self.steps,
            "grip_force": self.grip_force,
            "safe_force": self.safe_force,
        }


@dataclass(frozen=True)
class StopBounds:
    """Per-step twist change bounds of the safe stop, m/s and rad/s per control step.

    Attributes:
        lower: [6] < 0.
        upper: [6] > 0.
        source: where they came from (``controller``, ``default`` or ``config``).
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    source: str = "config"

    def __post_init__(self) -> None:
        stop_ramp(np.zeros(6), self.lower, self.upper)  # validates
        if not isinstance(self.source, str):
            raise ValueError(f"StopBounds.source must be a str, got {self.source!r}")

    @classmethod
    def of(cls, controller: Controller) -> StopBounds:
        """The controller's own acceleration bounds (see
        :func:`~slipmpc.robot.limits.acceleration_bounds`)."""
        lower, upper, source = acceleration_bounds(controller)
        return cls(lower, upper, source)

    def deceleration(self, dt: float) -> tuple[float, float]:
        """The slowest-component deceleration the bounds allow, (m/s², rad/s²), over control
        periods of ``dt`` s (> 0)."""
        if not (is_real(dt) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite number of s > 0, got {dt!r}")
        lin = min(min(-v for v in self.lower[:3]), min(self.upper[:3])) / dt
        ang = min(min(-v for v in self.lower[3:]), min(self.upper[3:])) / dt
        return lin, ang


@runtime_checkable
class Source(Protocol):
    """Where the loop's observations come from."""

    def read(self) -> Observation:
        """The newest observation: tactile frames [2, 48] (N), measured twist [6] (m/s, rad/s),
        hand pose, step count and ``done``.

        Raises:
            LoopTimeoutError: the data are stale (a sensor stopped streaming).
        """
        ...


@runtime_checkable
class Sink(Protocol):
    """Where the loop's commands go.

    Attributes:
        grippers: the gripper kinds it drives (``franka``: constant force; ``mhz2``: force
            commands).
        limits: the Cartesian limits its commands are clipped into.
    """

    grippers: tuple[str, ...]
    limits: CartesianLimits

    def send(
        self, twist: NDArray[np.float64], force: float | None, stopping: bool = False
    ) -> NDArray[np.float64]:
        """Command ``twist`` [6] (reached at the end of this period) and, when not None, the grip
        force ``force`` (N per finger); ``stopping``: a safe stop's ramp (no new motion).
        Returns the twist commanded: ``twist``, or ``twist`` slowed along its own direction
        where the arm's joints could not follow it.

        Raises:
            LimitError: the arm cannot follow the twist within its joint limits (refused).
        """
        ...

    def latencies(self) -> list[float]:
        """The command latencies measured so far, s (empty where the sink measures none)."""
        ...


@runtime_checkable
class Backend(Source, Sink, Protocol):
    """A source and a sink with a life cycle.

    Attributes:
        name: what it is (``mujoco``, ``franky``).
        paced: the loop runs on the wall clock (a real arm); False: in lock-step, ``send``
            advances the world (a simulation).
    """

    name: str
    paced: bool

    def start(self, task: Task, gripper: str, grip_force: float, bounds: StopBounds) -> Observation:
        """Prepare the task (connect, grasp or move to its start) and return the observation
        at its start (step 0)."""
        ...

    def finish(self) -> None:
        """After the last (zero) command: wait until the arm is at rest."""
        ...

    def halt(self) -> None:
        """Last resort when a safe stop could not be commanded: stop the arm however it can."""
        ...

    def close(self) -> None:
        """Release the connection (idempotent)."""
        ...

    def describe(self) -> dict[str, Any]:
        """Settings, for result files."""
        ...


@dataclass(frozen=True)
class LoopConfig:
    """How the loop runs.

    Attributes:
        step_timeout: s a step may take from wake-up to the command (read, controller,
            limits) before the loop stops safely with ``timeout``; None: two periods on a paced
            backend, no limit in lock-step (a simulation waits for its controller).
        spin: s before each deadline spent spinning instead of sleeping.
        stop_bounds: the safe stop's per-step bounds; None: the controller's own.
        handle_signals: SIGTERM stops the run like Ctrl-C (when its handler is the default),
            and both are deferred during the safe stop (main thread only).
    """

    step_timeout: float | None = None
    spin: float = 0.001
    stop_bounds: StopBounds | None = None
    handle_signals: bool = True

    def __post_init__(self) -> None:
        t = self.step_timeout
        if t is not None and not (is_real(t) and math.isfinite(t) and t > 0):
            raise ValueError(f"step_timeout must be a finite number of s > 0 or None, got {t!r}")
        if not (is_real(self.spin) and 0.0 <= self.spin < 1.0):
            raise ValueError(f"spin must be in [0, 1) s, got {self.spin!r}")
        if self.stop_bounds is not None and not isinstance(self.stop_bounds, StopBounds):
            raise ValueError(
                f"stop_bounds must be a StopBounds or None (the controller's own), got "
                f"{self.stop_bounds!r}"
            )
        if not isinstance(self.handle_signals, bool | np.bool_):
            raise ValueError(f"handle_signals must be True or False, got {self.handle_signals!r}")


@dataclass
class StopReport:
    """How a run ended.

    Attributes:
        reason: one of :data:`STOP_REASONS`.
        message: the error or signal, '' for a completed run.
        ramp: [N, 6] the safe stop's commands (the last is zero; empty when at rest already).
        measured: [N, 6] the measured twist after each of them (NaN where not read).
        completed: the ramp was sent and the sink settled.
        bounds: the per-step bounds used and where they came from.
        deferred_signals: signals that arrived during the stop (handled after it).
        duration_s: wall time of the stop.
    """

    reason: str
    message: str
    ramp: NDArray[np.float64]
    measured: NDArray[np.float64]
    completed: bool
    bounds: StopBounds
    deferred_signals: list[str] = field(default_factory=list)
    duration_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "reason": self.reason,
            "message": self.message,
            "completed": self.completed,
            "ramp_steps": len(self.ramp),
            "ramp": self.ramp.tolist(),
            "measured": self.measured.tolist(),
            "bounds": {
                "lower": list(self.bounds.lower),
                "upper": list(self.bounds.upper),
                "source": self.bounds.source,
            },
            "deferred_signals": self.deferred_signals,
            "duration_s": self.duration_s,
        }


@dataclass
class LoopResult:
    """One run of the loop.

    Attributes:
        backend: the backend's name; controller: the controller's.
        task: the task.
        series: per executed step (``T`` steps), arrays: ``time`` [T] s after the step,
            ``reference`` [T, 6], ``plan`` [T, 6], ``command`` [T, 6] (sent), ``raw_command``
            [T, 6] (the controller's), ``measured`` [T, 6] after the step, ``hand_pos`` [T, 3],
            ``tactile`` [T, 2, 48] the frames the controller saw (N), ``rotation_deg`` [T]
            (NaN where not measured), ``grip_force`` [T], ``grip_command`` [T] (NaN: none),
            ``slip_now`` [T], ``detected``, ``optimised``, ``feasible``, ``accepted``,
            ``saturated`` (a speed scaled into the Cartesian limits, or the command slowed
            where the joints could not follow it), ``clipped`` [T] bool, ``rov``,
            ``elapsed_ms`` (the controller's own),
            ``controller_ms``, ``send_ms``, ``step_ms`` [T]; ``wake``, ``deadline``, ``sent`` [T] s
            (loop clock: woke, was due, sent).
        timing: the :class:`TimingStats`.
        stop: the :class:`StopReport`.
        completion_s: s from the start until the hand rested at the goal (NaN: never).
        config: the controller's and backend's settings.
    """

    backend: str
    controller: str
    task: Task
    series: dict[str, NDArray[Any]]
    timing: TimingStats
    stop: StopReport
    completion_s: float
    config: dict[str, Any] = field(default_factory=dict)

    JSON_SERIES: ClassVar[tuple[str, ...]] = (
        "time",
        "reference",
        "plan",
        "command",
        "raw_command",
        "measured",
        "hand_pos",
        "rotation_deg",
        "grip_force",
        "grip_command",
        "slip_now",
        "detected",
        "optimised",
        "feasible",
        "accepted",
        "saturated",
        "clipped",
        "rov",
        "elapsed_ms",
        "controller_ms",
        "send_ms",
        "step_ms",
    )

    @property
    def steps(self) -> int:
        """Executed control steps (the safe stop's not counted)."""
        return len(self.series["time"])

    @property
    def completed(self) -> bool:
        """The task ran to its end and the hand came to rest at the goal."""
        return self.stop.reason == "completed"

    def summary(self) -> dict[str, Any]:
        """Headline figures: steps, completion, in-hand rotation where measured, timing."""
        rot = self.series["rotation_deg"]
        measured = rot[np.isfinite(rot)]
        return {
            "steps": self.steps,
            "completed": self.completed,
            "completion_s": self.completion_s,
            "stop_reason": self.stop.reason,
            "rts": int(np.sum(np.abs(measured) > SLIP_THRESHOLD_DEG)) if measured.size else None,
            "mor_deg": float(np.max(np.abs(measured))) if measured.size else None,
            "saturated_steps": int(np.sum(self.series["saturated"])),
            "clipped_steps": int(np.sum(self.series["clipped"])),
            "jitter_p50_ms": self.timing.jitter["p50"],
            "jitter_p99_ms": self.timing.jitter["p99"],
            "command_jitter_p50_ms": self.timing.command_jitter["p50"],
            "command_jitter_p99_ms": self.timing.command_jitter["p99"],
            "overruns": self.timing.overruns,
            "controller_p99_ms": self.timing.controller["p99"],
            "latency_p50_ms": self.timing.latency["p50"],
            "latency_p99_ms": self.timing.latency["p99"],
        }

    def to_json(self, tactile: bool = False) -> dict[str, Any]:
        """``summary`` at the top level, then backend, controller, task, config, timing, stop
        and series (lists; NaN → null when written by :func:`slipmpc.result_files.write_json`)."""
        names = self.JSON_SERIES + (("tactile",) if tactile else ())
        return {
            **self.summary(),
            "backend": self.backend,
            "controller": self.controller,
            "task": self.task.to_dict(),
            "config": self.config,
            "timing": self.timing.to_dict(),
            "stop": self.stop.to_dict(),
            "series": {k: self.series[k] for k in names},
        }

    def save(self, path: str | Path, tactile: bool = False) -> Path:
        """Write :meth:`to_json` atomically as strict JSON."""
        return write_json(path, self.to_json(tactile))


_DTYPES: dict[str, Any] = {
    "detected": np.bool_,
    "optimised": np.bool_,
    "feasible": np.bool_,
    "accepted": np.bool_,
    "saturated": np.bool_,
    "clipped": np.bool_,
    "tactile": np.float32,
}
_SHAPES: dict[str, tuple[int, ...]] = {
    "reference": (6,),
    "plan": (6,),
    "command": (6,),
    "raw_command": (6,),
    "measured": (6,),
    "hand_pos": (3,),
    "tactile": (2, 48),
}


def _arrays(rows: dict[str, list[Any]]) -> dict[str, NDArray[Any]]:
    out: dict[str, NDArray[Any]] = {}
    for k, v in rows.items():
        dt = _DTYPES.get(k, np.float64)
        out[k] = np.asarray(v, dtype=dt) if v else np.zeros((0, *_SHAPES.get(k, ())), dtype=dt)
    return out


def _sent_twist(returned: object, commanded: NDArray[np.float64]) -> NDArray[np.float64]:
    """What a sink's ``send`` says it sent: ``commanded`` where it returns None (a sink written
    before ``send`` returned the twist), else its [6] finite twist."""
    if returned is None:
        return commanded
    tw = np.asarray(returned, dtype=np.float64)
    if tw.shape != (6,) or not np.all(np.isfinite(tw)):
        raise ValueError(
            f"a sink's send() must return the twist it sent (6 finite numbers, or None for "
            f"the one commanded), got {returned!r}"
        )
    return tw


def _reason(exc: BaseException) -> str:
    if isinstance(exc, KeyboardInterrupt):
        # a subclass is another signal made to stop the program like Ctrl-C: StopSignal, or
        # the CLI's SIGTERM (slipmpc.cli.Terminated)
        return "interrupted" if type(exc) is KeyboardInterrupt else "terminated"
    if isinstance(exc, LoopTimeoutError | TimeoutError):
        return "timeout"
    if isinstance(exc, LimitError):
        return "limit"
    return "error"


@contextmanager
def _signals(enabled: bool, defer: bool) -> Iterator[list[str]]:
    """``defer``: record SIGINT/SIGTERM instead of acting on them; else make a default SIGTERM
    raise :class:`StopSignal`. Main thread only (elsewhere signals cannot be handled)."""
    pending: list[str] = []
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield pending
        return

    def record(signum: int, frame: object) -> None:
        pending.append(signal.Signals(signum).name)

    def terminate(signum: int, frame: object) -> None:
        raise StopSignal

    previous: dict[signal.Signals, Any] = {}
    try:
        if defer:
            for sig in (signal.SIGINT, signal.SIGTERM):
                # One the process ignores (under nohup, a script's background job) stays ignored.
                if signal.getsignal(sig) != signal.SIG_IGN:
                    previous[sig] = signal.signal(sig, record)
        elif signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, terminate)
        yield pending
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class RobotLoop:
    """Runs controllers on a :class:`Backend`.

    Args:
        backend: source and sink.
        config: timeouts, pacing, stop bounds, signals.
        monitor: the slip classifier logging slip on the current frames at every step
            (optional; the runner's monitor, so the series compare).
        clock: monotonic clock in s.
    """

    def __init__(
        self,
        backend: Backend,
        config: LoopConfig | None = None,
        monitor: SlipDetector | None = None,
        clock: Any = time.perf_counter,
    ) -> None:
        self.backend = backend
        self.config = config or LoopConfig()
        self.monitor = monitor
        self.clock = clock

    def run(self, controller: Controller, task: Task) -> LoopResult:
        """Run ``controller`` on ``task`` and stop safely, whatever happens.

        Raises:
            ValueError: the controller needs a gripper the backend does not drive (nothing has
                moved then), or the backend's ``start`` failed (its own error).
            KeyboardInterrupt: a signal during the backend's ``start`` (the connect, the move
                to the start position), after :meth:`Backend.halt`; no trial ran.
        """
        b = self.backend
        if controller.gripper not in b.grippers:
            raise ValueError(
                f"the {controller.name} controller needs the {controller.gripper!r} gripper; "
                f"the {b.name} backend drives {list(b.grippers)}"
            )
        bounds = self.config.stop_bounds or StopBounds.of(controller)
        force = controller.start_force(task.grip_force)
        dt = task.dt
        timeout = self.config.step_timeout or (2.0 * dt if b.paced else math.inf)
        try:
            obs = b.start(task, controller.gripper, force, bounds)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM during the connect or the move to start
            with contextlib.suppress(Exception):
                b.halt()  # preempt the move there: the arm's own controller stops it
            raise
        controller.reset(task.trial_info(force))
        hist = History(task.reference, [obs], dt=dt)
        reference = task.reference
        rows: dict[str, list[Any]] = {
            k: [] for k in (*LoopResult.JSON_SERIES, "tactile", "wake", "deadline", "sent")
        }
        pacer = Pacer(dt, self.config.spin, self.clock)
        sent = np.zeros(6)
        accel = np.zeros(6)
        completion = math.nan
        reason, message = "done", ""
        try:
            with _signals(self.config.handle_signals, defer=False):
                wake = pacer.start()
                deadline = wake
                while not obs.done:
                    t = obs.step
                    ref_now = hist.reference_now()
                    t0 = self.clock()
                    action = controller.act(hist)
                    t1 = self.clock()
                    clip = clip_command(action.twist, sent, accel, dt, b.limits)
                    if t1 - wake > timeout:
                        raise LoopTimeoutError(
                            f"step {t} took {(t1 - wake) * 1e3:.1f} ms to decide, more than its "
                            f"{timeout * 1e3:.0f} ms budget; its command was not sent"
                        )
                    executed = _sent_twist(b.send(clip.twist, action.force), clip.twist)
                    t2 = self.clock()
                    slowed = not np.array_equal(executed, clip.twist)
                    # A backend's slowing is a change the Cartesian clip did not judge: it is
                    # there for the joints (franky's motion generator still keeps the arm's
                    # acceleration and jerk limits), and the next clip starts from it.
                    accel = (executed - sent) / dt
                    sent = executed
                    info = action.info
                    p_now = info.slip_now
                    if self.monitor is not None and np.isnan(p_now):
                        p_now = self.monitor.probability(hist.tactile_context())
                    rows["tactile"].append(obs.tactile.astype(np.float32))
                    rows["wake"].append(wake)
                    rows["deadline"].append(deadline)
                    rows["sent"].append(t2)
                    rows["reference"].append(ref_now)
                    rows["plan"].append(reference[t] if t < len(reference) else np.zeros(6))
                    rows["raw_command"].append(np.asarray(action.twist, dtype=np.float64))
                    rows["command"].append(executed)
                    rows["saturated"].append(clip.saturated or slowed)
                    rows["clipped"].append(clip.clipped)
                    rows["grip_command"].append(np.nan if action.force is None else action.force)
                    rows["slip_now"].append(p_now)
                    rows["detected"].append(info.detected)
                    rows["optimised"].append(info.optimised)
                    rows["feasible"].append(info.feasible)
                    rows["accepted"].append(info.accepted)
                    rows["rov"].append(info.rov)
                    rows["elapsed_ms"].append(info.elapsed_ms)
                    rows["controller_ms"].append((t1 - t0) * 1e3)
                    rows["send_ms"].append((t2 - t1) * 1e3)
                    rows["step_ms"].append((t2 - wake) * 1e3)
                    if b.paced:
                        wake = pacer.wait()
                        deadline = pacer.deadline
                    else:
                        wake = deadline = self.clock()
                    obs = b.read()
                    hist.observations.append(obs)
                    rows["time"].append(obs.time)
                    rows["measured"].append(obs.twist)
                    rows["hand_pos"].append(obs.hand_pos)
                    rows["rotation_deg"].append(obs.rotation_deg)
                    rows["grip_force"].append(obs.grip_force)
                    if math.isnan(completion) and hist.arrived():
                        completion = obs.time
                    if obs.step >= len(reference) and not math.isnan(completion):
                        reason = "completed"
                        break
                if reason == "done" and obs.fault:
                    reason, message = "error", f"the arm aborted the motion: {obs.fault}"
                elif reason == "done":
                    message = "the object was dropped" if obs.dropped else "the step limit ran out"
        except (Exception, KeyboardInterrupt) as exc:
            reason = _reason(exc)
            message = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        stop = self._safe_stop(sent, bounds, pacer, reason, message)
        # A stop between a step's command and its observation leaves that command without
        # one: the series end at the last whole step.
        whole = min(len(values) for values in rows.values())
        for values in rows.values():
            del values[whole:]
        series = _arrays(rows)
        timing = TimingStats.from_series(
            dt,
            b.paced,
            series["wake"].tolist(),
            series["deadline"].tolist(),
            series["sent"].tolist(),
            (series["controller_ms"] / 1e3).tolist(),
            (series["send_ms"] / 1e3).tolist(),
            (series["step_ms"] / 1e3).tolist(),
            b.latencies(),
            pacer.overruns,
        )
        describe = getattr(controller, "describe", None)
        config = {
            "controller": {"grip_force": force, **(describe() if callable(describe) else {})},
            "backend": b.describe(),
            "step_timeout_s": timeout if math.isfinite(timeout) else None,
        }
        return LoopResult(b.name, controller.name, task, series, timing, stop, completion, config)

    def _safe_stop(
        self,
        last: NDArray[np.float64],
        bounds: StopBounds,
        pacer: Pacer,
        reason: str,
        message: str,
    ) -> StopReport:
        """Ramp the command from ``last`` to rest within ``bounds``, then let the sink settle."""
        b = self.backend
        ramp = stop_ramp(last, bounds.lower, bounds.upper)
        measured: list[NDArray[np.float64]] = []
        sent: list[NDArray[np.float64]] = []
        completed = False
        t0 = time.perf_counter()
        with _signals(self.config.handle_signals, defer=True) as pending:
            try:
                for v in ramp:
                    if b.paced:
                        pacer.wait()
                    sent.append(_sent_twist(b.send(v, None, stopping=True), v))
                    try:
                        measured.append(np.asarray(b.read().twist, dtype=np.float64))
                    except Exception:  # a source that failed must not stop the ramp
                        measured.append(np.full(6, np.nan))
                b.finish()
                completed = True
            except Exception as exc:
                extra = f"safe stop failed after {len(sent)}/{len(ramp)} steps: {exc}"
                message = f"{message}; {extra}" if message else extra
                try:
                    b.halt()
                except Exception as halt_exc:
                    message += f"; halt failed too: {halt_exc}"
        if pending:
            if reason in ("completed", "done"):
                reason = "terminated" if "SIGTERM" in pending else "interrupted"
            message = (message + "; " if message else "") + f"deferred during the stop: {pending}"
        return StopReport(
            reason,
            message,
            np.asarray(sent, dtype=np.float64).reshape(-1, 6),
            np.asarray(measured, dtype=np.float64).reshape(-1, 6),
            completed,
            bounds,
            list(pending),
            time.perf_counter() - t0,
        )


__all__ = [
    "FINISH_TIME_MIN",
    "STOP_REASONS",
    "Backend",
    "LoopConfig",
    "LoopResult",
    "LoopTimeoutError",
    "RobotLoop",
    "Sink",
    "Source",
    "StopBounds",
    "StopReport",
    "StopSignal",
    "Task",
]
