"""The reference a controller follows to the goal: the planned twists plus a pull back to the
planned path.

A trajectory controller bends the planned twists to keep an object from slipping; bent, the
hand falls behind or beside the path the plan integrates to, and on its own it would stop
short of the goal when the plan ends. :class:`PathReference` keeps the plan's path (the pose
the planned twists integrate to, from the start pose) and turns the pose error into a twist
that returns the hand to it: at control step ``t`` the reference is the planned twist plus
``gain × (planned pose − measured pose)`` (saturated), and after the plan ends, the pull alone,
which brings the hand to the goal pose and holds it there. The bends a controller makes
are thus temporary: the path, and the goal, stay the plan's.

Where along the plan the hand should be is the plan's *phase*, in control steps. For open loop
and grip force it is the time, ``t``. A trajectory controller keeps its own :class:`PlanClock`:
the phase advances by the share of the planned twist each command executes
(:func:`plan_progress`), and the reference ahead is the plan replayed at a rate that returns
from the executed one to the plan's own pace gradually (:meth:`PlanClock.schedule`). A bend
that slows the hand along its path thus delays the rest of the plan, instead of being caught
up afterwards at the acceleration bounds, whose extra load on the grasp made objects slip that
open loop held. Phases may be fractional; the plan and its poses are interpolated linearly
between control steps.

Twists are ``[v_x, v_y, v_z, ω_x, ω_y, ω_z]`` (m/s, rad/s, base frame); row ``k`` of a plan is
the twist reached at the end of control period ``k``, ramped linearly from row ``k − 1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


def quat_to_matrix(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix [3, 3] of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = (float(v) for v in np.asarray(q, dtype=np.float64) / np.linalg.norm(q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotvec_to_matrix(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix [3, 3] of a rotation vector (axis × angle, rad)."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = np.asarray(v, dtype=np.float64) / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    out: NDArray[np.float64] = np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx
    return out


def matrix_to_rotvec(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector [3] (rad) of a rotation matrix."""
    c = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    angle = math.acos(c)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = math.sin(angle)
    if s > 1e-9:
        out: NDArray[np.float64] = axis * (angle / (2.0 * s))
        return out
    if angle < 1e-9:
        small: NDArray[np.float64] = 0.5 * axis  # small angles: the skew part is the rotation
        return small
    # angle ≈ π: the axis is the column of r + I with the largest norm
    m = r + np.eye(3)
    col = m[:, int(np.argmax(np.linalg.norm(m, axis=0)))]
    return col / np.linalg.norm(col) * angle


def motion_steps(plan: NDArray[np.float64]) -> int:
    """Control steps of ``plan`` [T, 6] until it comes to rest: its last non-zero row + 1."""
    moving = np.flatnonzero(np.any(np.asarray(plan) != 0.0, axis=1))
    return int(moving[-1]) + 1 if moving.size else 0


@dataclass(frozen=True)
class Tracking:
    """How strongly the reference pulls the hand back to the planned path.

    Attributes:
        gain: 1/s, twist per unit pose error while the plan moves (a time constant of
            ``1/gain`` s): gentle, as the plan's own twists do the moving.
        settle_gain: 1/s, the same beyond the goal's tolerances once the plan has come to rest,
            when the pull alone brings the hand the rest of the way (within them, ``gain``: the
            hand enters the tolerance at about the ``still`` speed). A hand a bend left 3 cm
            off the goal is within its tolerance in about 0.4 s instead of 0.9 s at ``gain``
            alone (chosen on the training objects, docs/results.md).
        max_linear: m/s, the largest linear pull.
        max_angular: rad/s, the largest angular pull.
        goal_tolerance: m, how close to the goal position the hand must come.
        goal_angle: rad, how close to the goal orientation.
        still: m/s, how slow it must be to count as arrived.
    """

    gain: float = 2.0
    settle_gain: float = 8.0
    max_linear: float = 0.1
    max_angular: float = 0.3
    goal_tolerance: float = 0.005
    goal_angle: float = math.radians(2.0)
    still: float = 0.01


class PathReference:
    """The plan's path, and the reference that keeps the hand on it.

    Args:
        plan: [T, 6] planned twists (m/s, rad/s, base frame), one per control period.
        start_pos: [3] hand position at the start of the plan, m.
        start_quat: [4] hand orientation (w, x, y, z) at the start of the plan.
        dt: control period, s.
        tracking: gains, limits and the goal's tolerances.
    """

    def __init__(
        self,
        plan: NDArray[np.float64],
        start_pos: NDArray[np.float64],
        start_quat: NDArray[np.float64],
        dt: float,
        tracking: Tracking | None = None,
    ) -> None:
        self.plan = np.asarray(plan, dtype=np.float64)
        self.dt = float(dt)
        self.tracking = tracking or Tracking()
        n = len(self.plan)
        self.pos = np.empty((n + 1, 3))  # pose after k periods, k = 0..T
        self.rot = np.empty((n + 1, 3, 3))
        self.pos[0] = np.asarray(start_pos, dtype=np.float64)
        self.rot[0] = quat_to_matrix(np.asarray(start_quat, dtype=np.float64))
        prev = np.zeros(6)
        for k, tw in enumerate(self.plan):
            mean = 0.5 * (prev + tw) * self.dt  # the ramp's integral over the period
            self.pos[k + 1] = self.pos[k] + mean[:3]
            self.rot[k + 1] = rotvec_to_matrix(mean[3:]) @ self.rot[k]
            prev = tw
        self._padded_plan = np.vstack((self.plan, np.zeros((2, 6))))  # the rest after the end
        self.motion_steps = motion_steps(self.plan)
        """Control steps until the plan comes to rest (its hold of zero twists excluded)."""

    @property
    def goal_pos(self) -> NDArray[np.float64]:
        """[3] the position the plan ends at, m."""
        end: NDArray[np.float64] = self.pos[-1]
        return end

    def planned_pose(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The planned pose at phase ``t`` (control steps, clipped to the plan): position [3]
        (m) and rotation matrix [3, 3]; between steps the position is interpolated linearly and
        the rotation at a constant rate about the step's axis (exact at whole steps)."""
        t = min(max(float(t), 0.0), float(len(self.plan)))
        k = math.floor(t)
        f = t - k
        if f == 0.0:
            return self.pos[k], self.rot[k]
        pos = (1.0 - f) * self.pos[k] + f * self.pos[k + 1]
        turn = matrix_to_rotvec(self.rot[k + 1] @ self.rot[k].T)
        return pos, rotvec_to_matrix(f * turn) @ self.rot[k]

    def planned_twists(self, phases: NDArray[np.float64]) -> NDArray[np.float64]:
        """[h, 6] the planned twists at ``phases`` [h] (control steps, ≥ 0; zeros past the
        plan's end), interpolated linearly between rows (exactly the rows at whole steps)."""
        phases = np.asarray(phases, dtype=np.float64)
        if phases.size and float(phases.min()) < 0.0:
            raise ValueError(f"phases must be >= 0, got {float(phases.min())}")
        k = np.minimum(np.floor(phases).astype(np.int64), len(self.plan))
        f = np.where(k < len(self.plan), phases - k, 0.0)[:, None]
        rows = self._padded_plan
        out: NDArray[np.float64] = (1.0 - f) * rows[k] + f * rows[k + 1]
        return out

    def pose_error(
        self, t: float, pos: NDArray[np.float64], quat: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The planned pose at phase ``t`` minus the measured one: position [3] (m) and the
        rotation vector [3] (rad, base frame) that turns the measured orientation into it."""
        p, r = self.planned_pose(t)
        e_pos = p - np.asarray(pos, dtype=np.float64)
        e_rot = matrix_to_rotvec(r @ quat_to_matrix(quat).T)
        return e_pos, e_rot

    def correction(
        self, t: float, pos: NDArray[np.float64], quat: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """[6] the twist that pulls the hand back to the planned pose of phase ``t``: ``gain``
        × the error while the plan moves; from its rest on (:attr:`motion_steps`), ``gain`` ×
        the error up to the goal's tolerance plus ``settle_gain`` × the rest of it (see
        :class:`Tracking`)."""
        e_pos, e_rot = self.pose_error(t, pos, quat)
        g = self.tracking
        if t < self.motion_steps:
            out = np.concatenate((g.gain * e_pos, g.gain * e_rot))
        else:
            out = np.concatenate(
                (self._settling(e_pos, g.goal_tolerance), self._settling(e_rot, g.goal_angle))
            )
        for sl, cap in ((slice(0, 3), g.max_linear), (slice(3, 6), g.max_angular)):
            n = float(np.linalg.norm(out[sl]))
            if n > cap:
                out[sl] *= cap / n
        return out

    def _settling(self, error: NDArray[np.float64], tolerance: float) -> NDArray[np.float64]:
        """[3] the settling pull for a position or rotation ``error`` [3]: continuous, ``gain``
        up to ``tolerance`` and ``settle_gain`` beyond it."""
        g = self.tracking
        size = float(np.linalg.norm(error))
        if size <= tolerance:
            near: NDArray[np.float64] = g.gain * error
            return near
        speed = g.gain * tolerance + g.settle_gain * (size - tolerance)
        far: NDArray[np.float64] = error * (speed / size)
        return far

    def window(
        self, t: float, pos: NDArray[np.float64], quat: NDArray[np.float64], h: int
    ) -> NDArray[np.float64]:
        """[h, 6] the reference from phase ``t`` (≥ 0): planned twists ``t..t+h−1`` (zeros
        past the plan's end) plus the pull back to the path."""
        out = self.planned_twists(t + np.arange(h, dtype=np.float64))
        out += self.correction(t, pos, quat)[None, :]
        return out

    def arrived(
        self, t: int, pos: NDArray[np.float64], quat: NDArray[np.float64], speed: float
    ) -> bool:
        """The plan has come to rest by step ``t`` and the hand is at its goal pose, still."""
        if t < self.motion_steps:
            return False
        g = self.tracking
        e_pos = self.goal_pos - np.asarray(pos, dtype=np.float64)
        e_rot = matrix_to_rotvec(self.rot[-1] @ quat_to_matrix(quat).T)
        return (
            float(np.linalg.norm(e_pos)) <= g.goal_tolerance
            and float(np.linalg.norm(e_rot)) <= g.goal_angle
            and speed <= g.still
        )


ANGULAR_LENGTH = 0.1
"""m per rad: how a rotation is weighed against a translation in :func:`plan_progress`
(a turn of 0.1 rad counts as much as 1 cm, about the distance the grasped objects' edges move)."""


REST_SPEED = 1e-3
"""m/s (rotations weighed as in :func:`plan_progress`): a planned twist slower than this is the
plan at rest, which a command cannot fall behind."""


_PROGRESS_WEIGHTS = np.array([1.0, 1.0, 1.0, ANGULAR_LENGTH, ANGULAR_LENGTH, ANGULAR_LENGTH]) ** 2


def plan_progress(
    command: NDArray[np.float64], pull: NDArray[np.float64], planned: NDArray[np.float64]
) -> float:
    """The fraction of the planned twist ``planned`` [6] that the twist ``command`` [6]
    executes once the pull back to the path ``pull`` [6] is taken out: the projection of
    ``command − pull`` on ``planned``, with rotations weighed by :data:`ANGULAR_LENGTH`, clipped
    to [0, 1]; 1 where the plan is (all but) at rest, slower than :data:`REST_SPEED`."""
    w = _PROGRESS_WEIGHTS
    v = np.asarray(planned, dtype=np.float64)
    norm = float(np.sum(w * v * v))
    if norm < REST_SPEED**2:
        return 1.0
    along = float(np.sum(w * (np.asarray(command) - np.asarray(pull)) * v)) / norm
    return min(max(along, 0.0), 1.0)


def feasible_pace(plan: NDArray[np.float64], lower: ArrayLike, upper: ArrayLike) -> float:
    """The fastest uniform pace (plan steps per control step, at most 1) at which ``plan``
    [T, 6] (from rest) changes by no more than the per-step bounds ``lower`` [6] < 0 <
    ``upper`` [6] (m/s, rad/s per control step).

    Replayed at pace ``s``, a plan's twists scale by ``s`` and their changes per control step by
    ``s²`` (time scaling), so a plan that accelerates harder than a controller's bounds allow
    is followed on its own path at ``sqrt(bound / change)`` of its speed: all of it, so the
    translation and the rotation stay together. Followed at its own pace, the bounded hand
    would fall behind in the parts it cannot accelerate as planned, catch up later and brake
    too late at the end."""
    rows = np.asarray(plan, dtype=np.float64)
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != 6 or lo.shape != (6,) or hi.shape != (6,):
        raise ValueError(
            f"plan must be [T, 6] and the bounds [6], got {rows.shape}, {lo.shape}, {hi.shape}"
        )
    if not (np.all(lo < 0.0) and np.all(hi > 0.0)):
        raise ValueError(f"the bounds must be lower < 0 < upper, got {lo}, {hi}")
    if rows.size == 0:
        return 1.0
    # The first row counts as a change from rest too, although a clock at pace s asks for s (not
    # s²) of it in its first step: the projection onto the bounds takes up that one step's excess,
    # where a pace set by it would slow the whole plan for it.
    change = np.diff(rows, axis=0, prepend=np.zeros((1, 6)))
    load = float(np.max(np.where(change > 0.0, change / hi, change / lo)))
    # A plan at its bounds to the last bit of rounding is within them.
    return 1.0 if load <= 1.0 + 1e-9 else 1.0 / math.sqrt(load)


class PlanClock:
    """A trajectory controller's phase along its plan, in control steps, and its rate.

    Starts at phase 0 at the plan's pace (1, or the :func:`feasible_pace` it is reset with).
    After every command it advances by the share of the planned twist the command executed
    (:func:`plan_progress`, the new rate), never by less than ``min_rate`` (or the pace, if
    slower) nor by more than the pace; ahead, the plan is replayed at a rate that climbs back
    to the pace by at most ``ramp`` per step (:meth:`schedule`). A hand slowed along its path
    finds the rest of the plan waiting for it, and resumes the plan's pace at about the plan's
    own accelerations.

    Args:
        min_rate: slowest rate, plan steps per control step: 0.5 lets a plan take at most twice
            its own time, which the runner's time limit leaves room for.
        ramp: largest rise of the rate per control step (0.05: from half pace back to full
            in 10 steps, 0.5 s at 20 Hz; chosen on the training objects, docs/results.md).
    """

    def __init__(self, min_rate: float = 0.5, ramp: float = 0.05) -> None:
        if not 0.0 < min_rate <= 1.0:
            raise ValueError(f"min_rate must be in (0, 1], got {min_rate}")
        if not ramp > 0.0:
            raise ValueError(f"ramp must be > 0, got {ramp}")
        self.min_rate = float(min_rate)
        self.ramp = float(ramp)
        self.phase = 0.0
        """Plan steps executed so far (fractional)."""
        self.pace = 1.0
        """The fastest rate, plan steps per control step (:func:`feasible_pace`)."""
        self.rate = 1.0
        """Plan steps executed by the last command."""

    def reset(self, pace: float = 1.0) -> None:
        """Back to the start of the plan, at ``pace`` (in (0, 1]; :func:`feasible_pace`)."""
        if not 0.0 < pace <= 1.0:
            raise ValueError(f"pace must be in (0, 1], got {pace}")
        self.phase = 0.0
        self.pace = float(pace)
        self.rate = self.pace

    def schedule(self, h: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The next ``h`` steps: the phases [h] they start from and their rates [h]. Rate
        ``j`` is ``min(pace, rate + (j+1)·ramp)``, phase ``j`` the current phase plus the rates
        before it; the reference twist of step ``j`` is rate ``j`` × the plan at phase ``j``."""
        steps = np.arange(1, h + 1, dtype=np.float64)
        rates = np.minimum(self.pace, self.rate + self.ramp * steps)
        phases = self.phase + np.concatenate(([0.0], np.cumsum(rates[:-1])))
        return phases, rates

    def advance(self, rate: float) -> None:
        """Move on by ``rate`` plan steps (clipped to [min(``min_rate``, pace), pace]), the new
        rate."""
        self.rate = min(max(float(rate), min(self.min_rate, self.pace)), self.pace)
        self.phase += self.rate


__all__ = [
    "ANGULAR_LENGTH",
    "REST_SPEED",
    "PathReference",
    "PlanClock",
    "Tracking",
    "feasible_pace",
    "matrix_to_rotvec",
    "motion_steps",
    "plan_progress",
    "quat_to_matrix",
    "rotvec_to_matrix",
]
