"""The simulated slip-control world: Panda + gripper + tactile pads + a box, at 20 Hz.

Typical use::

    env = SlipEnv()
    obs = env.reset(object="Domino", motion="tm1", profile="trapezoid", seed=0)
    while not obs.done:
        obs = env.step(env.reference[obs.step])

:meth:`SlipEnv.reset` runs the top grasp (approach, close, lift, settle) and returns the
observation at the start of the task motion (``time = 0``, ``step = 0``, rotation 0).
Each :meth:`SlipEnv.step` executes one control period (default 50 ms = 25 physics steps of
2 ms) with the commanded twist ramped linearly from the previous command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from slipmpc.contract import (
    MAX_ANGULAR_ACCELERATION,
    MAX_ANGULAR_JERK,
    MAX_ANGULAR_SPEED,
    MAX_LINEAR_ACCELERATION,
    MAX_LINEAR_JERK,
    MAX_LINEAR_SPEED,
    SLIP_THRESHOLD_DEG,
    Observation,
)
from slipmpc.sim.gripper import GRIPPER_KINDS, Gripper, GripperError, GripperParams, make_gripper
from slipmpc.sim.objects import ObjectSpec, get_object
from slipmpc.sim.panda import (
    CartesianVelocityController,
    ControllerParams,
    build_mjcf,
    deflection_joint,
    reference_fault,
    solve_ik,
)
from slipmpc.sim.tactile import (
    FINGERS,
    TAXELS,
    SensorDrift,
    TactileConfig,
    TactileReader,
    split_frame,
    taxel_grid,
    taxel_name,
)
from slipmpc.sim.trajectories import (
    DEFAULT_GOAL,
    DEFAULT_START,
    TrajectoryError,
    check_position,
    reference_twists,
)
from slipmpc.values import is_real

_CTRL_LAYOUT = (
    tuple(f"pos{i}" for i in range(1, 8))
    + tuple(f"vel{i}" for i in range(1, 8))
    + ("grip0", "grip1")
)
_SENSOR_BIT = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
MAX_LATENCY = 0.5
"""s, the longest command latency :meth:`SlipEnv.reset` takes (ten 50 ms periods)."""


class EnvError(ValueError):
    """Invalid argument to the environment (bad shape, non-finite value, unknown name)."""


class GraspError(EnvError):
    """The grasp lost the object before the motion started: a trial would have nothing to
    measure."""


#: Most compiled worlds a :class:`SlipEnv` keeps (one per object, ~120 kB each; rebuilt alike
#: when needed again): thousands of drawn objects would otherwise hold gigabytes.
MAX_CACHED_MODELS = 64

#: Smallest physics step :class:`EnvConfig` takes, s.
MIN_TIMESTEP = 1e-4


@dataclass(frozen=True)
class EnvConfig:
    """Rates, sensor effects and grasp geometry.

    Attributes:
        timestep: physics step, s.
        control_period: control period, s (must be a multiple of ``timestep``).
        tactile: sensor noise/offset.
        controller: Cartesian velocity controller settings.
        gripper_params: response of the ``mhz2`` gripper.
        grasp_depth: m, pad centre below the object's top face.
        lift_height: m, lift from the table to the start pose.
        approach_height: m, descent onto the object.
        drop_distance: m, object displacement in the hand that counts as dropped.
        yaw: rad, initial wrist yaw (0: grip axis along the base x axis).
    """

    timestep: float = 0.002
    control_period: float = 0.05
    tactile: TactileConfig = field(default_factory=TactileConfig)
    controller: ControllerParams = field(default_factory=ControllerParams)
    gripper_params: GripperParams = field(default_factory=GripperParams)
    grasp_depth: float = 0.02
    lift_height: float = 0.05
    approach_height: float = 0.03
    drop_distance: float = 0.03
    yaw: float = 0.0

    def __post_init__(self) -> None:
        positive = ("timestep", "control_period", "grasp_depth", "lift_height", "drop_distance")
        for key in (*positive, "approach_height", "yaw"):
            v = getattr(self, key)
            if not (is_real(v) and math.isfinite(v) and (v > 0.0 or key not in positive)):
                rule = "a finite number > 0" if key in positive else "a finite number"
                raise EnvError(f"EnvConfig.{key} must be {rule}, got {v!r}")
            # Plain floats: numpy scalars would not survive the data set's JSON manifest.
            object.__setattr__(self, key, float(v))
        for key, lo, hi, why in (
            # Below 0.1 ms a control period is > 500 MuJoCo steps: a reset would take minutes.
            ("timestep", MIN_TIMESTEP, 0.01, "the contacts need at most 10 ms"),
            ("control_period", 0.001, 1.0, "a velocity controller's period"),
        ):
            v = getattr(self, key)
            if not lo <= v <= hi:
                raise EnvError(f"EnvConfig.{key} must be in [{lo:g}, {hi:g}] s ({why}), got {v!r}")
        n = self.control_period / self.timestep
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise EnvError(
                f"control_period {self.control_period} s must be a whole multiple of timestep "
                f"{self.timestep} s"
            )
        for key, kind in (
            ("tactile", TactileConfig),
            ("controller", ControllerParams),
            ("gripper_params", GripperParams),
        ):
            v = getattr(self, key)
            if not isinstance(v, kind):
                raise EnvError(
                    f"EnvConfig.{key} must be a {kind.__module__}.{kind.__name__}, "
                    f"got {type(v).__name__} {v!r}"
                )

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.control_period / self.timestep)


def hand_rotation(yaw: float) -> NDArray[np.float64]:
    """TCP rotation (base ← hand) for a top grasp with wrist yaw ``yaw`` (rad), [3, 3].

    At yaw 0 the hand points down (z_h = −z), the grip axis y_h is the base +x axis and
    x_h = +y of the base.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    r0 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    out: NDArray[np.float64] = rz @ r0
    return out


def _check_twist(twist: object, limits: bool = True) -> NDArray[np.float64]:
    """``twist`` as 6 finite float64s; with ``limits``, within the Panda's Cartesian limits."""

    def bad() -> EnvError:  # built only when raised: repr() of every twist costs ~36 µs a step
        return EnvError(f"twist must be 6 real numbers [vx, vy, vz, wx, wy, wz], got {twist!r}")

    try:
        raw = np.asarray(twist)
    except (TypeError, ValueError):  # ragged
        raise bad() from None
    if raw.dtype.kind not in "fiu":  # complex would lose its imaginary part, bools pass as 0/1
        raise bad()
    a = raw.astype(np.float64)
    if a.shape != (6,):
        raise EnvError(f"twist must have shape (6,) [vx, vy, vz, wx, wy, wz], got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise EnvError(f"twist must be finite, got {a.tolist()}")
    if limits and (
        np.linalg.norm(a[:3]) > MAX_LINEAR_SPEED or np.linalg.norm(a[3:]) > MAX_ANGULAR_SPEED
    ):
        raise EnvError(
            f"twist {np.round(a, 3).tolist()} exceeds the Panda's Cartesian limits "
            f"(|v| <= {MAX_LINEAR_SPEED} m/s, |w| <= {MAX_ANGULAR_SPEED} rad/s)"
        )
    return a


_CONTROL_TICK = 0.001  # s, the Franka Control Interface's cycle, over which jerk is judged


def cartesian_fault(accel: NDArray[np.float64], previous: NDArray[np.float64]) -> str:
    """Why a command whose twist changes at ``accel`` [6] (m/s², rad/s²) over its period,
    after ``previous`` [6] over the last one, would make a Franka abort ('' when it would not).

    The twist ramps linearly over each period, so the acceleration is ``accel`` throughout and
    steps from ``previous`` within one 1 kHz cycle at the period's start: that step is the jerk.
    """
    for sl, limit, kind in (
        (slice(0, 3), MAX_LINEAR_ACCELERATION, "linear"),
        (slice(3, 6), MAX_ANGULAR_ACCELERATION, "angular"),
    ):
        a = float(np.linalg.norm(accel[sl]))
        if a > limit:
            return (
                f"commanded {kind} acceleration {a:.2f} exceeds the Panda's {limit} "
                "(cartesian_motion_generator_velocity_discontinuity)"
            )
    for sl, limit, kind in (
        (slice(0, 3), MAX_LINEAR_JERK, "linear"),
        (slice(3, 6), MAX_ANGULAR_JERK, "angular"),
    ):
        j = float(np.linalg.norm(accel[sl] - previous[sl])) / _CONTROL_TICK
        if j > limit:
            return (
                f"commanded {kind} jerk {j:.0f} exceeds the Panda's {limit} "
                "(cartesian_motion_generator_acceleration_discontinuity)"
            )
    return ""


def check_clearance(obj: ObjectSpec, start: object, goal: object | None, config: EnvConfig) -> None:
    """Check that ``obj`` fits between the hand and the floor: at the ``start`` position (m),
    where it is picked from a table ``lift_height`` below, and at the ``goal`` (None: not
    checked), where it must not be carried into the floor.

    Raises:
        EnvError: a position beyond the arm's reach or too low (the message gives the least
            height allowed).
    """
    if config.grasp_depth >= obj.size[2]:
        raise EnvError(
            f"EnvConfig.grasp_depth {config.grasp_depth:g} m must be less than {obj.name}'s "
            f"height {obj.size[2]:g} m: the pads' centre is that far below its top face"
        )
    hang = obj.size[2] - config.grasp_depth  # the object below the pads
    for key, pos, least, why in (
        (
            "start",
            start,
            hang + config.lift_height,
            f"it is picked from a table {config.lift_height} m below the start",
        ),
        ("goal", goal, hang, "it must not be carried into the floor"),
    ):
        if pos is None:
            continue
        try:
            p = check_position(key, pos)
        except TrajectoryError as exc:
            raise EnvError(str(exc)) from None
        if p[2] < least - 1e-9:
            raise EnvError(
                f"{key} height {p[2]:.6g} m is too low for {obj.name!r}: it "
                f"hangs {hang:.6g} m below the pads and {why}, so the {key} must be at least "
                f"{least:.6g} m high"
            )


class SlipEnv:
    """Panda + tactile gripper + box object; one :meth:`step` = one control period.

    Args:
        config: rates, noise, grasp geometry (defaults: 2 ms physics, 50 ms control).

    After :meth:`reset`, ``reference`` holds the reference twists [T, 6] of the motion and
    ``object`` its :class:`ObjectSpec`.
    """

    def __init__(self, config: EnvConfig | None = None) -> None:
        if config is not None and not isinstance(config, EnvConfig):
            raise EnvError(
                f"config must be an EnvConfig (or None for the defaults), got "
                f"{type(config).__name__} {config!r}"
            )
        self.config = config or EnvConfig()
        self._models: dict[ObjectSpec, mujoco.MjModel] = {}
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self._reset_failure: str | None = None  # why the last reset() failed half-way
        self.reference: NDArray[np.float64] = np.zeros((0, 6))
        self.object: ObjectSpec | None = None
        self.gripper: Gripper | None = None
        self._step = 0
        self._max_steps = 0
        self._dropped = False
        self._fault = ""
        self._peak_force = 0.0  # largest applied grip force of the trial, N per finger
        self._command = np.zeros(6)  # the last twist the arm executed
        self._latency = 0.0  # command latency of the trial, in control periods
        self._sent: list[NDArray[np.float64]] = []  # the twists sent, newest last (latency)
        self._accel = np.zeros(6)  # its rate of change over the last period
        self._t0 = 0.0
        self._rel_rot0 = np.eye(3)  # object-in-hand orientation at the start of the motion
        self._rel_pos0 = np.zeros(3)  # object-in-hand position (m) at the start of the motion
        self._elastic0 = 0.0  # the skin's elastic turn (degrees) at the start of the motion
        self._grasp_turn_deg = 0.0  # the object's turn in the hand during the grasp (degrees)
        self._taxel_geoms: dict[int, tuple[int, int]] | None = None

    # ------------------------------------------------------------------ setup
    def _load(self, obj: ObjectSpec) -> None:
        self._taxel_geoms = None
        model = self._models.pop(obj, None)  # re-inserted below: the newest used is last
        if model is None:
            xml = build_mjcf(obj, self.config.timestep, self.config.tactile.pad)
            model = mujoco.MjModel.from_xml_string(xml)
            if len(self._models) >= MAX_CACHED_MODELS:  # drop the least recently used
                self._models.pop(next(iter(self._models)))
        self._models[obj] = model
        self.model = model
        self.data = mujoco.MjData(model)
        m = model

        def nid(kind: mujoco.mjtObj, name: str) -> int:
            return int(mujoco.mj_name2id(m, kind, name))

        self._site = nid(mujoco.mjtObj.mjOBJ_SITE, "tcp")
        self._obj_body = nid(mujoco.mjtObj.mjOBJ_BODY, "object")
        self._obj_qadr = int(m.jnt_qposadr[nid(mujoco.mjtObj.mjOBJ_JOINT, "object")])
        self._obj_dadr = int(m.jnt_dofadr[nid(mujoco.mjtObj.mjOBJ_JOINT, "object")])
        self._table = nid(mujoco.mjtObj.mjOBJ_GEOM, "table")
        self._table_mocap = int(m.body_mocapid[nid(mujoco.mjtObj.mjOBJ_BODY, "table")])
        order = [nid(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in _CTRL_LAYOUT]
        if order != list(range(len(_CTRL_LAYOUT))):
            raise RuntimeError(f"unexpected actuator order {order} in the generated model")
        self._finger_qadr = np.array(
            [m.jnt_qposadr[nid(mujoco.mjtObj.mjOBJ_JOINT, f"finger{f}")] for f in range(FINGERS)]
        )
        adr = np.array(
            [
                [
                    m.sensor_adr[nid(mujoco.mjtObj.mjOBJ_SENSOR, f"s_{taxel_name(f, k)}")]
                    for k in range(TAXELS)
                ]
                for f in range(FINGERS)
            ]
        )
        deflection = None
        if self.config.tactile.pad.kind == "compliant":
            deflection = np.array(
                [
                    [
                        [
                            m.sensor_adr[
                                nid(mujoco.mjtObj.mjOBJ_SENSOR, f"s_{deflection_joint(f, k, ax)}")
                            ]
                            for ax in ("x", "z")
                        ]
                        for k in range(TAXELS)
                    ]
                    for f in range(FINGERS)
                ]
            )
        self._tactile = TactileReader(adr, self.config.tactile, deflection)
        # The skin's elastic turn about the grip axis, from the mounts' deflections: a taxel at
        # (x, z) of the pad (hand axes) deflects by θ (z, −x) when the object turns by θ and sticks.
        self._mount_qadr: NDArray[np.int64] | None = None
        if deflection is not None:
            self._mount_qadr = np.array(
                [
                    [
                        [
                            m.jnt_qposadr[
                                nid(mujoco.mjtObj.mjOBJ_JOINT, deflection_joint(f, k, ax))
                            ]
                            for ax in ("x", "z")
                        ]
                        for k in range(TAXELS)
                    ]
                    for f in range(FINGERS)
                ]
            )
            grid = taxel_grid(self.config.tactile.pad.pitch)
            self._taxel_xz = np.stack(
                [
                    np.column_stack((-grid[:, 0], grid[:, 1])),
                    np.column_stack((grid[:, 0], grid[:, 1])),
                ]
            )
        self._sample_step = self.config.tactile.sample_step(
            self.config.substeps, self.config.timestep
        )
        self._ctrl = CartesianVelocityController(m, self.data, self.config.controller)

    def reset(
        self,
        object: str | ObjectSpec = "Domino",
        motion: str = "tm1",
        profile: str = "trapezoid",
        start: object = DEFAULT_START,
        goal: object = DEFAULT_GOAL,
        gripper: str = "franka",
        grip_force: float | None = None,
        seed: int = 0,
        *,
        time_stretch: float = 1.0,
        reference: NDArray[np.float64] | None = None,
        yaw: float | None = None,
        check_reference: bool = True,
        max_steps: int | None = None,
        sensor: SensorDrift | None = None,
        latency: float = 0.0,
    ) -> Observation:
        """Grasp ``object`` at ``start`` and return the observation before the motion.

        Args:
            object: catalogue name or an :class:`ObjectSpec`.
            motion, profile, goal, time_stretch: select ``self.reference`` via
                :func:`~slipmpc.sim.trajectories.reference_twists`.
            start: TCP start position (m, [3]); the object is picked from a table below it.
            gripper: ``franka`` (constant force) or ``mhz2`` (force commandable).
            grip_force: initial grip force per finger, N; None: the object's gentle grasp
                (:attr:`ObjectSpec.gentle_grip_force`), an error with the ``mhz2`` where that
                is below its least force (:attr:`GripperParams.min_force`).
            seed: seeds the tactile offset and noise (the physics itself is deterministic).
            reference: explicit reference twists [T, 6] instead of motion/profile/goal.
            yaw: initial wrist yaw (rad); default ``config.yaw``.
            check_reference: before the motion, check that the arm could make the grasp and
                can execute the reference from the grasp's posture within its joint speed and
                range limits (an :class:`EnvError` if not); without the check, a limit the arm
                meets ends the motion with ``Observation.fault`` set, as a Franka aborts it.
            max_steps: control steps after which the trial is over (``done``); default: the
                reference's length. Steps beyond the reference may command any twist.
            sensor: the pads' calibration error in this trial (domain randomisation); None:
                none (the frames exactly as without the argument).
            latency: s (0 to :data:`MAX_LATENCY`), the delay with which the twists of
                :meth:`step` reach the arm: the arm executes the sent twists' ramp ``latency``
                late (the twist due at the end of a period interpolated between the sent
                ones). 0: none (exactly as without the argument). The grasp is not delayed.

        Raises:
            EnvError, ObjectSpecError, TrajectoryError, GripperError: invalid arguments (the
                message lists what is allowed): among them a start or goal beyond the arm's
                reach or too low for the object (:func:`check_clearance`), a start the inverse
                kinematics cannot reach with the hand pointing down, and (with
                ``check_reference``) a grasp or reference the arm cannot execute.
        """
        self._grasp_turn_deg = math.nan  # until this reset's grasp has been made
        obj = object if isinstance(object, ObjectSpec) else get_object(object)
        if gripper not in GRIPPER_KINDS:
            raise GripperError(
                f"unknown gripper kind {gripper!r}; valid kinds: {list(GRIPPER_KINDS)}"
            )
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise EnvError(f"seed must be a non-negative integer, got {seed!r}")
        if not isinstance(check_reference, bool | np.bool_):
            raise EnvError(f"check_reference must be True or False, got {check_reference!r}")
        cfg = self.config
        if reference is None:
            ref = reference_twists(
                motion, profile, start, goal, time_stretch=time_stretch, dt=cfg.control_period
            )
        else:
            raw = np.asarray(reference)
            if raw.dtype.kind not in "iuf":  # complex, bool, strings: no silent cast
                raise EnvError(f"reference must be real numbers [T, 6], got dtype {raw.dtype}")
            ref = raw.astype(np.float64)
            if ref.ndim != 2 or ref.shape[1] != 6 or ref.shape[0] < 1:
                raise EnvError(f"reference must have shape (T >= 1, 6), got {ref.shape}")
            if not np.all(np.isfinite(ref)):
                raise EnvError("reference must be finite")
        check_clearance(obj, start, goal if reference is None else None, cfg)
        p_start = check_position("start", start)
        # Checked before any state changes: a NaN yaw failed deep in the IK (LinAlgError) with
        # the environment half switched to the new trial.
        if yaw is not None and not (is_real(yaw) and math.isfinite(yaw)):
            raise EnvError(f"yaw must be a finite angle in rad, got {yaw!r}")
        if max_steps is not None and (
            isinstance(max_steps, bool)
            or not isinstance(max_steps, int | np.integer)
            or max_steps < 1
        ):
            raise EnvError(f"max_steps must be a positive integer, got {max_steps!r}")
        if sensor is not None and not isinstance(sensor, SensorDrift):
            raise EnvError(f"sensor must be a SensorDrift or None, got {sensor!r}")
        if not (is_real(latency) and 0.0 <= latency <= MAX_LATENCY):
            raise EnvError(f"latency must be a number of s in [0, {MAX_LATENCY}], got {latency!r}")
        self._reset_failure = None
        try:
            force = obj.gentle_grip_force if grip_force is None else grip_force
            lim = cfg.gripper_params
            if grip_force is None and gripper == "mhz2" and force < lim.min_force:
                raise GripperError(
                    f"{obj.name}'s gentle grasp, {force:.4g} N (the grip force when none is "
                    f"given), is outside the allowed range [{lim.min_force:g}, "
                    f"{lim.max_force:g}] N of the mhz2: pass a grip_force in that range"
                )
            self.gripper = make_gripper(gripper, force, cfg.timestep, cfg.gripper_params)
            self._peak_force = 0.0
            self._load(obj)
            self.object = obj
            self.reference = ref
            self._max_steps = len(ref) if max_steps is None else int(max_steps)
            m, d = self.model, self.data
            assert m is not None
            assert d is not None
            self._tactile.reset(np.random.SeedSequence([int(seed), 0x51]), sensor)
            self._latency = float(latency) / cfg.control_period
            self._sent = [np.zeros(6)] * (math.floor(self._latency + 1e-9) + 2)

            yaw0 = cfg.yaw if yaw is None else float(yaw)
            rot = hand_rotation(yaw0)
            grasp = p_start - np.array([0.0, 0.0, cfg.lift_height])
            approach = grasp + np.array([0.0, 0.0, cfg.approach_height])
            try:
                solve_ik(m, d, approach, rot)
            except RuntimeError as exc:
                self.data = None  # half set up: step() must not run on it
                raise EnvError(
                    f"the start pose {np.round(p_start, 4).tolist()} is not reachable with the "
                    f"hand pointing down at yaw {yaw0:.3g} rad ({exc}); a top grasp reaches about "
                    "0.3-0.75 m from the base axis at heights 0.1-0.45 m, closer in higher up "
                    f"(e.g. the default start {','.join(f'{c:g}' for c in DEFAULT_START)})"
                ) from None
            # Object on the table, aligned with the hand, pad centre grasp_depth below its top.
            sz = obj.size[2]
            centre = grasp + np.array([0.0, 0.0, cfg.grasp_depth - sz / 2.0])
            quat = np.empty(4)
            frame = np.column_stack((rot[:, 0], rot[:, 1], np.cross(rot[:, 0], rot[:, 1])))
            mujoco.mju_mat2Quat(quat, frame.reshape(9))
            # the object's z must point up: its frame is (x_h, y_h, x_h × y_h = z_h) with z_h down
            # flipped, i.e. rotate by π about x_h.
            r_obj = np.column_stack((rot[:, 0], -rot[:, 1], -rot[:, 2]))
            mujoco.mju_mat2Quat(quat, r_obj.reshape(9))
            d.qpos[self._obj_qadr : self._obj_qadr + 3] = centre
            d.qpos[self._obj_qadr + 3 : self._obj_qadr + 7] = quat
            d.qvel[:] = 0.0
            d.qpos[self._finger_qadr] = 0.0
            # the table is a mocap body (a static world geom would not move with geom_pos)
            d.mocap_pos[self._table_mocap] = [centre[0], centre[1], centre[2] - sz / 2.0 - 0.01]
            m.geom_contype[self._table] = 1
            m.geom_conaffinity[self._table] = 1
            mujoco.mj_forward(m, d)
            r_h, r_o, _, _ = self._poses()
            rel_placed = r_h.T @ r_o  # the object in the hand's axes as it is placed
            self._ctrl.reset()
            d.ctrl[14:] = 0.0

            # Grasp sequence: approach, close, lift, settle.
            dt_c = cfg.control_period
            n_app = max(1, round(0.25 / dt_c))
            for tw in _smooth_move(np.array([0.0, 0.0, -cfg.approach_height]), n_app, dt_c):
                self._period(tw, grip=-1.0)
            self._period(np.zeros(6), grip=-1.0)
            # Close until both pads press with most of the grip force (a gentle grip closes the
            # damped fingers slowly), then let the grasp settle; at most 2 s.
            closing = 0
            while closing < max(1, round(2.0 / dt_c)):
                self._period(np.zeros(6), grip=None)
                closing += 1
                _, normal = split_frame(
                    self._tactile.read_clean(d.sensordata, d.site_xmat[self._site].reshape(3, 3))
                )
                if float(normal.sum(axis=1).min()) >= 0.8 * self.gripper.force:
                    break
            for _ in range(max(1, round(0.1 / dt_c))):
                self._period(np.zeros(6), grip=None)
            n_lift = max(1, round(0.4 / dt_c))
            for tw in _smooth_move(np.array([0.0, 0.0, cfg.lift_height]), n_lift, dt_c):
                self._period(tw, grip=None)
            m.geom_contype[self._table] = 0
            m.geom_conaffinity[self._table] = 0
            for _ in range(max(1, round(0.15 / dt_c))):
                self._period(np.zeros(6), grip=None)

            self._t0 = d.time
            self._step = 0
            self._dropped = False
            self._fault = self._ctrl.fault  # a grasp the arm could not make aborts the trial
            if check_reference and self._fault:  # the motion could not even start: say so
                raise EnvError(
                    f"the arm cannot make the grasp at its start pose "
                    f"{np.round(p_start, 3).tolist()}: {self._fault}"
                )
            if check_reference:
                why = reference_fault(m, d, self.reference, cfg.control_period, cfg.controller)
                if why:
                    raise EnvError(
                        f"the arm cannot execute this reference from its start pose "
                        f"{np.round(p_start, 3).tolist()}: {why}"
                    )
            self._command = np.zeros(6)
            self._accel = np.zeros(6)
            mujoco.mj_kinematics(m, d)
            r_h, r_o, p_h, p_o = self._poses()
            self._rel_rot0 = r_h.T @ r_o
            self._rel_pos0 = r_h.T @ (p_o - p_h)
            self._elastic0 = self.elastic_turn_deg()
            turn = self._rel_rot0 @ rel_placed.T
            self._grasp_turn_deg = math.degrees(math.atan2(turn[0, 2], turn[2, 2]))
            # A grasp that failed (object not between the pads) ends the trial at once.
            _, normal = split_frame(self._tactile.read_clean(d.sensordata, r_h))
            if float(normal.sum(axis=1).min()) < 0.2 * self.gripper.force:
                self._dropped = True
            return self._observe()

        # ------------------------------------------------------------------ stepping
        except BaseException as exc:
            # Half switched to the new trial (a grasp or reference the arm cannot execute):
            # step() must not run on a mix of the old trial and the new one.
            self.data = None
            self._reset_failure = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise

    def _period(self, twist: NDArray[np.float64], grip: float | None) -> None:
        """One control period; ``grip=None`` uses the gripper model, else a raw force (N).

        The arm's interface solves for joint velocities every ``ik_rate`` interval; the
        sensors are computed only in the physics step the frame samples (the only one read).
        """
        m, d = self.model, self.data
        assert m is not None
        assert d is not None
        assert self.gripper is not None
        n = self.config.substeps
        dt = self.config.timestep
        arm = self._ctrl
        arm.begin_period(twist)
        interval = arm.interval(n)
        ctrl = d.ctrl
        opt = m.opt
        off = opt.disableflags | _SENSOR_BIT
        on = opt.disableflags & ~_SENSOR_BIT
        opt.disableflags = off
        sample = self._sample_step
        gr = self.gripper
        for s0 in range(0, n, interval):
            s1 = min(n, s0 + interval)
            cmd = arm.servo(s0, s1, n)
            for j in range(s1 - s0):
                ctrl[:14] = cmd[j]
                force = gr.update(dt) if grip is None else grip
                ctrl[14] = ctrl[15] = force
                if force > self._peak_force:
                    self._peak_force = force
                if s0 + j == sample:  # mj_step computes sensors of the state it starts from
                    opt.disableflags = on
                    mujoco.mj_step(m, d)
                    opt.disableflags = off
                    self._tactile.take_sample(
                        d.sensordata, d.site_xmat[self._site].reshape(3, 3), d.time
                    )
                else:
                    mujoco.mj_step(m, d)
        opt.disableflags = on
        if sample == n:  # the state at the period's end: no step starts from it in the period
            mujoco.mj_forward(m, d)
            self._tactile.take_sample(d.sensordata, d.site_xmat[self._site].reshape(3, 3), d.time)

    def joint_speed_scale(self, twist: NDArray[np.float64], margin: float = 0.95) -> float:
        """The factor in [0, 1] that brings ``twist`` [6] (m/s, rad/s) within ``margin`` × the
        arm's joint speed limits in its current posture (1.0: it fits;
        :meth:`CartesianVelocityController.joint_speed_scale`). :meth:`step` itself never
        scales: a twist beyond the joint limits aborts the motion, as on a Franka.

        Raises:
            EnvError: the twist is not 6 finite numbers, or ``margin`` is not in (0, 1].
        """
        return self._joint_speed_scale(_check_twist(twist, limits=False), margin)

    def _joint_speed_scale(self, twist: NDArray[np.float64], margin: float) -> float:
        # The twist checked by the caller, not held to the Cartesian limits: slowing a twist
        # may be what brings it within them.
        if not (is_real(margin) and 0.0 < margin <= 1.0):
            raise EnvError(f"margin must be a number in (0, 1], got {margin!r}")
        return self._ctrl.joint_speed_scale(twist, float(margin))

    def slow_to_joint_limits(
        self, twist: NDArray[np.float64], margin: float = 0.95
    ) -> tuple[NDArray[np.float64], bool]:
        """``twist`` [6] slowed along its own direction by :meth:`joint_speed_scale`, and
        whether it was: what the robot side sends where the joints could not follow it."""
        a = _check_twist(twist, limits=False)  # once per step: the robot side calls it each
        scale = self._joint_speed_scale(a, margin)
        return (a * scale, True) if scale < 1.0 else (a, False)

    def step(self, twist: object, force: float | None = None) -> Observation:
        """Execute one control period with ``twist`` [6] (m/s, rad/s, base frame).

        Args:
            twist: commanded TCP twist at the end of this period (ramped from the last one).
            force: new grip force command, N per finger (``mhz2`` gripper only).

        Raises:
            EnvError: wrong shape, non-finite or over-limit twist, or stepping before reset.
            GripperError: a force command to the constant-force gripper or out of range.
        """
        if self.data is None:
            if self._reset_failure is not None:
                raise EnvError(
                    f"the last reset() failed ({self._reset_failure}); call reset() again"
                )
            raise EnvError("call reset() before step()")
        tw = _check_twist(twist)
        assert self.gripper is not None
        if force is not None:
            self.gripper.command(force)
        if self._fault:
            raise EnvError(f"the motion was aborted ({self._fault}); reset() to start another")
        if self._latency > 0.0:
            tw = self._delayed(tw)
        accel = (tw - self._command) / self.config.control_period
        self._fault = cartesian_fault(accel, self._accel)
        self._command, self._accel = tw, accel
        if not self._fault:
            self._period(tw, grip=None)
            self._fault = self._ctrl.fault
        self._step += 1
        return self._observe()

    def _delayed(self, tw: NDArray[np.float64]) -> NDArray[np.float64]:
        """The twist the arm reaches at the end of this period when ``tw`` was just sent:
        the sent twists' piecewise-linear ramp ``latency`` (``L + f`` periods) ago, i.e.
        ``(1 − f)·c[k − L] + f·c[k − L − 1]`` (zeros before the motion)."""
        self._sent = [*self._sent[1:], tw]
        whole = math.floor(self._latency + 1e-9)
        frac = self._latency - whole
        a = self._sent[-1 - whole]
        if frac < 1e-9:
            return a
        out: NDArray[np.float64] = (1.0 - frac) * a + frac * self._sent[-2 - whole]
        return out

    # ------------------------------------------------------------------ observation
    def _poses(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        d = self.data
        assert d is not None
        r_h = d.site_xmat[self._site].reshape(3, 3).copy()
        r_o = d.xmat[self._obj_body].reshape(3, 3).copy()
        return r_h, r_o, d.site_xpos[self._site].copy(), d.xpos[self._obj_body].copy()

    def sliding_taxels(self, ratio: float = 0.95) -> NDArray[np.bool_]:
        """Which taxels slide on the object now, [2, 16] bool: their contact's tangential force
        has reached ``ratio`` × μ × its normal force (the friction cone's edge). A diagnostic
        of the simulation (a real pad does not report it)."""
        if not (is_real(ratio) and 0.0 < ratio <= 1.0):
            raise EnvError(f"ratio must be a number in (0, 1], got {ratio!r}")
        m, d = self.model, self.data
        assert m is not None
        assert d is not None
        assert self.object is not None
        if self._taxel_geoms is None:
            self._taxel_geoms = {
                int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, taxel_name(f, k))): (f, k)
                for f in range(FINGERS)
                for k in range(TAXELS)
            }
        obj = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object"))
        out = np.zeros((FINGERS, TAXELS), dtype=bool)
        f6 = np.zeros(6)
        mu = self.object.friction
        for c in range(d.ncon):
            con = d.contact[c]
            pair = (int(con.geom1), int(con.geom2))
            if obj not in pair:
                continue
            taxel = self._taxel_geoms.get(pair[0] if pair[1] == obj else pair[1])
            if taxel is None:
                continue
            mujoco.mj_contactForce(m, d, c, f6)
            if f6[0] > 1e-6 and math.hypot(f6[1], f6[2]) >= ratio * mu * f6[0]:
                out[taxel] = True
        return out

    @property
    def grasp_turn_deg(self) -> float:
        """How far the object turned in the hand during the last :meth:`reset`'s grasp (close,
        lift, settle), degrees about the grip axis, signed as ``rotation_deg`` (NaN after a
        reset that failed). The trial's
        rotation counts from the motion's start, after it: an object whose centre of mass lies
        off the pads' centre can pivot in a gentle grasp as it is lifted (the gentle grasp is
        set by its weight, not by that torque)."""
        return self._grasp_turn_deg

    def elastic_turn_deg(self) -> float:
        """The skin's elastic turn about the grip axis (degrees): the rotation that best explains
        the deflections of the mounts in contact (least squares); 0 for rigid pads."""
        if self._mount_qadr is None or self.data is None:
            return 0.0
        d = self.data
        defl = d.qpos[self._mount_qadr]  # [2, 16, 2] along hand x, z
        _, normal = split_frame(
            self._tactile.read_clean(d.sensordata, d.site_xmat[self._site].reshape(3, 3))
        )
        touching = normal > 0.02
        if not touching.any():
            return 0.0
        xz = self._taxel_xz
        num = (xz[..., 1] * defl[..., 0] - xz[..., 0] * defl[..., 1])[touching].sum()
        den = (xz[..., 0] ** 2 + xz[..., 1] ** 2)[touching].sum()
        return math.degrees(float(num / den))

    def _observe(self) -> Observation:
        m, d = self.model, self.data
        assert m is not None
        assert d is not None
        assert self.gripper is not None
        assert self.object is not None
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        r_h, r_o, p_h, p_o = self._poses()
        # object rotation since the start of the motion, in hand axes; angle about hand y
        rel = (r_h.T @ r_o) @ self._rel_rot0.T
        rot_deg = math.degrees(math.atan2(rel[0, 2], rel[2, 2]))
        disp = float(np.linalg.norm(r_h.T @ (p_o - p_h) - self._rel_pos0))
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1.0) / 2.0))))
        if disp > self.config.drop_distance or tilt > 60.0:
            self._dropped = True
        vel = np.empty(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._site, vel, 0)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, r_h.reshape(9))
        done = self._dropped or bool(self._fault) or self._step >= self._max_steps
        return Observation(
            tactile=self._tactile.read(),
            twist=np.concatenate((vel[3:], vel[:3])),
            hand_pos=p_h,
            hand_quat=quat,
            rotation_deg=rot_deg,
            slip=abs(rot_deg) > SLIP_THRESHOLD_DEG,
            time=d.time - self._t0,
            step=self._step,
            done=done,
            dropped=self._dropped,
            grip_force=self.gripper.force,
            fault=self._fault,
            crushed=self._peak_force > self.object.max_grip_force + 1e-9,
            slide_deg=rot_deg - (self.elastic_turn_deg() - self._elastic0),
        )

    def finger_opening(self) -> float:
        """Distance between the pad surfaces, m."""
        assert self.data is not None
        return float(0.08 - self.data.qpos[self._finger_qadr].sum())


def _smooth_move(delta: NDArray[np.float64], n: int, dt: float) -> list[NDArray[np.float64]]:
    """Twists [n+1 rows incl. final zero] of a quintic move by ``delta`` (m) in ``n`` periods."""
    dur = n * dt
    out = []
    for k in range(n + 1):
        tau = min(1.0, (k + 1) * dt / dur)
        sdot = 30.0 * tau**2 * (1.0 - tau) ** 2 / dur
        tw = np.zeros(6)
        tw[:3] = sdot * delta
        out.append(tw)
    return out
