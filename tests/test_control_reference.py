"""The plan's path at fractional phases, the progress a command makes along it, and the clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slipmpc.control.reference import (
    ANGULAR_LENGTH,
    REST_SPEED,
    PathReference,
    PlanClock,
    feasible_pace,
    matrix_to_rotvec,
    plan_progress,
    quat_to_matrix,
)

START_POS = np.array([0.4, -0.2, 0.3])
START_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def _path() -> PathReference:
    rng = np.random.default_rng(0)
    plan = np.vstack((rng.normal(0.0, 0.2, (8, 6)), np.zeros((4, 6))))
    return PathReference(plan, START_POS, START_QUAT, 0.05)


def test_planned_twists_are_the_rows_at_whole_phases_and_interpolate_between() -> None:
    path = _path()
    np.testing.assert_array_equal(
        path.planned_twists(np.arange(3.0, 13.0)), [*path.plan[3:12], np.zeros(6)]
    )
    half = path.planned_twists(np.array([2.5, 7.25, 11.5, 12.0, 30.0]))
    np.testing.assert_allclose(half[0], 0.5 * (path.plan[2] + path.plan[3]))
    np.testing.assert_allclose(half[1], 0.75 * path.plan[7] + 0.25 * path.plan[8])
    assert np.all(half[2:] == 0.0)  # the last row ramps to the rest past the plan's end
    with pytest.raises(ValueError, match=">= 0"):
        path.planned_twists(np.array([-0.5]))


def test_window_at_a_whole_step_is_the_rows_plus_the_pull() -> None:
    path = _path()
    pos, quat = START_POS + 0.01, START_QUAT
    w = path.window(3, pos, quat, 10)  # rows 3..11 of the 12, then the plan's rest
    rows = np.vstack((path.plan[3:], np.zeros((1, 6))))
    np.testing.assert_array_equal(w, rows + path.correction(3, pos, quat)[None, :])


def test_planned_pose_is_exact_at_whole_steps_and_turns_at_a_constant_rate_between() -> None:
    path = _path()
    for k in (0, 4, 12):
        p, r = path.planned_pose(float(k))
        np.testing.assert_array_equal(p, path.pos[k])
        np.testing.assert_array_equal(r, path.rot[k])
    p, r = path.planned_pose(4.5)
    np.testing.assert_allclose(p, 0.5 * (path.pos[4] + path.pos[5]))
    whole = matrix_to_rotvec(path.rot[5] @ path.rot[4].T)
    np.testing.assert_allclose(matrix_to_rotvec(r @ path.rot[4].T), 0.5 * whole, atol=1e-12)
    p, r = path.planned_pose(99.0)  # clipped to the goal
    np.testing.assert_array_equal(p, path.goal_pos)
    # the pull at a half step points at the half-step pose
    pull = path.correction(4.5, path.pos[4], quat_rot(path.rot[4]))
    assert np.dot(pull[:3], path.pos[5] - path.pos[4]) > 0.0


def quat_rot(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (w > 0 branch, enough for these small turns)."""
    w = math.sqrt(max(1.0 + float(np.trace(r)), 1e-12)) / 2.0
    q = np.array(
        [
            w,
            (r[2, 1] - r[1, 2]) / (4 * w),
            (r[0, 2] - r[2, 0]) / (4 * w),
            (r[1, 0] - r[0, 1]) / (4 * w),
        ]
    )
    np.testing.assert_allclose(quat_to_matrix(q), r, atol=1e-9)
    return q


def test_plan_progress_is_the_share_of_the_planned_twist_executed() -> None:
    planned = np.array([0.2, 0.0, 0.0, 0.0, 0.0, 1.0])
    pull = np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.0])
    assert plan_progress(planned + pull, pull, planned) == pytest.approx(1.0)
    assert plan_progress(0.4 * planned + pull, pull, planned) == pytest.approx(0.4)
    assert plan_progress(-planned, pull, planned) == 0.0
    assert plan_progress(3.0 * planned, pull, planned) == 1.0
    # a sideways bend (orthogonal to the plan in the weighted metric) makes no progress
    w = np.array([1, 1, 1, ANGULAR_LENGTH, ANGULAR_LENGTH, ANGULAR_LENGTH]) ** 2
    side = np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0])
    assert float(np.sum(w * side * planned)) == 0.0
    assert plan_progress(side + pull, pull, planned) == 0.0
    # rotations count by ANGULAR_LENGTH: a turn at the planned rate with no translation
    turn = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    share = (ANGULAR_LENGTH**2) / (0.2**2 + ANGULAR_LENGTH**2)
    assert plan_progress(turn, np.zeros(6), planned) == pytest.approx(share)
    # a plan at rest cannot be fallen behind
    rest = np.full(6, 0.1 * REST_SPEED)
    assert plan_progress(np.zeros(6), np.zeros(6), rest) == 1.0


def test_plan_clock_schedules_a_gradual_return_to_the_plans_pace() -> None:
    clock = PlanClock(min_rate=0.5, ramp=0.1)
    phases, rates = clock.schedule(4)
    np.testing.assert_array_equal(rates, np.ones(4))
    np.testing.assert_array_equal(phases, [0.0, 1.0, 2.0, 3.0])
    clock.advance(0.2)  # below the slowest rate
    assert (clock.phase, clock.rate) == (0.5, 0.5)
    phases, rates = clock.schedule(7)
    np.testing.assert_allclose(rates, [0.6, 0.7, 0.8, 0.9, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(phases, [0.5, 1.1, 1.8, 2.6, 3.5, 4.5, 5.5])
    clock.advance(1.7)
    assert (clock.phase, clock.rate) == (1.5, 1.0)
    clock.reset()
    assert (clock.phase, clock.rate) == (0.0, 1.0)
    for bad in ({"min_rate": 0.0}, {"min_rate": 1.5}, {"ramp": 0.0}, {"ramp": -1.0}):
        with pytest.raises(ValueError, match="must be"):
            PlanClock(**bad)


def test_plan_clock_at_a_slower_pace_never_runs_faster_than_it() -> None:
    clock = PlanClock(min_rate=0.5, ramp=0.1)
    clock.reset(0.7)
    assert (clock.phase, clock.pace, clock.rate) == (0.0, 0.7, 0.7)
    phases, rates = clock.schedule(3)
    np.testing.assert_allclose(rates, [0.7, 0.7, 0.7])
    np.testing.assert_allclose(phases, [0.0, 0.7, 1.4])
    clock.advance(1.0)  # a command ahead of the pace moves the clock by the pace only
    assert clock.rate == pytest.approx(0.7)
    clock.advance(0.1)
    assert clock.rate == 0.5
    clock.reset(0.3)  # slower than the slowest rate: the pace is the floor too
    clock.advance(0.1)
    assert (clock.phase, clock.rate) == (0.3, 0.3)
    for bad in (0.0, -0.5, 1.2, math.nan):
        with pytest.raises(ValueError, match="pace must be in"):
            clock.reset(bad)


BOUND = np.array([0.05, 0.05, 0.05, 0.4 / 3, 0.4 / 3, 0.4 / 3])


def _ramp_plan(linear: float, angular: float, steps: int = 10) -> np.ndarray:
    """A plan that ramps v_x by ``linear`` and ω_z by ``angular`` per step, then back down."""
    k = np.concatenate((np.arange(1, steps + 1), np.arange(steps - 1, -1, -1)))
    plan = np.zeros((len(k) + 3, 6))
    plan[: len(k), 0] = linear * k
    plan[: len(k), 5] = -angular * k
    return plan


def test_feasible_pace_is_one_for_a_plan_within_the_bounds() -> None:
    assert feasible_pace(_ramp_plan(0.05, 0.1), -BOUND, BOUND) == 1.0
    assert feasible_pace(np.zeros((5, 6)), -BOUND, BOUND) == 1.0
    assert feasible_pace(np.zeros((0, 6)), -BOUND, BOUND) == 1.0


def test_feasible_pace_slows_a_plan_by_the_root_of_its_excess() -> None:
    """ω_z ramps at 4× its bound: at pace 1/2 the changes shrink by 1/4."""
    plan = _ramp_plan(0.02, 4 * BOUND[5])
    assert feasible_pace(plan, -BOUND, BOUND) == pytest.approx(0.5)
    lower = -BOUND.copy()
    lower[5] = -4 * BOUND[5]  # the decreasing ω_z has room; its rise back to 0 does not
    assert feasible_pace(plan, lower, BOUND) == pytest.approx(0.5)
    upper = BOUND.copy()
    upper[5] = 4 * BOUND[5]
    assert feasible_pace(plan, -4 * BOUND, upper) == 1.0


def test_a_plan_replayed_at_its_feasible_pace_changes_within_the_bounds() -> None:
    """The clock's schedule at the feasible pace: every change between consecutive reference
    rows is within the bounds (the first, from rest, is ``pace × row 0``)."""
    plan = _ramp_plan(0.09, 0.3, steps=6)
    pace = feasible_pace(plan, -BOUND, BOUND)
    assert 0.5 < pace < 0.8
    path = PathReference(plan, START_POS, START_QUAT, 0.05)
    clock = PlanClock()
    clock.reset(pace)
    phases, rates = clock.schedule(40)
    reference = rates[:, None] * path.planned_twists(phases)
    change = np.abs(np.diff(reference, axis=0))
    assert np.all(change <= BOUND + 1e-12)
    assert np.max(change[:, 5] / BOUND[5]) == pytest.approx(1.0)  # no slower than it must be
    np.testing.assert_allclose(reference[-1], 0.0)  # the plan ends, at rest


def test_feasible_pace_refuses_bad_shapes_and_bounds() -> None:
    with pytest.raises(ValueError, match=r"plan must be \[T, 6\]"):
        feasible_pace(np.zeros((4, 3)), -BOUND, BOUND)
    with pytest.raises(ValueError, match=r"bounds \[6\]"):
        feasible_pace(np.zeros((4, 6)), -BOUND[:3], BOUND)
    with pytest.raises(ValueError, match="lower < 0 < upper"):
        feasible_pace(np.zeros((4, 6)), BOUND, BOUND)


def test_the_pull_is_stronger_once_the_plan_has_come_to_rest() -> None:
    """Moving, the plan's twists carry the hand and the pull is gentle; at rest the pull alone
    brings it to the goal, at the settling gain (both saturate at the same caps)."""
    path = _path()
    tracking = path.tracking
    assert tracking.settle_gain > tracking.gain
    tol = tracking.goal_tolerance
    off = np.array([2.0 * tol, 0.0, 0.0])
    rest = path.motion_steps
    moving = path.correction(rest - 0.5, path.planned_pose(rest - 0.5)[0] - off, START_QUAT)
    resting = path.correction(rest, path.planned_pose(rest)[0] - off, START_QUAT)
    np.testing.assert_allclose(moving[:3], tracking.gain * off, atol=1e-12)
    # gain up to the tolerance, the settling gain beyond: continuous at the tolerance
    want = tracking.gain * tol + tracking.settle_gain * tol
    np.testing.assert_allclose(resting[:3], [want, 0.0, 0.0], atol=1e-12)
    inside = path.correction(rest, path.planned_pose(rest)[0] - 0.5 * off, START_QUAT)
    np.testing.assert_allclose(inside[:3], tracking.gain * 0.5 * off, atol=1e-12)
    assert tracking.gain * tol == pytest.approx(tracking.still)  # enters the tolerance still
    far = path.correction(rest + 3, path.goal_pos - 10 * off, START_QUAT)
    assert float(np.linalg.norm(far[:3])) == pytest.approx(tracking.max_linear)
    # rotations the same way, with the goal's angle as their tolerance
    e_rot = path.pose_error(rest, path.goal_pos, START_QUAT)[1]
    size, angle = float(np.linalg.norm(e_rot)), tracking.goal_angle
    speed = tracking.gain * angle + tracking.settle_gain * (size - angle)
    assert angle < size
    assert speed < tracking.max_angular
    np.testing.assert_allclose(resting[3:], e_rot * speed / size, rtol=1e-9)
