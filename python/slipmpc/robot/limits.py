"""The Panda's published limits, and what the robot loop does at them: clip, slow or refuse.

Twists are ``[v_x, v_y, v_z, ω_x, ω_y, ω_z]`` (m/s, rad/s, base frame); a command is the
twist to reach at the end of the control period, ramped from the previous one (the semantics of
the MuJoCo world and of :class:`~slipmpc.robot.franky_backend.FrankyBackend`).

* **Cartesian speed** beyond the limit is scaled back (linear and angular part separately, to
  ``margin`` × the limit), exactly as :func:`slipmpc.eval.runner.saturate` does, so the loop and
  the runner command the same twists.
* **Cartesian acceleration** over the period beyond the limit, and its jump from the previous
  period (the jerk, judged over the Franka Control Interface's 1 ms cycle), are clipped: the
  twist is moved towards the previous command until both are within ``margin`` × the limits.
  The controllers' own bounds are far inside these (±0.05 m/s per 50 ms step = 1 m/s²), so this
  only ever acts on a malfunctioning controller.
* **Joint speed and range** (judged on the arm's kinematic model) are never clipped joint by
  joint, which would bend the path without the controller knowing. A twist the joints could
  not follow fast enough is slowed along its own direction (:func:`joint_speed_scale`; the
  backend sends it, the loop records it and flags the step); one the arm could only follow
  by breaking a limit even so (a joint running out of its range) is refused with
  :class:`LimitError`, which makes the loop stop safely.

The numbers are Franka's published limits for the Panda (libfranka's ``Robot and interface
specifications``), the same the MuJoCo world enforces (:mod:`slipmpc.contract`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipmpc.contract import (
    MAX_ANGULAR_ACCELERATION,
    MAX_ANGULAR_JERK,
    MAX_ANGULAR_SPEED,
    MAX_JOINT_SPEED,
    MAX_LINEAR_ACCELERATION,
    MAX_LINEAR_JERK,
    MAX_LINEAR_SPEED,
)

JOINT_POSITION_MIN: tuple[float, ...] = (
    -2.8973,
    -1.7628,
    -2.8973,
    -3.0718,
    -2.8973,
    -0.0175,
    -2.8973,
)
"""rad, the Panda's lower joint limits."""
JOINT_POSITION_MAX: tuple[float, ...] = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
"""rad, the Panda's upper joint limits."""
CONTROL_TICK = 0.001
"""s, the Franka Control Interface's cycle, over which a jump of acceleration is judged."""

DEFAULT_STOP_BOUNDS: tuple[tuple[float, ...], tuple[float, ...]] = (
    (-0.05, -0.05, -0.05, -0.4 / 3, -0.4 / 3, -0.4 / 3),
    (0.05, 0.05, 0.05, 0.4 / 3, 0.4 / 3, 0.4 / 3),
)
"""Per-step twist change bounds (lower, upper; m/s and rad/s per control step) of a safe stop
for controllers that declare none: those of :class:`slipmpc.OptimiserConfig`'s defaults, with
which the experiments ran (1 m/s² and 2.7 rad/s² at 20 Hz)."""


class LimitError(ValueError):
    """A command the arm could only follow by breaking one of its limits (refused)."""


@dataclass(frozen=True)
class CartesianLimits:
    """Cartesian limits a command is clipped into.

    Attributes:
        linear_speed, angular_speed: m/s, rad/s.
        linear_acceleration, angular_acceleration: m/s², rad/s².
        linear_jerk, angular_jerk: m/s³, rad/s³ (a jump of acceleration within one 1 ms cycle).
        margin: fraction of each limit the commands are kept within (0.98: the runner's).
    """

    linear_speed: float = MAX_LINEAR_SPEED
    angular_speed: float = MAX_ANGULAR_SPEED
    linear_acceleration: float = MAX_LINEAR_ACCELERATION
    angular_acceleration: float = MAX_ANGULAR_ACCELERATION
    linear_jerk: float = MAX_LINEAR_JERK
    angular_jerk: float = MAX_ANGULAR_JERK
    margin: float = 0.98

    def __post_init__(self) -> None:
        for name in (
            "linear_speed",
            "angular_speed",
            "linear_acceleration",
            "angular_acceleration",
            "linear_jerk",
            "angular_jerk",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"CartesianLimits.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.margin, int | float) and 0.0 < self.margin <= 1.0):
            raise ValueError(f"CartesianLimits.margin must be in (0, 1], got {self.margin!r}")

    def scaled(self, factor: float) -> CartesianLimits:
        """These limits times ``factor`` (0 < factor ≤ 1; franky's relative dynamics factor)."""
        if not (isinstance(factor, int | float) and 0.0 < factor <= 1.0):
            raise ValueError(f"a dynamics factor must be in (0, 1], got {factor!r}")
        return CartesianLimits(
            self.linear_speed * factor,
            self.angular_speed * factor,
            self.linear_acceleration * factor,
            self.angular_acceleration * factor,
            self.linear_jerk * factor,
            self.angular_jerk * factor,
            self.margin,
        )


@dataclass(frozen=True)
class JointLimits:
    """Joint limits a command is checked against (refused beyond them).

    Attributes:
        speed: [7] rad/s.
        position_min, position_max: [7] rad.
        margin: fraction of each speed limit a command may need.
        position_margin: rad kept clear of each end of the range.
    """

    speed: tuple[float, ...] = MAX_JOINT_SPEED
    position_min: tuple[float, ...] = JOINT_POSITION_MIN
    position_max: tuple[float, ...] = JOINT_POSITION_MAX
    margin: float = 0.95
    position_margin: float = 0.02

    def __post_init__(self) -> None:
        for name in ("speed", "position_min", "position_max"):
            if len(getattr(self, name)) != 7:
                raise ValueError(f"JointLimits.{name} needs 7 values, got {getattr(self, name)!r}")
        if not 0.0 < self.margin <= 1.0:
            raise ValueError(f"JointLimits.margin must be in (0, 1], got {self.margin!r}")


@dataclass
class Clip:
    """What :func:`clip_command` did to one command.

    Attributes:
        twist: [6] the command to send.
        saturated: a speed was scaled into the limits.
        clipped: the change from the previous command was cut to the acceleration/jerk limits.
        acceleration: [6] the command's acceleration over the period (m/s², rad/s²).
    """

    twist: NDArray[np.float64]
    saturated: bool
    clipped: bool
    acceleration: NDArray[np.float64] = field(default_factory=lambda: np.zeros(6))


def saturate(
    twist: NDArray[np.float64], limits: CartesianLimits = CartesianLimits()
) -> tuple[NDArray[np.float64], bool]:
    """Scale the linear and angular parts of ``twist`` [6] into the speed limits (times the
    margin); returns the twist and whether it was scaled. The arithmetic of
    :func:`slipmpc.eval.runner.saturate`, so the two give bit-identical twists."""
    out = np.array(twist, dtype=np.float64)
    scaled = False
    margin = limits.margin
    for sl, lim in ((slice(0, 3), limits.linear_speed), (slice(3, 6), limits.angular_speed)):
        n = float(np.linalg.norm(out[sl]))
        if n > margin * lim:
            out[sl] *= margin * lim / n
            scaled = True
    return out, scaled


def _cap(vec: NDArray[np.float64], limit: float) -> tuple[NDArray[np.float64], bool]:
    n = float(np.linalg.norm(vec))
    if n > limit:
        return vec * (limit / n), True
    return vec, False


def clip_command(
    twist: NDArray[np.float64],
    previous: NDArray[np.float64],
    previous_acceleration: NDArray[np.float64],
    period: float,
    limits: CartesianLimits = CartesianLimits(),
) -> Clip:
    """The command to send for the controller's ``twist`` [6], after ``previous`` [6] reached
    with ``previous_acceleration`` [6] over the last period of ``period`` s.

    Speed first (:func:`saturate`), then the jump of acceleration and the acceleration are cut
    (linear and angular norms separately) and the speed is checked again.

    Raises:
        LimitError: the twist is not 6 finite numbers.
    """
    raw = np.asarray(twist, dtype=np.float64)
    if raw.shape != (6,) or not np.all(np.isfinite(raw)):
        raise LimitError(
            f"a command must be 6 finite numbers [vx, vy, vz, wx, wy, wz] (m/s, rad/s), "
            f"got {np.asarray(twist).tolist()!r}"
        )
    out, saturated = saturate(raw, limits)
    accel = (out - previous) / period
    clipped = False
    m = limits.margin
    for sl, jerk, acc in (
        (slice(0, 3), limits.linear_jerk, limits.linear_acceleration),
        (slice(3, 6), limits.angular_jerk, limits.angular_acceleration),
    ):
        delta, cut_j = _cap(accel[sl] - previous_acceleration[sl], m * jerk * CONTROL_TICK)
        a, cut_a = _cap(previous_acceleration[sl] + delta, m * acc)
        if cut_j or cut_a:
            accel[sl] = a
            clipped = True
    if clipped:
        out, again = saturate(previous + accel * period, limits)
        saturated = saturated or again
        accel = (out - previous) / period
    return Clip(out, saturated, clipped, accel)


def joint_velocities(
    jacobian: NDArray[np.float64], twist: NDArray[np.float64]
) -> NDArray[np.float64]:
    """[7] rad/s, the least-norm joint velocities that give ``twist`` [6] with ``jacobian``
    [6, 7] (rows: linear then angular velocity, base frame)."""
    j = np.asarray(jacobian, dtype=np.float64)
    if j.shape != (6, 7):
        raise ValueError(f"a Panda Jacobian has shape (6, 7), got {j.shape}")
    pinv = np.asarray(np.linalg.pinv(j), dtype=np.float64)
    out: NDArray[np.float64] = pinv @ np.asarray(twist, dtype=np.float64)
    return out


def check_joint_motion(
    q: NDArray[np.float64],
    qdot: NDArray[np.float64],
    horizon: float,
    limits: JointLimits = JointLimits(),
    twist: NDArray[np.float64] | None = None,
) -> None:
    """Refuse joint velocities ``qdot`` [7] (rad/s) at ``q`` [7] (rad) that break a speed limit,
    or that would carry a joint out of its range within ``horizon`` s.

    Raises:
        LimitError: naming the joint, what it would need and what is allowed.
    """
    what = "" if twist is None else f"twist {np.round(twist, 4).tolist()} "
    for i in range(7):
        allowed = limits.margin * limits.speed[i]
        if abs(qdot[i]) > allowed:
            raise LimitError(
                f"{what}refused: it needs joint {i + 1} at {qdot[i]:+.3f} rad/s; the Panda allows "
                f"|q̇{i + 1}| ≤ {limits.speed[i]} rad/s (kept within {allowed:.3f}) "
                f"at q = {np.round(q, 3).tolist()}"
            )
        lo = limits.position_min[i] + limits.position_margin
        hi = limits.position_max[i] - limits.position_margin
        end = q[i] + qdot[i] * horizon
        if (end < lo and qdot[i] < 0) or (end > hi and qdot[i] > 0):
            raise LimitError(
                f"{what}refused: joint {i + 1} at {q[i]:+.3f} rad moving at {qdot[i]:+.3f} rad/s "
                f"would leave its range [{limits.position_min[i]}, {limits.position_max[i]}] rad "
                f"(less {limits.position_margin} rad) within {horizon:.2f} s"
            )


def check_joint_path(
    q: NDArray[np.float64],
    twists: Sequence[NDArray[np.float64]],
    dt: float,
    jacobian: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    limits: JointLimits = JointLimits(),
) -> NDArray[np.float64]:
    """Follow ``twists`` (one per period of ``dt`` s) from the joint positions ``q`` [7] by
    least-norm joint velocities (:func:`joint_velocities` with ``jacobian(q)`` [6, 7] at each
    step's posture) and refuse the sequence if a joint would break its speed limit or leave its
    range on the way. Returns the final joint positions.

    Integrating the posture matters: along a straight Cartesian line a joint's angle is not
    linear in time (the elbow folds most where the line passes closest to the base), so
    extrapolating today's joint velocity overstates how far it goes.

    Raises:
        LimitError: naming the joint, the step and what is allowed.
    """
    qk = np.asarray(q, dtype=np.float64).copy()
    for k, tw in enumerate(twists):
        qdot = joint_velocities(jacobian(qk), tw)
        try:
            check_joint_motion(qk, qdot, dt, limits)
        except LimitError as exc:
            when = "now" if k == 0 else f"{k * dt:.2f} s ahead (if no other command came)"
            why = str(exc).removeprefix("refused: ")
            raise LimitError(
                f"twist {np.round(twists[0], 4).tolist()} refused, {when}: {why}"
            ) from None
        qk = qk + qdot * dt
    return qk


def joint_speed_scale(
    q: NDArray[np.float64],
    motion: Callable[[float], Sequence[NDArray[np.float64]]],
    dt: float,
    jacobian: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    limits: JointLimits = JointLimits(),
) -> float:
    """A factor ``s`` in (0, 1] for which the twists ``motion(s)`` (one per period of ``dt``
    s, e.g. a command slowed by ``s``, held, then ramped to rest), followed from the joint
    positions ``q`` [7], need least-norm joint velocities within ``limits.margin`` × the speed
    limits at every posture on the way: 1.0 where ``motion(1.0)`` fits as it is, else within
    1 % below the largest that fits.

    The postures are the slowed motion's, which covers less ground than the command's own, so
    the factor is searched for: first the one the unslowed motion's worst joint asks for, then
    (where the slowed motion's postures ask for more or less) by bisection, a few passes along
    the motion in all. The joint ranges are
    not considered: slowing does not keep a joint from running out of its range, only delays
    it.

    Raises:
        LimitError: no factor down to 10⁻³ fits (the arm at a singularity).
    """
    q0 = np.asarray(q, dtype=np.float64)
    allowed = limits.margin * np.asarray(limits.speed, dtype=np.float64)

    def over(scale: float, stop_at: float = math.inf) -> float:
        """The largest joint speed over its allowed speed along ``motion(scale)`` (≤ 1: it
        fits); the walk ends once it passes ``stop_at``."""
        qk = q0.copy()
        worst = 0.0
        for tw in motion(scale):
            qdot = joint_velocities(jacobian(qk), tw)
            worst = max(worst, float(np.max(np.abs(qdot) / allowed)))
            if worst > stop_at:
                break
            qk = qk + qdot * dt
        return worst

    ratio = over(1.0)
    if ratio <= 1.0:
        return 1.0
    hi, lo = 1.0, 1.0 / ratio  # the speeds scale with s where the postures stay
    while (ratio := over(lo)) > 1.0:  # the slowed motion's postures may ask for more
        if lo < 1e-3:
            raise LimitError(
                f"refused: no slowing of the twist {np.round(motion(1.0)[0], 4).tolist()} "
                f"keeps the joints within their speed limits at q = {np.round(q0, 3).tolist()}"
            )
        hi, lo = lo, lo / max(ratio * ratio, 1.02)  # past it: the bisection comes back up
    # lo fits. Where the postures change little a factor 1 % above it does not, which ends the
    # search at once; else bisect.
    first = True
    while hi - lo > 0.01 * lo:
        mid = min(1.01 * lo, hi) if first else 0.5 * (lo + hi)
        first = False
        if over(mid, stop_at=1.0) <= 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def stop_ramp(
    twist: NDArray[np.float64],
    lower: NDArray[np.float64] | list[float] | tuple[float, ...],
    upper: NDArray[np.float64] | list[float] | tuple[float, ...],
) -> list[NDArray[np.float64]]:
    """The commands that bring ``twist`` [6] to rest, one per control step, each changing every
    component by no more than the per-step bounds ``lower`` < 0 < ``upper`` [6]; the last is
    exactly zero (an empty list for a twist already at rest).

    Raises:
        ValueError: bounds that are not 6 finite numbers with lower < 0 < upper.
    """
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if lo.shape != (6,) or hi.shape != (6,) or not (np.all(lo < 0) and np.all(hi > 0)):
        raise ValueError(
            f"stop bounds must be 6 numbers each with lower < 0 < upper, got {lower!r}, {upper!r}"
        )
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"stop bounds must be finite, got {lower!r}, {upper!r}")
    v = np.array(twist, dtype=np.float64)
    out: list[NDArray[np.float64]] = []
    while np.any(v != 0.0):
        v = v + np.clip(-v, lo, hi)
        v[np.abs(v) < 1e-12] = 0.0
        out.append(v.copy())
    return out


def stop_time(
    twist: NDArray[np.float64],
    lower: NDArray[np.float64] | list[float] | tuple[float, ...],
    upper: NDArray[np.float64] | list[float] | tuple[float, ...],
    period: float,
) -> float:
    """s, how long :func:`stop_ramp` takes to bring ``twist`` to rest at ``period`` s a step."""
    return len(stop_ramp(twist, lower, upper)) * period


def acceleration_bounds(controller: Any) -> tuple[tuple[float, ...], tuple[float, ...], str]:
    """The per-step twist change bounds (lower [6], upper [6]) a safe stop keeps within for
    ``controller``, and where they came from: the trajectory controllers' optimiser bounds
    (``controller.core.config.lower/upper``), else :data:`DEFAULT_STOP_BOUNDS`."""
    config = getattr(getattr(controller, "core", None), "config", None)
    lower = getattr(config, "lower", None)
    upper = getattr(config, "upper", None)
    if lower is not None and upper is not None:
        return tuple(float(v) for v in lower), tuple(float(v) for v in upper), "controller"
    return DEFAULT_STOP_BOUNDS[0], DEFAULT_STOP_BOUNDS[1], "default"


__all__ = [
    "CONTROL_TICK",
    "DEFAULT_STOP_BOUNDS",
    "JOINT_POSITION_MAX",
    "JOINT_POSITION_MIN",
    "CartesianLimits",
    "Clip",
    "JointLimits",
    "LimitError",
    "acceleration_bounds",
    "check_joint_motion",
    "check_joint_path",
    "clip_command",
    "joint_speed_scale",
    "joint_velocities",
    "saturate",
    "stop_ramp",
    "stop_time",
]
