"""A Gymnasium environment: carry a packet in a tactile gripper to the goal without slip.

Importing this module registers (``pip install 'slipmpc[gym]'``):

================================  ===================================================
``slipmpc/Carry-v0``              the training objects, every motion and profile, twist action
``slipmpc/CarryTest-v0``          the three test objects (Table 1's), twist action
``slipmpc/CarryGrip-v0``          the training objects, twist + grip-force action (MHZ2 gripper)
================================  ===================================================

::

    import gymnasium as gym
    import slipmpc.gym  # registers the environments

    env = gym.make("slipmpc/Carry-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=0, options={"object": "Domino", "motion": "TM-2"})
    while True:
        action = obs["reference"][0]           # follow the plan (the open-loop policy)
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break

One step is one control period of :class:`~slipmpc.sim.env.SlipEnv` (50 ms, 20 Hz). An
episode starts with the packet grasped at the start pose (the grasp itself is not part of
it); the plan (``options`` or a draw from the environment's objects × motions × profiles)
gives the goal and the reference the observation carries. It ends (``terminated``) when the
packet is dropped, the arm aborts the motion (a Franka reflex: a joint or Cartesian limit),
or the hand rests at the goal after the plan is over; it is ``truncated`` at the runner's time
limit (the plan, then at least 2 s more).

Observation (a Dict of float32 Boxes):

* ``tactile`` [10, 48] N: the last ten frames of finger 0, oldest first (start-padded), per
  taxel (shear x, shear y, normal z): the slip models' tactile context;
* ``twist`` [6] (m/s, rad/s): the measured TCP twist, base frame;
* ``pose`` [7]: TCP position (m) and orientation quaternion (w, x, y, z), base frame;
* ``reference`` [10, 6] (m/s, rad/s): the plan's twists from the time step (zeros past its end)
  plus the pull back to its path, what open loop follows;
* ``goal`` [3] m: goal position minus TCP position.

The project's trajectory controllers follow the plan by their own clock instead (a hand they
slow finds the rest of the plan waiting): they act on the episode's history,
``make_controller("proactive").act(env.unwrapped.history)`` (:attr:`CarryEnv.history`, and
:attr:`CarryEnv.trial_info` for their ``reset``).

Action: the twist to reach at the end of the period, ``[v_x, v_y, v_z, ω_x, ω_y, ω_z]`` in
m/s and rad/s, each component within ±0.98 m/s / ±1.44 rad/s (the Panda's Cartesian speed
limits over √3, so no action is refused for speed); ``CarryGrip`` adds the grip force in N
per finger (6.8–47.6, the MHZ2-16D's range) as a seventh value. Actions outside
the box are clipped to it. With ``rate_limit`` (the default) the twist's change is limited as
libfranka's ``limitRate`` does, so that the acceleration (13 m/s², 25 rad/s²) and jerk (6500
m/s³, 12 500 rad/s³) limits are kept (with a 5 % margin); ``info["command"]`` is the twist
executed. Without it, an action that breaks them ends the episode with ``info["fault"]``.

Reward per step (:class:`RewardWeights`)::

    r = progress · (d_{t-1} − d_t) / d_0          progress towards the goal (sums to ≈ 1)
        − rotation · (θ*_t − θ*_{t-1})             slip: growth of the largest in-hand rotation
        − over_threshold · [|θ_t| > 6°]            each step beyond the paper's slip threshold
        − drop · [dropped] − fault · [aborted] − crush · [grip beyond the safe force, once]

with ``d_t`` the distance from the TCP to the goal after step ``t`` (m), ``θ_t`` the packet's
in-hand rotation about the grip axis (degrees) and ``θ*_t = max_{s≤t} |θ_s|``: over an episode
the slip terms sum to ``rotation · MOR + over_threshold · RTS``, the paper's two slip metrics
(MOR the largest rotation, RTS the steps beyond 6°), and the progress terms to about
``progress`` when the hand reaches the goal. ``info`` holds the
rotation, slide, slip, grip force, fault, the executed command and ``is_success`` (at the goal,
not dropped, never beyond 6°).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from slipmpc._core import MAX_ANGULAR_TWIST, MAX_LINEAR_TWIST, MAX_TACTILE
from slipmpc.contract import (
    CONTEXT,
    HORIZON,
    MAX_ANGULAR_ACCELERATION,
    MAX_ANGULAR_JERK,
    MAX_ANGULAR_SPEED,
    MAX_LINEAR_ACCELERATION,
    MAX_LINEAR_JERK,
    MAX_LINEAR_SPEED,
    SLIP_THRESHOLD_DEG,
    Observation,
)
from slipmpc.control.interface import History, TrialInfo
from slipmpc.control.reference import motion_steps
from slipmpc.eval.runner import FINISH_TIME_MIN, normalise_motion, normalise_profile
from slipmpc.sim.env import EnvConfig, SlipEnv
from slipmpc.sim.gripper import GripperParams
from slipmpc.sim.objects import ObjectSpec, get_object, resolve_objects
from slipmpc.sim.render import OverlayText, RenderConfig, SceneRenderer, TactileOverlay
from slipmpc.sim.trajectories import (
    DEFAULT_GOAL,
    DEFAULT_START,
    MOTIONS,
    PROFILES,
    reference_twists,
)
from slipmpc.values import is_real

ACTION_LINEAR = round(MAX_LINEAR_SPEED / math.sqrt(3.0) - 5e-3, 2)
"""m/s, the bound of each linear action component (0.98: any action keeps |v| ≤ 1.7 m/s)."""
ACTION_ANGULAR = round(MAX_ANGULAR_SPEED / math.sqrt(3.0) - 5e-3, 2)
"""rad/s, the bound of each angular action component (1.44: |ω| ≤ 2.5 rad/s)."""
RATE_MARGIN = 0.95
"""The share of the acceleration and jerk limits the rate limiter allows."""
_TICK = 0.001  # s, the Franka Control Interface's cycle over which jerk is judged
RESET_OPTIONS: tuple[str, ...] = ("object", "motion", "profile", "start", "goal", "grip_force")
"""The keys ``reset(options=...)`` takes."""


@dataclass(frozen=True)
class RewardWeights:
    """The reward's terms (see the module's docstring).

    Attributes:
        progress: weight of the progress towards the goal, per share of the start distance.
        rotation: penalty per degree by which the largest in-hand rotation grows.
        over_threshold: penalty per step whose in-hand rotation is beyond 6°.
        drop: penalty when the packet is dropped.
        fault: penalty when the arm aborts the motion.
        crush: penalty when the grip force first exceeds the packet's safe force.
    """

    progress: float = 1.0
    rotation: float = 0.1
    over_threshold: float = 0.05
    drop: float = 1.0
    fault: float = 1.0
    crush: float = 1.0

    def __post_init__(self) -> None:
        for key in ("progress", "rotation", "over_threshold", "drop", "fault", "crush"):
            v = getattr(self, key)
            if not (is_real(v) and math.isfinite(v)):
                raise ValueError(f"RewardWeights.{key} must be a finite number, got {v!r}")


def _position(value: object, what: str) -> tuple[float, float, float]:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(
            f"options[{what!r}] must be 3 finite numbers (x, y, z in m), got {value!r}"
        )
    return (float(a[0]), float(a[1]), float(a[2]))


class RateLimiter:
    """Limits a twist command's change as libfranka's ``limitRate`` does, per component.

    Each component's acceleration over a period stays within ``±RATE_MARGIN · a_max / √3``
    and changes from the last period's by at most ``j = RATE_MARGIN · j_max · 1 ms / √3`` (the
    jerk over one 1 kHz cycle), so the norms :func:`slipmpc.sim.env.cartesian_fault` checks
    stay within the Panda's limits; and it stays small enough that lowering it by ``j`` a
    period stops the twist before the action box's speed bound ``V``: with ``R`` the room to
    ``V`` per period (m/s², rad/s²), ``a ≤ max(min(R, j), √(2jR) − j/2)``: an acceleration up
    to ``j`` can be dropped to zero in the next period, and the braking steps
    ``a, a − j, …`` of a larger one add at most ``dt (a + j/2)² / (2j)`` to the twist, a bound
    that falls by exactly ``a·dt`` from one period to the next, so a period that keeps it
    leaves the next one room to keep it too. Like libfranka's filter it may overshoot the
    commanded twist, never the limits.

    Args:
        dt: control period, s.
    """

    def __init__(self, dt: float) -> None:
        self.dt = float(dt)
        k = RATE_MARGIN / math.sqrt(3.0)
        self._acc = np.repeat([MAX_LINEAR_ACCELERATION * k, MAX_ANGULAR_ACCELERATION * k], 3)
        self._jump = np.repeat([MAX_LINEAR_JERK * k, MAX_ANGULAR_JERK * k], 3) * _TICK
        self._speed = np.repeat([ACTION_LINEAR, ACTION_ANGULAR], 3)
        self.reset()

    def reset(self) -> None:
        """At rest: last command and acceleration zero (as after :meth:`SlipEnv.reset`)."""
        self.command = np.zeros(6)
        self.accel = np.zeros(6)

    def __call__(self, twist: NDArray[np.float64]) -> NDArray[np.float64]:
        """The twist [6] to command instead of ``twist`` [6] (m/s, rad/s); updates the state."""
        want = (np.clip(twist, -self._speed, self._speed) - self.command) / self.dt
        j = self._jump
        room_up = np.maximum(0.0, self._speed - self.command) / self.dt
        room_down = np.maximum(0.0, self._speed + self.command) / self.dt
        lo = np.maximum(self.accel - j, -self._acc)
        lo = np.maximum(lo, -_braking(room_down, j))
        hi = np.minimum(self.accel + j, self._acc)
        hi = np.minimum(hi, _braking(room_up, j))
        accel = np.minimum(np.maximum(want, lo), hi)
        out: NDArray[np.float64] = np.clip(
            self.command + accel * self.dt, -self._speed, self._speed
        )
        self.accel = (out - self.command) / self.dt
        self.command = out
        return out


def _braking(room: NDArray[np.float64], j: NDArray[np.float64]) -> NDArray[np.float64]:
    """The largest acceleration towards a speed bound ``room`` (per period, ≥ 0) away from
    which braking by ``j`` a period still stops (see :class:`RateLimiter`)."""
    out: NDArray[np.float64] = np.maximum(np.minimum(room, j), np.sqrt(2.0 * j * room) - 0.5 * j)
    return out


def _box(bound: NDArray[np.float64] | float, shape: tuple[int, ...]) -> spaces.Box:
    high = np.broadcast_to(np.asarray(bound, dtype=np.float32), shape).copy()
    return spaces.Box(-high, high, shape=shape, dtype=np.float32)


class CarryEnv(gym.Env[dict[str, Any], NDArray[Any]]):
    """Carry one packet along one planned motion (see the module's docstring).

    Args:
        render_mode: ``"rgb_array"`` (``render()`` returns [480, 640, 3] uint8 with the pads'
            fields drawn over the scene) or None.
        objects: the objects a reset draws from when ``options`` names none: ``train``,
            ``test``, ``all``, comma-separated names, or a sequence of names/specs.
        motions, profiles: what a reset draws from (``TM-1``… and ``trapezoid``…): one name,
            or a sequence of names.
        gripper: ``franka`` (constant grasp force; twist action [6]) or ``mhz2`` (force
            controlled; action [7], the last the grip force in N per finger).
        rate_limit: limit the twist's change to the Panda's acceleration and jerk limits
            (:class:`RateLimiter`) instead of ending the episode on a fault.
        reward: the reward's weights.
        render_config: picture size and camera of ``render()``.
        env_config: the simulation's rates and sensor settings.

    ``reset(seed=…, options=…)``: ``options`` may set ``object`` (a name or an
    :class:`ObjectSpec`), ``motion``, ``profile``, ``start`` and ``goal`` (m, [3]) and
    ``grip_force`` (N per finger; default the object's gentle grasp, raised to the MHZ2's
    6.8 N least force with that gripper); what it leaves out is drawn from ``np_random``, as
    is the sensor-noise seed.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        render_mode: str | None = None,
        objects: str | tuple[str | ObjectSpec, ...] | list[str | ObjectSpec] = "train",
        motions: str | tuple[str, ...] | list[str] = MOTIONS,
        profiles: str | tuple[str, ...] | list[str] = PROFILES,
        gripper: str = "franka",
        rate_limit: bool = True,
        reward: RewardWeights | None = None,
        render_config: RenderConfig | None = None,
        env_config: EnvConfig | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if gripper not in ("franka", "mhz2"):
            raise ValueError(f"gripper must be 'franka' or 'mhz2', got {gripper!r}")
        self.render_mode = render_mode
        for key, value in (("objects", objects), ("motions", motions), ("profiles", profiles)):
            # bytes-likes iterate as integers and a dict as its keys: neither lists names.
            if not isinstance(value, str | Iterable) or isinstance(
                value, bytes | bytearray | memoryview | Mapping
            ):
                raise TypeError(
                    f"{key} must be a name or a list of names, got {type(value).__name__} {value!r}"
                )
        for key, cfg, kind in (
            ("env_config", env_config, EnvConfig),
            ("render_config", render_config, RenderConfig),
        ):
            if cfg is not None and not isinstance(cfg, kind):
                raise TypeError(f"{key} must be a {kind.__name__} or None, got {cfg!r}")
        if isinstance(objects, str):
            self.objects: tuple[ObjectSpec, ...] = tuple(resolve_objects(objects))
        else:
            self.objects = tuple(o if isinstance(o, ObjectSpec) else get_object(o) for o in objects)
        if not self.objects:
            raise ValueError("objects must name at least one object")
        # One name is a one-name list, not its characters ("TM-1" → ("TM-1",)).
        self.motions = tuple(
            normalise_motion(m) for m in ((motions,) if isinstance(motions, str) else motions)
        )
        self.profiles = tuple(
            normalise_profile(p) for p in ((profiles,) if isinstance(profiles, str) else profiles)
        )
        if not self.motions or not self.profiles:
            raise ValueError("motions and profiles must each name at least one")
        self.gripper = gripper
        if reward is not None and not isinstance(reward, RewardWeights):
            raise TypeError(
                f"reward must be a RewardWeights (slipmpc.gym.RewardWeights(progress=..., ...)), "
                f"got {type(reward).__name__}"
            )
        if not isinstance(rate_limit, (bool, np.bool_)):
            raise TypeError(f"rate_limit must be True or False, got {rate_limit!r}")
        self.reward_weights = reward or RewardWeights()
        self.render_config = render_config or RenderConfig()
        self.sim = SlipEnv(env_config)
        self.dt = self.sim.config.control_period
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self._limiter = RateLimiter(self.dt) if rate_limit else None
        self._gripper_params = GripperParams()

        speed = np.repeat([ACTION_LINEAR, ACTION_ANGULAR], 3)
        if gripper == "mhz2":
            p = self._gripper_params
            low = np.concatenate((-speed, [p.min_force])).astype(np.float32)
            high = np.concatenate((speed, [p.max_force])).astype(np.float32)
            self.action_space = spaces.Box(low, high, dtype=np.float32)
        else:
            self.action_space = _box(speed, (6,))
        twist = np.repeat([MAX_LINEAR_TWIST, MAX_ANGULAR_TWIST], 3)
        self._obs_space = spaces.Dict(
            {
                "tactile": _box(MAX_TACTILE, (CONTEXT, 48)),
                "twist": _box(twist, (6,)),
                "pose": spaces.Box(
                    np.array([-2.0, -2.0, -2.0, -1.0, -1.0, -1.0, -1.0], dtype=np.float32),
                    np.array([2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 1.0], dtype=np.float32),
                    dtype=np.float32,
                ),
                "reference": _box(twist, (HORIZON, 6)),
                "goal": _box(4.0, (3,)),
            }
        )
        self.observation_space = self._obs_space
        self._hist: History | None = None
        self._trial: TrialInfo | None = None
        self._over = True
        self._renderer: SceneRenderer | None = None
        self._overlay: TactileOverlay | None = None
        self._task: dict[str, Any] = {}

    # ------------------------------------------------------------------ episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        """Grasp a packet at the start pose; returns the first observation and ``info``."""
        self._over = True  # until this reset succeeds: a failed one leaves no episode to step
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(
                f"options must be a dict with keys from {list(RESET_OPTIONS)} or None, got "
                f"{type(options).__name__} {options!r}"
            )
        opts = dict(options or {})
        unknown = sorted(set(opts) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; valid: {list(RESET_OPTIONS)}")
        rng = self.np_random
        obj_opt = opts.get("object")
        if obj_opt is None:
            obj = self.objects[int(rng.integers(len(self.objects)))]
        else:
            if not isinstance(obj_opt, ObjectSpec | str):
                raise ValueError(
                    f"reset option object must be a catalogue name or an ObjectSpec, got "
                    f"{obj_opt!r}"
                )
            obj = obj_opt if isinstance(obj_opt, ObjectSpec) else get_object(obj_opt)
        motion = normalise_motion(
            opts.get("motion", self.motions[int(rng.integers(len(self.motions)))])
        )
        profile = normalise_profile(
            opts.get("profile", self.profiles[int(rng.integers(len(self.profiles)))])
        )
        start = _position(opts.get("start", DEFAULT_START), "start")
        goal = _position(opts.get("goal", DEFAULT_GOAL), "goal")
        force = opts.get("grip_force")
        if force is not None and not (is_real(force) and math.isfinite(force) and force > 0):
            raise ValueError(
                f"reset option grip_force must be a positive number (N), got {force!r}"
            )
        if force is None:
            force = obj.gentle_grip_force
            if self.gripper == "mhz2":
                force = max(force, self._gripper_params.min_force)
        sensor_seed = int(rng.integers(2**31 - 1))
        plan = reference_twists(motion, profile, start, goal, dt=self.dt)
        finish = max(round(FINISH_TIME_MIN / self.dt), motion_steps(plan))  # as the runner's
        obs = self.sim.reset(
            object=obj,
            motion=motion,
            profile=profile,
            start=start,
            goal=goal,
            reference=plan,
            gripper=self.gripper,
            grip_force=float(force),
            seed=sensor_seed,
            max_steps=len(plan) + finish,
        )
        self._hist = History(self.sim.reference, [obs], dt=self.dt)
        self._trial = TrialInfo(
            obj.name,
            motion,
            profile,
            self.sim.reference,
            self.dt,
            sensor_seed,
            grip_force=float(force),
            safe_force=obj.max_grip_force,
        )
        self._d0 = max(1e-3, self._distance(obs))
        self._max_rotation = abs(obs.rotation_deg)
        self._crushed = obs.crushed
        self._over = obs.done
        if self._limiter is not None:
            self._limiter.reset()
        self._overlay = None  # a new trial, a new colour scale
        self._task = {
            "object": obj.name,
            "motion": motion,
            "profile": profile,
            "sensor_seed": sensor_seed,
            # the object's turn in the hand while it was grasped; rotation_deg counts after it
            "grasp_turn_deg": self.sim.grasp_turn_deg,
        }
        return self._observation(), self._info(obs, np.zeros(6), arrived=False)

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[dict[str, NDArray[np.float32]], SupportsFloat, bool, bool, dict[str, Any]]:
        """Execute one 50 ms control period with ``action`` (see the module's docstring)."""
        if self._hist is None or self._over:
            raise gym.error.ResetNeeded("the episode is over (or never started): call reset()")
        space = self.action_space
        assert isinstance(space, spaces.Box)
        raw = np.asarray(action)
        if raw.dtype.kind not in "iuf":  # complex, bool, strings: no silent cast to a twist
            raise ValueError(
                f"action must be {space.shape[0]} finite real numbers, got dtype {raw.dtype}"
            )
        a = raw.astype(np.float64)
        if a.shape != space.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {space.shape[0]} finite numbers, got {action!r}")
        a = np.clip(a, space.low, space.high)
        twist = a[:6] if self._limiter is None else self._limiter(a[:6])
        force = float(a[6]) if self.gripper == "mhz2" else None
        before = self._hist.current
        obs = self.sim.step(twist, force)  # within the speed limits: the action box keeps them
        self._hist.observations.append(obs)
        w = self.reward_weights
        reward = w.progress * (self._distance(before) - self._distance(obs)) / self._d0
        largest = max(self._max_rotation, abs(obs.rotation_deg))
        reward -= w.rotation * (largest - self._max_rotation)
        self._max_rotation = largest
        if abs(obs.rotation_deg) > SLIP_THRESHOLD_DEG:
            reward -= w.over_threshold
        if obs.dropped:
            reward -= w.drop
        if obs.fault:
            reward -= w.fault
        if obs.crushed and not self._crushed:
            reward -= w.crush
        self._crushed = obs.crushed
        arrived = obs.step >= len(self._hist.reference) and self._hist.arrived()
        terminated = bool(obs.dropped or obs.fault or arrived)
        truncated = bool(obs.done and not terminated)
        self._over = terminated or truncated
        info = self._info(obs, twist, arrived)
        return self._observation(), float(reward), terminated, truncated, info

    @property
    def history(self) -> History:
        """The episode so far: the plan (``history.path``, a
        :class:`~slipmpc.control.reference.PathReference`) and every observation, what the
        project's controllers act on (``make_controller(name).act(env.unwrapped.history)``).

        Raises:
            gymnasium.error.ResetNeeded: before the first :meth:`reset`.
        """
        if self._hist is None:
            raise gym.error.ResetNeeded("no episode yet: call reset()")
        return self._hist

    @property
    def trial_info(self) -> TrialInfo:
        """What a controller is told at the start of the episode (its ``reset`` argument):
        object, motion, profile, plan, control period, sensor seed, grip force and the
        object's safe force.

        Raises:
            gymnasium.error.ResetNeeded: before the first :meth:`reset`.
        """
        if self._trial is None:
            raise gym.error.ResetNeeded("no episode yet: call reset()")
        return self._trial

    def _distance(self, obs: Observation) -> float:
        assert self._hist is not None
        return float(np.linalg.norm(self._hist.path.goal_pos - obs.hand_pos))

    def _observation(self) -> dict[str, NDArray[np.float32]]:
        h = self._hist
        assert h is not None
        o = h.current
        space = self._obs_space
        raw = {
            "tactile": h.tactile_context(),
            "twist": o.twist,
            "pose": np.concatenate((o.hand_pos, o.hand_quat)),
            "reference": h.reference_window(),
            "goal": h.path.goal_pos - o.hand_pos,
        }
        out: dict[str, NDArray[np.float32]] = {}
        for key, value in raw.items():
            box = space[key]
            assert isinstance(box, spaces.Box)
            out[key] = np.clip(np.asarray(value, dtype=np.float32), box.low, box.high)
        return out

    def _info(
        self, obs: Observation, command: NDArray[np.float64], arrived: bool
    ) -> dict[str, Any]:
        return {
            **self._task,
            "time": obs.time,
            "step": obs.step,
            "rotation_deg": obs.rotation_deg,
            "slide_deg": obs.slide_deg,
            "slip": obs.slip,
            "dropped": obs.dropped,
            "fault": obs.fault,
            "crushed": obs.crushed,
            "grip_force": obs.grip_force,
            "command": np.asarray(command, dtype=np.float64).copy(),
            "distance_m": self._distance(obs),
            "is_success": bool(
                arrived and not obs.dropped and self._max_rotation <= SLIP_THRESHOLD_DEG
            ),
        }

    # ------------------------------------------------------------------ pictures
    def render(self) -> NDArray[np.uint8] | None:
        """``rgb_array``: the scene now with the pads' fields, [H, W, 3] uint8; else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._hist is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self._renderer is None:
            self._renderer = SceneRenderer(self.render_config)
        if self._overlay is None:
            self._overlay = TactileOverlay()
        o = self._hist.current
        frame = self._renderer.render(self.sim)
        title = f"{self._task['object']}, TM-{self._task['motion'][2:]} {self._task['profile']}"
        status = "DROPPED" if o.dropped else (f"fault: {o.fault}"[:80] if o.fault else "")
        self._overlay.draw(
            frame, o.tactile, OverlayText(o.time, o.rotation_deg, o.grip_force, title, status)
        )
        return frame

    def close(self) -> None:
        """Release the renderer (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _register() -> None:
    for env_id, kwargs in (
        ("slipmpc/Carry-v0", {"objects": "train"}),
        ("slipmpc/CarryTest-v0", {"objects": "test"}),
        ("slipmpc/CarryGrip-v0", {"objects": "train", "gripper": "mhz2"}),
    ):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="slipmpc.gym:CarryEnv", kwargs=kwargs)


_register()

__all__ = [
    "ACTION_ANGULAR",
    "ACTION_LINEAR",
    "RESET_OPTIONS",
    "CarryEnv",
    "RateLimiter",
    "RewardWeights",
]
