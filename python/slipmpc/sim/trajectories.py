"""Reference Cartesian velocity trajectories: profiles, the paper's task motions, random motions.

All trajectories are TCP twists ``[v_x, v_y, v_z, ω_x, ω_y, ω_z]`` in the robot base frame
(m/s, rad/s), sampled at the control rate: row ``k`` is the twist to be reached at the
*end* of control period ``k`` (the environment ramps linearly from row ``k−1`` to row
``k`` over the period), so the piecewise-linear command reproduces the profile. A few zero
rows (``hold``) are appended so the object's behaviour after the stop is observed.

Velocity profiles (``s(τ)`` is the normalised path position, τ = t / T):

* ``trapezoid``: constant acceleration for ``accel_time``, cruise at ``v_max``, symmetric
  deceleration (triangular if the path is too short to reach ``v_max``). The public code's
  values are the default, as path speed: ``v_max = 0.4`` m/s, ``accel_time = 0.4375`` s
  (0.91 m/s²). Read as 0.4 m/s along the base x axis instead, the paper's TM-1 line from
  (0.4, −0.3) to (0.1, 0.25) would run at 0.835 m/s, and a Panda cannot: it passes 0.21 m from
  the base axis, where joint 2 would need 2.4–3.1 rad/s against its 2.175 rad/s limit. At
  0.4 m/s every built-in motion and profile stays within 91 % of every joint's speed limit at
  the default and the novel poses (``slipmpc sim-check``).
* ``cubic``: cubic position polynomial ``s = 3τ² − 2τ³`` (parabolic velocity).
* ``quintic``: quintic position polynomial ``s = 10τ³ − 15τ⁴ + 6τ⁵`` (quartic velocity).

``cubic`` and ``quintic`` take the trapezoid's duration for the same path, so the three
profiles cover the same path in the same time with different acceleration shapes.

Task motions between ``start`` and ``goal`` TCP positions (m):

* ``tm1``: straight line in the horizontal plane.
* ``tm2``: the same line while the wrist yaws by ``yaw`` (default π/2) in sync.
* ``tm3``: in the vertical plane through start and goal: up to an apex ``lift`` (default
  0.15 m) above the midpoint, then down to the goal; two profiled segments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from slipmpc.values import is_real

PROFILES: tuple[str, ...] = ("trapezoid", "cubic", "quintic")
MOTIONS: tuple[str, ...] = ("tm1", "tm2", "tm3")
DEFAULT_START: tuple[float, float, float] = (0.4, -0.3, 0.3)
DEFAULT_GOAL: tuple[float, float, float] = (0.1, 0.25, 0.3)
NOVEL_START: tuple[float, float, float] = (0.3, 0.4, 0.3)
NOVEL_GOAL: tuple[float, float, float] = (0.15, -0.2, 0.3)
POSE_SETS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "default": (DEFAULT_START, DEFAULT_GOAL),
    "novel": (NOVEL_START, NOVEL_GOAL),
}
V_MAX = 0.4  # m/s, path speed
ACCEL_TIME = 0.4375  # s
CONTROL_DT = 0.05  # s
#: Largest wrist yaw rate of the random motions, rad/s.
MAX_RANDOM_YAW_RATE = 1.5

#: Workspace (TCP position, base frame, m) for random motions: (low, high) per axis.
WORKSPACE: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
    (0.25, 0.6),
    (-0.4, 0.4),
    (0.3, 0.45),
)


#: The arm's reach for a top grasp (TCP positions, base frame): at most this far from the base
#: axis horizontally (m) ...
REACH_RADIUS = 0.85
#: ... and within these heights (m). A necessary condition, checked before anything is built
#: from a position; the inverse kinematics then decides (a top grasp reaches about 0.3–0.75 m
#: from the base axis at heights 0.1–0.45 m, closer in higher up).
REACH_HEIGHT = (0.0, 0.9)

#: Longest motion a reference may take (s), its final hold aside: 10 min.
MAX_MOTION_DURATION = 600.0

#: Shortest path a reference may have (m): below it the start is on the goal, a trial with
#: nothing to carry (and, for TM-2, a wrist turn with no path to time it by).
MIN_PATH_LENGTH = 0.001


class TrajectoryError(ValueError):
    """Invalid profile/motion name or trajectory parameter."""


@dataclass(frozen=True)
class TrapezoidParams:
    """Trapezoid limits: peak speed ``v_max`` (m/s) and acceleration time ``accel_time`` (s)."""

    v_max: float = V_MAX
    accel_time: float = ACCEL_TIME

    def __post_init__(self) -> None:
        # No upper bounds: reference_twists bounds the duration they make (and the arm's
        # Cartesian limits the speed a controller may command).
        for key in ("v_max", "accel_time"):
            v = getattr(self, key)
            if not (is_real(v) and math.isfinite(v) and v > 0.0):
                raise TrajectoryError(
                    f"TrapezoidParams.{key} must be a finite number > 0, got {v!r}"
                )
            object.__setattr__(self, key, float(v))


def _check_name(kind: str, value: str, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value.lower() not in allowed:
        raise TrajectoryError(f"unknown {kind} {value!r}; valid {kind}s: {list(allowed)}")
    return value.lower()


def _check_vec3(name: str, v: object) -> NDArray[np.float64]:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):  # an int beyond float range overflows
        raise TrajectoryError(f"{name} must be 3 numbers (x, y, z) in m, got {v!r}") from None
    if a.shape != (3,):
        raise TrajectoryError(f"{name} must have shape (3,) (x, y, z) in m, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise TrajectoryError(f"{name} must be finite, got {a.tolist()}")
    return a


def check_position(name: str, v: object) -> NDArray[np.float64]:
    """``v`` as a TCP position [3] (m) within the arm's reach (:data:`REACH_RADIUS`,
    :data:`REACH_HEIGHT`); checked before anything is built from it, so that an absurd value
    (1e15 m) is an error, not an allocation of its path.

    Raises:
        TrajectoryError: not 3 finite numbers, or beyond the reach (the message gives it).
    """
    a = _check_vec3(name, v)
    r = math.hypot(float(a[0]), float(a[1]))
    lo, hi = REACH_HEIGHT
    if r > REACH_RADIUS or not lo <= a[2] <= hi:
        raise TrajectoryError(
            f"{name} ({a[0]:.6g}, {a[1]:.6g}, {a[2]:.6g}) m is beyond the arm's reach: a top "
            f"grasp reaches TCP positions at most {REACH_RADIUS} m from the base axis (here "
            f"{r:.6g} m) at heights {lo} to {hi} m (here {a[2]:.6g} m), e.g. the default start "
            f"{','.join(f'{c:g}' for c in DEFAULT_START)}"
        )
    return a


def trapezoid_duration(distance: float, params: TrapezoidParams) -> float:
    """Duration (s) of a trapezoid covering ``distance`` (m) under ``params``."""
    d_acc = params.v_max * params.accel_time  # distance of accel + decel phases together
    if distance >= d_acc:
        return 2.0 * params.accel_time + (distance - d_acc) / params.v_max
    # triangular: same acceleration, lower peak
    acc = params.v_max / params.accel_time
    return 2.0 * math.sqrt(distance / acc)


def normalised_speed(
    profile: str, t: NDArray[np.float64], duration: float, distance: float, params: TrapezoidParams
) -> NDArray[np.float64]:
    """ṡ(t) (1/s) of a unit path traversed in ``duration`` s; zero outside [0, duration].

    For the trapezoid, ``distance`` (m) and ``params`` fix the acceleration phases.
    """
    profile = _check_name("profile", profile, PROFILES)
    tt = np.clip(np.asarray(t, dtype=np.float64), 0.0, duration)
    if profile == "cubic":
        tau = tt / duration
        return 6.0 * tau * (1.0 - tau) / duration
    if profile == "quintic":
        tau = tt / duration
        return 30.0 * tau**2 * (1.0 - tau) ** 2 / duration
    if distance <= 0.0:
        return np.zeros_like(tt)
    acc = params.v_max / params.accel_time
    ta = min(params.accel_time, duration / 2.0)
    if duration > trapezoid_duration(distance, params) * (1.0 + 1e-9):
        # Stretched beyond its natural length (a segment shorter than the 4-step floor): the
        # limits' acceleration would cover too much ground, so lower it until the path ends
        # at the goal. Natural-length segments keep the limits' acceleration exactly.
        acc = distance / (ta * (duration - ta))
    v = np.minimum(np.minimum(acc * tt, acc * ta), acc * (duration - tt))
    out: NDArray[np.float64] = np.maximum(v, 0.0) / distance
    return out


@dataclass(frozen=True)
class _Segment:
    dpos: NDArray[np.float64]  # m
    dyaw: float  # rad
    duration: float  # s
    # Stretched to the shortest allowed duration: sampled at so few steps that the profile's
    # discrete sum misses its integral, so the samples are rescaled to reach the goal.
    floored: bool = False


def _segments_twists(
    segments: list[_Segment], profile: str, params: TrapezoidParams, dt: float, hold: float
) -> NDArray[np.float64]:
    rows: list[NDArray[np.float64]] = []
    for seg in segments:
        dist = float(np.linalg.norm(seg.dpos))
        n = max(1, math.ceil(seg.duration / dt - 1e-9))
        t = (np.arange(n, dtype=np.float64) + 1.0) * dt
        sdot = normalised_speed(profile, t, seg.duration, dist, params)
        if seg.floored and sdot.sum() > 0.0:
            # The executed path is the ramped commands' integral, Σ ṡ·dt (ṡ ends at 0).
            sdot = sdot / (sdot.sum() * dt)
        tw = np.zeros((n, 6))
        tw[:, :3] = sdot[:, None] * seg.dpos[None, :]
        tw[:, 5] = sdot * seg.dyaw
        rows.append(tw)
    rows.append(np.zeros((max(0, round(hold / dt)), 6)))
    return np.concatenate(rows, axis=0)


def reference_twists(
    motion: str = "tm1",
    profile: str = "trapezoid",
    start: object = DEFAULT_START,
    goal: object = DEFAULT_GOAL,
    *,
    params: TrapezoidParams | None = None,
    time_stretch: float = 1.0,
    yaw: float = math.pi / 2,
    lift: float = 0.15,
    dt: float = CONTROL_DT,
    hold: float = 0.5,
) -> NDArray[np.float64]:
    """The paper's reference trajectory as twists, shape [T, 6] (m/s, rad/s, base frame).

    Args:
        motion: ``tm1`` | ``tm2`` | ``tm3``.
        profile: ``trapezoid`` | ``cubic`` | ``quintic``.
        start, goal: TCP positions (m), shape [3].
        params: trapezoid limits (default: the public code's 0.4 m/s, 0.4375 s).
        time_stretch: 0.2..100; the same path executed ``time_stretch`` times slower
            (velocities / k, accelerations / k²).
        yaw: wrist yaw rotation of ``tm2`` (rad).
        lift: apex height of ``tm3`` above the start/goal midpoint (m).
        dt: control period (s).
        hold: zero-twist time appended at the end (s).

    Raises:
        TrajectoryError: unknown motion/profile (lists the valid ones) or bad parameters.
    """
    motion = _check_name("motion", motion, MOTIONS)
    profile = _check_name("profile", profile, PROFILES)
    p0 = check_position("start", start)
    p1 = check_position("goal", goal)
    for key, val, lo, hi in (
        ("time_stretch", time_stretch, 0.2, 100.0),  # beyond: hours-long plans, GBs of twists
        ("dt", dt, 1e-4, 1.0),
        ("hold", hold, 0.0, 600.0),
        ("lift", lift, 0.0, math.inf),  # the apex of tm3 lies above the start/goal midpoint
    ):
        if not (is_real(val) and math.isfinite(val) and lo <= val <= hi):
            within = f">= {lo}" if hi == math.inf else f"in [{lo}, {hi}]"
            raise TrajectoryError(f"{key} must be a finite number {within}, got {val!r}")
    if not (is_real(yaw) and math.isfinite(yaw) and abs(yaw) <= 2.0 * math.pi):
        raise TrajectoryError(f"yaw must be a finite angle in [-2π, 2π] rad, got {yaw!r}")
    if params is not None and not isinstance(params, TrapezoidParams):
        raise TrajectoryError(f"params must be a TrapezoidParams or None, got {params!r}")
    yaw, lift = float(yaw), float(lift)
    base = params or TrapezoidParams()
    k = float(time_stretch)
    prm = TrapezoidParams(v_max=base.v_max / k, accel_time=base.accel_time * k)
    if motion in ("tm1", "tm2"):
        d = p1 - p0
        segs = [_Segment(d, yaw if motion == "tm2" else 0.0, 0.0)]
    else:
        apex = 0.5 * (p0 + p1) + np.array([0.0, 0.0, lift])
        segs = [_Segment(apex - p0, 0.0, 0.0), _Segment(p1 - apex, 0.0, 0.0)]
    length = sum(float(np.linalg.norm(s.dpos)) for s in segs)
    if length < MIN_PATH_LENGTH:
        raise TrajectoryError(
            f"{motion.upper().replace('TM', 'TM-')}'s path from start to goal is "
            f"{length * 1e3:.3g} mm long: a reference must carry the object at least "
            f"{MIN_PATH_LENGTH * 1e3:g} mm (give a goal "
            f"further from the start{', or a lift > 0' if motion == 'tm3' else ''})"
        )
    floor = 4 * dt
    natural = [trapezoid_duration(float(np.linalg.norm(s.dpos)), prm) for s in segs]
    if sum(natural) > MAX_MOTION_DURATION:  # before any of it is allocated
        raise TrajectoryError(
            f"the reference would take {sum(natural):.4g} s; at most {MAX_MOTION_DURATION:g} s "
            f"(its pace is set by params' v_max {prm.v_max:.4g} m/s and accel_time "
            f"{prm.accel_time:.4g} s, after time_stretch)"
        )
    segs = [
        _Segment(s.dpos, s.dyaw, max(d, floor), floored=d < floor)
        for s, d in zip(segs, natural, strict=True)
    ]
    return _segments_twists(segs, profile, prm, dt, hold)


def _check_random_motion_args(rng: object, start: object, dt: float) -> NDArray[np.float64]:
    if not isinstance(rng, np.random.Generator):
        raise TrajectoryError(
            f"rng must be a numpy.random.Generator (numpy.random.default_rng(seed)), got {rng!r}"
        )
    if not (is_real(dt) and 1e-4 <= dt <= 1.0):
        raise TrajectoryError(f"dt must be a finite number in [0.0001, 1] s, got {dt!r}")
    return check_position("start", start)


def random_trapezoid_motion(
    rng: np.random.Generator, start: NDArray[np.float64], dt: float = CONTROL_DT
) -> tuple[NDArray[np.float64], dict[str, object]]:
    """An "automatic" motion: random task motion and goal, randomised trapezoid limits.

    Peak path speed ``v_max`` ~ U(0.2, 0.7) m/s and acceleration ~ U(0.5, 3.0) m/s²
    (``accel_time = v_max / acceleration``), around the default 0.4 m/s, 0.91 m/s², up to the
    accelerations that make objects slip.

    Returns:
        twists [T, 6] and a dict describing the draw (for HDF5 attributes).
    """
    start = _check_random_motion_args(rng, start, dt)
    motion = str(rng.choice(MOTIONS))
    goal = _random_point(rng, start, min_dist=0.2)
    v_max = float(rng.uniform(0.2, 0.7))
    acc = float(rng.uniform(0.5, 3.0))
    params = TrapezoidParams(v_max=v_max, accel_time=v_max / acc)
    yaw = float(rng.uniform(-math.pi / 2, math.pi / 2))
    lift = float(rng.uniform(0.05, 0.15))
    tw = reference_twists(
        motion, "trapezoid", start, goal, params=params, yaw=yaw, lift=lift, dt=dt
    )
    peak_w = float(np.max(np.abs(tw[:, 5])))
    if peak_w > MAX_RANDOM_YAW_RATE:  # keep the wrist within a comfortable rate
        yaw *= MAX_RANDOM_YAW_RATE / peak_w
        tw = reference_twists(
            motion, "trapezoid", start, goal, params=params, yaw=yaw, lift=lift, dt=dt
        )
    info: dict[str, object] = {
        "motion_kind": "trapezoid",
        "motion": motion,
        "goal": goal,
        "v_max": params.v_max,
        "accel_time": params.accel_time,
        # What was executed: the yaw turns only tm2, the lift shapes only tm3 (the draws
        # were recorded for every motion, claiming rotations that never happened).
        "yaw": yaw if motion == "tm2" else 0.0,
        "lift": lift if motion == "tm3" else 0.0,
    }
    return tw, info


def random_smooth_motion(
    rng: np.random.Generator, start: NDArray[np.float64], dt: float = CONTROL_DT
) -> tuple[NDArray[np.float64], dict[str, object]]:
    """A "kinaesthetic"-like motion: 2–4 minimum-jerk segments through random waypoints,
    each with a random duration (fast and slow moves) and a random yaw change.

    Returns:
        twists [T, 6] and a dict describing the draw.
    """
    start = _check_random_motion_args(rng, start, dt)
    n_seg = int(rng.integers(2, 5))
    segs = []
    p = start
    for _ in range(n_seg):
        q = _random_point(rng, p, min_dist=0.08)
        dist = float(np.linalg.norm(q - p))
        speed = float(rng.uniform(0.1, 0.5))  # mean speed m/s
        dyaw = float(rng.uniform(-0.8, 0.8))
        # quintic peak rate = 1.875 × mean rate; respect the yaw-rate cap
        dur = max(dist / speed, 0.3, 1.875 * abs(dyaw) / MAX_RANDOM_YAW_RATE)
        segs.append(_Segment(q - p, dyaw, dur))
        p = q
    tw = _segments_twists(segs, "quintic", TrapezoidParams(), dt, hold=0.5)
    return tw, {"motion_kind": "smooth", "motion": "random", "segments": n_seg, "goal": p}


def _random_point(
    rng: np.random.Generator, frm: NDArray[np.float64], min_dist: float
) -> NDArray[np.float64]:
    lo = np.array([w[0] for w in WORKSPACE])
    hi = np.array([w[1] for w in WORKSPACE])
    for _ in range(100):
        q = rng.uniform(lo, hi)
        if np.linalg.norm(q - frm) >= min_dist:
            return q
    return rng.uniform(lo, hi)
