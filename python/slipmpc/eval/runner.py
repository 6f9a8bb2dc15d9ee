"""The trial runner: one controller carries one object along one reference motion.

:func:`run_trial` resets :class:`~slipmpc.sim.env.SlipEnv` with the controller's gripper and
grip force, then at every control step ``t`` passes the :class:`History` to the controller,
executes its :class:`Action` and logs, per step (arrays in :class:`TrialLog`, ``T`` steps):

* the reference and executed (commanded) twist and the measured twist after the step;
* the tactile frames the controller saw (both fingers);
* predicted slip over the horizon (trajectory controllers) and slip detected now (the
  classifier on the current frames — run for every controller by the runner's monitor, so
  the series are comparable);
* the in-hand rotation after the step, the applied and commanded grip force;
* optimiser statistics (objective, iterations, evaluations, feasibility, time).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from slipmpc.contract import HORIZON, MAX_ANGULAR_SPEED, MAX_LINEAR_SPEED, Observation
from slipmpc.control.baselines import SlipDetector
from slipmpc.control.interface import Controller, History, StepInfo, TrialInfo
from slipmpc.control.reference import motion_steps
from slipmpc.sim.env import GraspError, SlipEnv, check_clearance
from slipmpc.sim.objects import ObjectSpec, check_holdable, get_object
from slipmpc.sim.randomise import TrialEffects
from slipmpc.sim.trajectories import (
    DEFAULT_GOAL,
    DEFAULT_START,
    MOTIONS,
    PROFILES,
    check_position,
    reference_twists,
)
from slipmpc.values import is_real

from .metrics import TrialMetrics, trial_metrics

StepCallback = Callable[[SlipEnv, Observation, StepInfo | None], None]
"""Called after the reset (``None``) and after every step with the step's :class:`StepInfo`
(its ``slip_now`` the monitor's when the controller has none), e.g. a video recorder."""

FINISH_TIME_MIN = 2.0
"""s, the least time a trial may run beyond its plan for the hand to reach the goal; the limit
is the plan's own motion time when that is longer (a trial lasts at most about twice the
plan)."""


def normalise_motion(name: str) -> str:
    """``TM-1``/``tm1``/``Tm_1`` → ``tm1``; ValueError listing the valid motions."""
    key = str(name).strip().lower().replace("-", "").replace("_", "")
    if key not in MOTIONS:
        raise ValueError(
            f"unknown motion {name!r}; valid motions: TM-1, TM-2, TM-3 (or {list(MOTIONS)})"
        )
    return key


def normalise_profile(name: str) -> str:
    """Profile name in lower case; ValueError listing the valid ones."""
    key = str(name).strip().lower()
    if key not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; valid profiles: {list(PROFILES)}")
    return key


def motion_label(motion: str) -> str:
    """``tm1`` → ``TM-1``."""
    return f"TM-{normalise_motion(motion)[2:]}"


def trial_title(controller: str, spec: TrialSpec, tag: str = "") -> str:
    """``proactive: Domino, TM-1 trapezoid, seed 0``: the first line of a video's overlay;
    a job's ``tag`` (e.g. Table 1's ablation) follows the controller in brackets."""
    task = f"{spec.object_name}, {motion_label(spec.motion)} {spec.profile}"
    who = f"{controller} ({tag})" if tag else controller
    return f"{who}: {task}, seed {spec.seed}"


@dataclass(frozen=True)
class TrialSpec:
    """One trial's task.

    Attributes:
        object: catalogue name or an :class:`ObjectSpec`.
        motion: ``tm1`` | ``tm2`` | ``tm3`` (``TM-1`` etc. accepted).
        profile: ``trapezoid`` | ``cubic`` | ``quintic``.
        start, goal: TCP start and goal positions, m, base frame.
        seed: seeds the sensor noise and offset (the controllers re-seed their own sampler from
            their config on every reset, so repeats differ only through the sensor).
        grip_force: the grasp's force, N per finger; None: the object's gentle grasp
            (:attr:`~slipmpc.sim.objects.ObjectSpec.gentle_grip_force`).
        effects: the trial's randomised world (:mod:`slipmpc.sim.randomise`): the object
            simulated instead of ``object`` (which the robot and controller still know), the
            pads' drift, the command latency; None: the nominal world.
    """

    object: str | ObjectSpec = "Domino"
    motion: str = "tm1"
    profile: str = "trapezoid"
    start: tuple[float, float, float] = DEFAULT_START
    goal: tuple[float, float, float] = DEFAULT_GOAL
    seed: int = 0
    grip_force: float | None = None
    effects: TrialEffects | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "motion", normalise_motion(self.motion))
        object.__setattr__(self, "profile", normalise_profile(self.profile))
        # Within the arm's reach before anything is built from them (a goal 1e15 m away
        # allocated its path: 170 PiB).
        for key in ("start", "goal"):
            pos = check_position(key, getattr(self, key))
            object.__setattr__(self, key, (float(pos[0]), float(pos[1]), float(pos[2])))
        # Checked here, not when the trial runs (or in a result file written from it).
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int | np.integer)
            or self.seed < 0
        ):
            raise ValueError(f"TrialSpec.seed must be a non-negative integer, got {self.seed!r}")
        force = self.grip_force
        if force is not None and not (is_real(force) and math.isfinite(force) and force > 0.0):
            raise ValueError(
                f"TrialSpec.grip_force must be a positive number of N per finger or None (the "
                f"object's gentle grasp), got {force!r}"
            )
        if self.effects is not None and not isinstance(self.effects, TrialEffects):
            raise ValueError(
                f"TrialSpec.effects must be a slipmpc.sim.randomise.TrialEffects or None, got "
                f"{type(self.effects).__name__}"
            )
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def object_name(self) -> str:
        """The object's name."""
        return self.object.name if isinstance(self.object, ObjectSpec) else str(self.object)

    @property
    def object_spec(self) -> ObjectSpec:
        """The object's specification (a catalogue name looked up)."""
        return self.object if isinstance(self.object, ObjectSpec) else get_object(self.object)

    @property
    def trial_grip_force(self) -> float:
        """The grasp's force, N per finger: ``grip_force`` or the object's gentle grasp."""
        if self.grip_force is not None:
            return float(self.grip_force)
        return self.object_spec.gentle_grip_force

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {
            "object": self.object_name,
            "motion": motion_label(self.motion),
            "profile": self.profile,
            "start": list(self.start),
            "goal": list(self.goal),
            "seed": self.seed,
            "grip_force": self.trial_grip_force,
            **({} if self.effects is None else {"randomised": self.effects.to_dict()}),
        }


@dataclass
class TrialLog:
    """Per-step series of one trial (``T`` executed control steps) and its metrics.

    Attributes:
        controller: controller name.
        spec: the task.
        time: [T] s, time at the end of each step.
        reference: [T, 6] the reference the controller followed at each step: the plan's twist
            plus the pull back to its path (m/s, rad/s).
        plan: [T, 6] the plan's twist of each step (zeros once it has ended).
        hand_pos: [T, 3] hand position after the step, m.
        slide_deg: [T] of the rotation, the part slid over the skin, degrees.
        command: [T, 6] executed (commanded) twist.
        measured: [T, 6] measured TCP twist after the step.
        tactile: [T, 2, 48] frames the controller saw (N).
        slip_pred: [T, HORIZON] predicted slip probability of the executed plan (NaN when
            the controller has no forward prediction).
        slip_now: [T] classifier probability on the current frames (the monitor).
        detected: [T] slip detected now / predicted by the controller.
        rotation_deg: [T] in-hand rotation after the step, degrees.
        slip: [T] |rotation| > 6°.
        grip_force: [T] applied grip force after the step, N per finger.
        grip_command: [T] commanded grip force, N (NaN when not commanded this step).
        rov, iterations, evaluations, feasible, optimised, accepted, elapsed_ms: [T] optimiser
            statistics (accepted: a bent plan replaced the reference).
        saturated: [T] the command was scaled into the Panda's Cartesian speed limits or
            slowed to what its joints can follow.
        dropped: the object left the grasp.
        steps: control steps of the whole reference.
        metrics: the trial's :class:`TrialMetrics`.
        controller_config: the controller's settings.
        grasp_turn_deg: how far the object turned in the hand during the grasp, before the
            motion (degrees; :attr:`SlipEnv.grasp_turn_deg`); ``rotation_deg`` counts from
            after it.
    """

    controller: str
    spec: TrialSpec
    time: NDArray[np.float64]
    reference: NDArray[np.float64]
    plan: NDArray[np.float64]
    hand_pos: NDArray[np.float64]
    slide_deg: NDArray[np.float64]
    command: NDArray[np.float64]
    measured: NDArray[np.float64]
    tactile: NDArray[np.float32]
    slip_pred: NDArray[np.float32]
    slip_now: NDArray[np.float64]
    detected: NDArray[np.bool_]
    rotation_deg: NDArray[np.float64]
    slip: NDArray[np.bool_]
    grip_force: NDArray[np.float64]
    grip_command: NDArray[np.float64]
    rov: NDArray[np.float64]
    iterations: NDArray[np.int64]
    evaluations: NDArray[np.int64]
    feasible: NDArray[np.bool_]
    optimised: NDArray[np.bool_]
    accepted: NDArray[np.bool_]
    elapsed_ms: NDArray[np.float64]
    saturated: NDArray[np.bool_]
    dropped: bool
    steps: int
    metrics: TrialMetrics
    controller_config: dict[str, Any] = field(default_factory=dict)
    grasp_turn_deg: float = 0.0

    SERIES: ClassVar[tuple[str, ...]] = (
        "time",
        "reference",
        "plan",
        "hand_pos",
        "slide_deg",
        "command",
        "measured",
        "slip_pred",
        "slip_now",
        "detected",
        "rotation_deg",
        "slip",
        "grip_force",
        "grip_command",
        "rov",
        "iterations",
        "evaluations",
        "feasible",
        "optimised",
        "accepted",
        "elapsed_ms",
        "saturated",
    )

    def to_json(self, tactile: bool = False) -> dict[str, Any]:
        """Metrics at the top level (``rts``, ``mor_deg``, ``drt``, ``rov``, ``et_ms``, ...),
        then ``controller``, ``grasp_turn_deg``, ``trial``, ``config`` and ``series`` (lists;
        NaN → null)."""
        names = self.SERIES + (("tactile",) if tactile else ())
        series = {n: _jsonable(getattr(self, n)) for n in names}
        return {
            **self.metrics.to_dict(),
            "controller": self.controller,
            "grasp_turn_deg": self.grasp_turn_deg,
            "trial": self.spec.to_dict(),
            "config": self.controller_config,
            "series": series,
        }


def _jsonable(a: NDArray[Any]) -> Any:
    if a.dtype.kind == "f":
        obj = a.astype(object)
        obj[np.isnan(a)] = None
        return obj.tolist()
    return a.tolist()


def saturate(twist: NDArray[np.float64], margin: float = 0.98) -> tuple[NDArray[np.float64], bool]:
    """Scale the linear and angular parts of ``twist`` [6] into the Panda's Cartesian speed
    limits (times ``margin``), as the robot's low-level interface does; returns the twist and
    whether it was scaled."""
    out = np.array(twist, dtype=np.float64)
    scaled = False
    for sl, lim in ((slice(0, 3), MAX_LINEAR_SPEED), (slice(3, 6), MAX_ANGULAR_SPEED)):
        n = float(np.linalg.norm(out[sl]))
        if n > margin * lim:
            out[sl] *= margin * lim / n
            scaled = True
    return out, scaled


def run_trial(
    env: SlipEnv,
    controller: Controller,
    spec: TrialSpec,
    monitor: SlipDetector | None = None,
    on_step: StepCallback | None = None,
) -> TrialLog:
    """Run one closed-loop trial and return its :class:`TrialLog`.

    Args:
        env: the simulation (reused across trials).
        controller: any :class:`Controller`.
        spec: the task.
        monitor: classifier logging slip on the current frames at every step (optional).
        on_step: called after the reset and after every step (:data:`StepCallback`).

    Raises:
        ValueError: unknown object/motion/profile or malformed pose (messages list what is
            allowed); the environment's errors for a twist over the Panda's limits.
        GraspError: the object fell from the grasp before the motion started (a randomised
            world's drop is recorded as the trial's outcome instead).
    """
    check_holdable([spec.object_spec])  # before the grasp: a message, not a drop at step 0
    check_clearance(spec.object_spec, spec.start, spec.goal, env.config)
    force = controller.start_force(spec.trial_grip_force)
    period = env.config.control_period
    plan = reference_twists(spec.motion, spec.profile, spec.start, spec.goal, dt=period)
    finish = max(round(FINISH_TIME_MIN / period), motion_steps(plan))  # the time limit's extension
    fx = spec.effects or TrialEffects()
    obs = env.reset(
        object=spec.object if fx.object is None else fx.object,
        motion=spec.motion,
        profile=spec.profile,
        start=spec.start,
        goal=spec.goal,
        reference=plan,
        gripper=controller.gripper,
        grip_force=force,
        seed=spec.seed,
        max_steps=len(plan) + finish,
        sensor=fx.sensor,
        latency=fx.latency,
    )
    # Lost before any step, no controller could have acted: for the object asked for that is
    # no trial. A randomised world is grasped as its nominal object would be (all the robot
    # knows), and one that grasp cannot lift is an outcome of the randomisation: recorded.
    if obs.dropped and fx.object is None:
        raise GraspError(
            f"the grasp did not hold {spec.object_name}: it fell from the pads ({force:.3g} N "
            "per finger) while it was grasped and lifted, before the motion started (a grasp "
            "with little margin over the object's weight loses it to the lift's acceleration; "
            "one that closed on nothing holds nothing)"
        )
    reference = env.reference
    n = len(reference) + finish
    controller.reset(
        TrialInfo(
            spec.object_name,
            spec.motion,
            spec.profile,
            reference,
            env.config.control_period,
            spec.seed,
            grip_force=force,
            safe_force=spec.object_spec.max_grip_force,
        )
    )
    hist = History(reference, [obs], dt=period)
    rows: dict[str, list[Any]] = {k: [] for k in (*TrialLog.SERIES, "tactile")}
    nan_h = np.full(HORIZON, np.nan, dtype=np.float32)
    completion = float("nan")
    if on_step is not None:
        on_step(env, obs, None)
    while not obs.done:
        t = obs.step
        ref_now = hist.reference_now()
        action = controller.act(hist)
        info = action.info
        p_now = info.slip_now
        if monitor is not None and np.isnan(p_now):
            p_now = monitor.probability(hist.tactile_context())
        rows["tactile"].append(obs.tactile.astype(np.float32))
        twist, scaled = saturate(action.twist)
        # The robot side slows a command its joints cannot follow down along its own direction
        # (the arm aborts rather than bend it): a bend near a joint's speed limit, or a posture
        # the controller, which knows only the Cartesian bounds, could not foresee.
        twist, slowed = env.slow_to_joint_limits(twist)
        scaled = scaled or slowed
        obs = env.step(twist, action.force)
        hist.observations.append(obs)
        if on_step is not None:
            on_step(env, obs, replace(info, slip_now=p_now))
        rows["time"].append(obs.time)
        rows["reference"].append(ref_now)
        rows["plan"].append(reference[t] if t < len(reference) else np.zeros(6))
        rows["hand_pos"].append(obs.hand_pos)
        rows["slide_deg"].append(obs.slide_deg)
        rows["command"].append(twist)
        rows["saturated"].append(scaled)
        rows["measured"].append(obs.twist)
        rows["slip_pred"].append(nan_h if info.slip_pred is None else info.slip_pred)
        rows["slip_now"].append(p_now)
        rows["detected"].append(info.detected)
        rows["rotation_deg"].append(obs.rotation_deg)
        rows["slip"].append(obs.slip)
        rows["grip_force"].append(obs.grip_force)
        rows["grip_command"].append(np.nan if action.force is None else action.force)
        rows["rov"].append(info.rov)
        rows["iterations"].append(info.iterations)
        rows["evaluations"].append(info.evaluations)
        rows["feasible"].append(info.feasible)
        rows["optimised"].append(info.optimised)
        rows["accepted"].append(info.accepted)
        rows["elapsed_ms"].append(info.elapsed_ms)
        if math.isnan(completion) and hist.arrived():
            completion = obs.time
        if obs.step >= len(reference) and not math.isnan(completion):
            break  # the plan (with its hold) is over and the hand rests at the goal
    arrays: dict[str, NDArray[Any]] = {}
    dtypes = {
        "detected": np.bool_,
        "slip": np.bool_,
        "feasible": np.bool_,
        "optimised": np.bool_,
        "accepted": np.bool_,
        "saturated": np.bool_,
        "iterations": np.int64,
        "evaluations": np.int64,
        "tactile": np.float32,
        "slip_pred": np.float32,
    }
    for k, v in rows.items():
        dt = dtypes.get(k, np.float64)
        if v:
            arrays[k] = np.asarray(v, dtype=dt)
        else:
            empty: dict[str, tuple[int, ...]] = {
                "reference": (0, 6),
                "plan": (0, 6),
                "hand_pos": (0, 3),
                "command": (0, 6),
                "measured": (0, 6),
                "tactile": (0, 2, 48),
                "slip_pred": (0, HORIZON),
            }
            arrays[k] = np.zeros(empty.get(k, (0,)), dtype=dt)
    metrics = trial_metrics(
        arrays["rotation_deg"],
        arrays["reference"],
        arrays["command"],
        arrays["rov"],
        arrays["elapsed_ms"],
        # a drop counts as slipping for the rest of the plan (as in the paper), not of the
        # time limit
        steps=max(len(reference), len(arrays["rotation_deg"])),
        dropped=obs.dropped,
        goal_error_mm=float(np.linalg.norm(obs.hand_pos - hist.path.goal_pos)) * 1e3,
        completion_s=completion,
        motion_s=hist.path.motion_steps * period,
        crushed=obs.crushed,
        fault=obs.fault,
    )
    describe = getattr(controller, "describe", None)
    config = describe() if callable(describe) else {}
    config = {"grip_force": force, **config}
    return TrialLog(
        controller=controller.name,
        spec=spec,
        dropped=obs.dropped,
        steps=n,
        metrics=metrics,
        controller_config=config,
        grasp_turn_deg=env.grasp_turn_deg,
        **arrays,
    )


__all__ = [
    "StepCallback",
    "TrialLog",
    "TrialSpec",
    "motion_label",
    "normalise_motion",
    "normalise_profile",
    "run_trial",
    "saturate",
    "trial_title",
]
