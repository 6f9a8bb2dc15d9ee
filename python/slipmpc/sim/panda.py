"""A mesh-free Franka Panda with a parallel gripper and tactile pads, and its Cartesian
velocity controller.

Kinematics follow Franka's published modified (Craig) DH parameters; joint limits are the
datasheet's; link masses/inertias are rounded values of the published dynamic
identification (Gaz et al., RA-L 2019). Links are capsules for display only (they do not
collide); gravity is compensated in the joint servos (``gravcomp``), as the real robot's
controller does. The robot base frame is the world frame.

Frames: ``tcp`` is a site at the centre between the finger pads (the tactile grid centre),
with ``z`` pointing out of the hand (down in a top grasp), ``y`` along the grip axis
(finger 0 sits on ``+y``) and ``x = y × z``.

Twists are ``[v_x, v_y, v_z, ω_x, ω_y, ω_z]`` of the TCP in the base frame (m/s, rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from slipmpc.contract import MAX_JOINT_SPEED
from slipmpc.sim.objects import ObjectSpec
from slipmpc.sim.tactile import FINGERS, TAXELS, PadConfig, taxel_grid, taxel_name

# Modified DH (a_{i-1}, d_i, alpha_{i-1}) of joints 1..7, then the flange (d = 0.107 m).
DH: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
FLANGE_D = 0.107
JOINT_LIMITS: tuple[tuple[float, float], ...] = (
    (-2.8973, 2.8973),
    (-1.7628, 1.7628),
    (-2.8973, 2.8973),
    (-3.0718, -0.0698),
    (-2.8973, 2.8973),
    (-0.0175, 3.7525),
    (-2.8973, 2.8973),
)
# mass kg, com (link frame) m, diagonal inertia kg m^2
LINK_INERTIA: tuple[tuple[float, tuple[float, float, float], tuple[float, float, float]], ...] = (
    (4.97, (0.0039, 0.0021, -0.0476), (0.70, 0.70, 0.0091)),
    (0.646, (-0.0031, -0.0287, 0.0034), (0.0079, 0.0281, 0.0259)),
    (3.23, (0.0274, 0.0392, -0.0665), (0.0372, 0.0361, 0.0108)),
    (3.59, (-0.0532, 0.1047, 0.0274), (0.0259, 0.0195, 0.0283)),
    (1.23, (-0.0119, 0.0417, -0.1153), (0.0356, 0.0294, 0.0086)),
    (1.67, (0.0601, -0.0141, -0.0105), (0.0020, 0.0043, 0.0054)),
    (0.735, (0.0105, -0.0043, 0.0617), (0.0125, 0.0100, 0.0048)),
)
#: A comfortable posture, used as the IK seed and null-space target.
Q_HOME = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
TCP_OFFSET = 0.1034  # m, flange -> pad centre along the hand z
FINGER_TRAVEL = 0.04  # m per finger (0.08 m opening)
FINGER_DAMPING = 40.0  # N s/m, slows closing to ~0.1-0.5 m/s
JOINT_KP = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)  # N m/rad
JOINT_KV = (180.0, 180.0, 140.0, 140.0, 60.0, 60.0, 60.0)  # N m s/rad


def _quat_x(alpha: float) -> str:
    return f"{math.cos(alpha / 2):.12g} {math.sin(alpha / 2):.12g} 0 0"


def deflection_joint(finger: int, k: int, axis: str) -> str:
    """Name of taxel ``k``'s mount joint on ``finger`` along the hand's ``axis`` (x or z)."""
    return f"{taxel_name(finger, k)}_{axis}"


def _taxel_xml(finger: int, pad: PadConfig) -> str:
    """The taxels of one finger, positioned in the finger body (hand axes).

    Compliant pads: each taxel a light body on two slide joints in the pad plane (hand x and
    z) whose stiffness and damping stand for its silicone cell; rigid pads: spheres fixed to
    the finger.
    """
    grid = taxel_grid(pad.pitch)
    out = []
    # pad surface at y = 0 of the finger body; sphere centres just behind it
    side = 1.0 if finger == 0 else -1.0
    for k in range(TAXELS):
        xs, ys = grid[k]
        xh = -xs if finger == 0 else xs
        zh = TCP_OFFSET + ys
        yh = side * pad.taxel_radius
        name = taxel_name(finger, k)
        if pad.kind == "rigid":
            out.append(f'<geom name="{name}" class="taxel" pos="{xh:.6f} {yh:.6f} {zh:.6f}"/>')
            continue
        joints = "\n".join(
            f'  <joint name="{deflection_joint(finger, k, ax)}" class="mount" axis="{vec}"/>'
            for ax, vec in (("x", "1 0 0"), ("z", "0 0 1"))
        )
        out.append(
            f'<body name="{name}" pos="{xh:.6f} {yh:.6f} {zh:.6f}" gravcomp="1">\n'
            f"{joints}\n"
            f'  <inertial pos="0 0 0" mass="{pad.taxel_mass:.6g}" diaginertia="1e-9 1e-9 1e-9"/>\n'
            f'  <geom name="{name}" class="taxel"/>\n'
            "</body>"
        )
    return "\n".join(out)


def _finger_xml(finger: int, pad: PadConfig) -> str:
    side = 1.0 if finger == 0 else -1.0
    pad_back = side * (2 * pad.taxel_radius + 0.004)
    half = pad.side / 2.0 + 0.002
    return f"""
<body name="finger{finger}" pos="0 {side * FINGER_TRAVEL:.4f} 0" gravcomp="1">
  <joint name="finger{finger}" type="slide" axis="0 {-side:.0f} 0" range="0 {FINGER_TRAVEL}"
         armature="0.1" damping="{FINGER_DAMPING}"/>
  <inertial pos="0 {pad_back:.4f} {TCP_OFFSET - 0.015:.4f}" mass="0.02"
            diaginertia="1e-5 1e-5 1e-5"/>
  <geom class="visual" type="box" size="{half:.4f} 0.004 {TCP_OFFSET / 2 + half / 2:.4f}"
        pos="0 {pad_back:.4f} {TCP_OFFSET / 2 + half / 2:.4f}" rgba="0.85 0.85 0.85 1"/>
  {_taxel_xml(finger, pad)}
</body>"""


#: Half the side of the table objects are picked from (m), unless an object needs more.
TABLE_HALF_SIZE = 0.12


def build_mjcf(obj: ObjectSpec, timestep: float = 0.002, pad: PadConfig | None = None) -> str:
    """MJCF text of the Panda + gripper + tactile pads + ``obj`` (free box) + table.

    The object body is placed by :meth:`SlipEnv.reset`; the table geom is moved there too.
    """
    chain = []
    for i, ((a, d, alpha), (lo, hi), (m, com, inertia)) in enumerate(
        zip(DH, JOINT_LIMITS, LINK_INERTIA, strict=True), start=1
    ):
        pos = (a, -math.sin(alpha) * d, math.cos(alpha) * d)
        chain.append(
            f'<body name="link{i}" pos="{pos[0]:.6g} {pos[1]:.6g} {pos[2]:.6g}" '
            f'quat="{_quat_x(alpha)}" gravcomp="1">\n'
            f'<joint name="joint{i}" range="{lo} {hi}"/>\n'
            f'<inertial pos="{com[0]} {com[1]} {com[2]}" mass="{m}" '
            f'diaginertia="{inertia[0]} {inertia[1]} {inertia[2]}"/>\n'
            f'<geom class="visual" type="capsule" fromto="0 0 -0.05 0 0 0.05" size="0.05"/>'
        )
    pad = pad or PadConfig()
    hand_quat = f"{math.cos(-math.pi / 8):.12g} 0 0 {math.sin(-math.pi / 8):.12g}"
    hand = f"""
<body name="hand" pos="0 0 {FLANGE_D}" quat="{hand_quat}" gravcomp="1">
  <inertial pos="0 0 0.04" mass="0.73" diaginertia="0.0025 0.0007 0.0025"/>
  <geom class="visual" type="box" size="0.02 0.1 0.03" pos="0 0 0.03" rgba="0.9 0.9 0.9 1"/>
  <site name="tcp" pos="0 0 {TCP_OFFSET}" size="0.004"/>
  {_finger_xml(0, pad)}
  {_finger_xml(1, pad)}
</body>"""
    arm = "\n".join(chain) + hand + "\n</body>" * len(chain)
    sx, sy, sz = (s / 2 for s in obj.size)
    # The table the object is picked from holds its footprint at any yaw (a long object's
    # centre of mass overhung a fixed table, and it tipped off before the fingers closed).
    table = max(TABLE_HALF_SIZE, math.hypot(sx, sy) + 0.03)
    ixx, iyy, izz = obj.inertia()
    cx, cy, cz = obj.com_offset
    mu = obj.friction
    sensors = "\n".join(
        f'<contact name="s_{taxel_name(f, k)}" geom1="{taxel_name(f, k)}" data="force" '
        f'reduce="netforce"/>'
        for f in range(FINGERS)
        for k in range(TAXELS)
    )
    if pad.kind == "compliant":
        sensors += "\n" + "\n".join(
            f'<jointpos name="s_{j}" joint="{j}"/>'
            for j in (
                deflection_joint(f, k, ax)
                for f in range(FINGERS)
                for k in range(TAXELS)
                for ax in ("x", "z")
            )
        )
    # ctrl layout relied on by the controller: [q_ref 0..6, q̇_ff 7..13, grip0, grip1]
    actuators = (
        "\n".join(
            f'<position name="pos{i}" joint="joint{i}" kp="{JOINT_KP[i - 1]}"/>'
            for i in range(1, 8)
        )
        + "\n"
        + "\n".join(
            f'<velocity name="vel{i}" joint="joint{i}" kv="{JOINT_KV[i - 1]}"/>'
            for i in range(1, 8)
        )
    )
    return f"""<mujoco model="slipmpc_panda">
<compiler angle="radian" autolimits="true"/>
<option timestep="{timestep}" integrator="discrete" cone="elliptic" impratio="100"/>
<default>
  <joint armature="0.1" damping="1"/>
  <default class="visual">
    <geom contype="0" conaffinity="0" group="1" rgba="0.95 0.95 0.95 1"/>
  </default>
  <default class="taxel"><geom type="sphere" size="{pad.taxel_radius}" contype="2" conaffinity="0"
      condim="3" friction="0.5 0.005 0.0001" solref="0.005 1" rgba="0.2 0.2 0.8 1"/></default>
  <default class="mount"><joint type="slide" stiffness="{pad.shear_stiffness:.6g}"
      damping="{pad.damping:.6g}" armature="0"/></default>
</default>
<worldbody>
  <light pos="0 0 2" dir="0 0 -1"/>
  <geom name="floor" type="plane" size="2 2 0.1" contype="1" conaffinity="1" rgba="0.6 0.6 0.6 1"/>
  <body name="table" mocap="true" pos="0.4 -0.3 0.1">
    <geom name="table" type="box" size="{table:.6g} {table:.6g} 0.01" contype="1" conaffinity="1"
          rgba="0.5 0.35 0.2 1"/>
  </body>
  <body name="link0" gravcomp="1">
  <geom class="visual" type="cylinder" size="0.06 0.05" pos="0 0 0.05"/>
  {arm}
  </body>
  <body name="object" pos="0.4 -0.3 0.3">
    <freejoint name="object"/>
    <inertial pos="{cx} {cy} {cz}" mass="{obj.mass}" diaginertia="{ixx:.6g} {iyy:.6g} {izz:.6g}"/>
    <geom name="object" type="box" size="{sx} {sy} {sz}" contype="1" conaffinity="3" condim="3"
          priority="1" friction="{mu} 0.005 0.0001" solref="0.005 1" mass="0" rgba="0.9 0.6 0.2 1"/>
    <site name="object_top" pos="0 0 {sz}" size="0.003"/>
  </body>
</worldbody>
<actuator>
{actuators}
<motor name="grip0" joint="finger0" ctrlrange="-5 80"/>
<motor name="grip1" joint="finger1" ctrlrange="-5 80"/>
</actuator>
<sensor>
{sensors}
</sensor>
</mujoco>"""


def rot_to_quat(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix [3, 3] → unit quaternion (w, x, y, z) [4]."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=np.float64).reshape(9))
    return q


def rotvec_from_matrix(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector (axis × angle, rad) of a rotation matrix, shape [3]."""
    q = rot_to_quat(r)
    v = np.empty(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


def rotation_from_rotvec(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix [3, 3] of a rotation vector (rad)."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    mujoco.mju_quatIntegrate(q, np.asarray(v, dtype=np.float64), 1.0)
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


@dataclass(frozen=True)
class ControllerParams:
    """Cartesian velocity interface settings.

    Attributes:
        damping: λ of the damped least squares, (m or rad).
        pose_gain: 1/s, feedback on the error between the measured pose and the pose the
            commanded twists integrate to (the robot's internal Cartesian tracking).
        nullspace_gain: 1/s, pull of the redundant DOF towards :data:`Q_HOME`.
        ik_rate: Hz, how often the commanded twist is mapped to joint velocities within a
            control period (the commanded twist is interpolated linearly between periods; a real
            Franka does this at 1 kHz).
    """

    damping: float = 0.02
    pose_gain: float = 20.0
    nullspace_gain: float = 0.5
    ik_rate: float = 100.0


def arm_addresses(model: mujoco.MjModel) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``qpos`` and ``qvel`` addresses of the seven arm joints, each shape [7]."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}") for i in range(1, 8)]
    return (
        np.array([model.jnt_qposadr[j] for j in ids], dtype=np.int64),
        np.array([model.jnt_dofadr[j] for j in ids], dtype=np.int64),
    )


_JOINT_SPEED = np.array(MAX_JOINT_SPEED)
_JOINT_LO = np.array([lim[0] for lim in JOINT_LIMITS])
_JOINT_HI = np.array([lim[1] for lim in JOINT_LIMITS])


class CartesianVelocityController:
    """Franka-like Cartesian velocity interface for the TCP.

    The twist commanded for the end of a control period is reached by a linear ramp from the
    previous command. Every ``1/ik_rate`` s the ramp's twist at the end of the next interval
    plus a correction towards the pose the commands integrate to is mapped to joint velocities
    ``q̇ = Jᵀ(JJᵀ + λ²I)⁻¹ ξ`` (+ a null-space posture term), ramped linearly over the interval;
    the position servos follow ``q_ref = ∫ q̇ dt`` with ``q̇`` as velocity feed-forward.

    The joint-velocity vector is never clipped or scaled: like the Franka Control Interface,
    which aborts a motion rather than bend its path, a solution beyond the Panda's joint speed
    limits (:data:`~slipmpc.contract.MAX_JOINT_SPEED`) or outside the joint range is a fault
    (:attr:`fault`), which the environment ends the motion on.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, params: ControllerParams
    ) -> None:
        self.model = model
        self.data = data
        self.params = params
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
        self.qadr, self.dadr = arm_addresses(model)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self.reset()

    def reset(self) -> None:
        """Hold the current configuration: reference = measured, zero velocity."""
        self.q_ref = self.data.qpos[self.qadr].copy()
        self.qdot = np.zeros(7)
        self.pos_des = self.data.site_xpos[self.site].copy()
        self.rot_des = self.data.site_xmat[self.site].reshape(3, 3).copy()
        self.twist_prev = np.zeros(6)
        self.twist_next = np.zeros(6)
        self.peak_joint_speed = np.zeros(7)
        self.fault = ""
        """Why the motion was aborted ('' while none was); set by :meth:`servo`."""
        self._apply(np.zeros(7))

    def jacobian(self) -> NDArray[np.float64]:
        """TCP Jacobian [6, 7] (linear rows first) at the current state (kinematics updated)."""
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site)
        return np.vstack((self._jacp[:, self.dadr], self._jacr[:, self.dadr]))

    def begin_period(self, twist: NDArray[np.float64]) -> None:
        """Start a control period whose commanded twist (shape [6]) is reached at its end."""
        self.twist_prev = self.twist_next
        self.twist_next = np.asarray(twist, dtype=np.float64).copy()

    def interval(self, n: int) -> int:
        """Physics steps per IK interval within a period of ``n`` steps."""
        dt = float(self.model.opt.timestep)
        return max(1, min(n, round(1.0 / (self.params.ik_rate * dt))))

    def servo(self, s0: int, s1: int, n: int) -> NDArray[np.float64]:
        """Solve the interval of physics steps ``s0..s1`` (of ``n`` in the period) from the
        current state; returns the servo commands [s1 − s0, 14] (``[q_ref(7), q̇_ff(7)]`` per
        step) to write to ``data.ctrl[:14]``, and sets :attr:`fault` if the solution breaks a
        joint limit."""
        p = self.params
        dt = self.model.opt.timestep
        jac, err, jjt, posture = self._ik_terms()
        a0, a1 = s0 / n, s1 / n
        tw0 = self.twist_prev + a0 * (self.twist_next - self.twist_prev)
        tw1 = self.twist_prev + a1 * (self.twist_next - self.twist_prev)
        xi = tw1 + p.pose_gain * err
        # the commanded pose at the end of the interval (trapezoidal rule, exact for a ramp)
        mean_tw = 0.5 * (tw0 + tw1) * ((s1 - s0) * dt)
        self.pos_des = self.pos_des + mean_tw[:3]
        self.rot_des = rotation_from_rotvec(mean_tw[3:]) @ self.rot_des
        qdot = jac.T @ np.linalg.solve(jjt, xi)
        qdot += posture
        np.maximum(self.peak_joint_speed, np.abs(qdot), out=self.peak_joint_speed)
        m = s1 - s0
        frac = (np.arange(m) + 1.0)[:, None] / m
        qd = self.qdot[None, :] + frac * (qdot - self.qdot)[None, :]
        qr = self.q_ref[None, :] + dt * np.cumsum(qd, axis=0)
        self.qdot = qdot
        self.q_ref = qr[-1].copy()
        if not self.fault:
            self.fault = joint_fault(qdot, self.q_ref)
        return np.hstack((qr, qd))

    def _ik_terms(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """From the current state (kinematics updated here): the TCP Jacobian [6, 7], the
        drift [6] of the measured pose from the pose the commands integrate to, ``JJᵀ + λ²I``
        [6, 6], and the null-space posture term [7] of the joint velocities."""
        p = self.params
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        jac = self.jacobian()
        pos = self.data.site_xpos[self.site]
        rot = self.data.site_xmat[self.site].reshape(3, 3)
        err = np.concatenate((self.pos_des - pos, rotvec_from_matrix(self.rot_des @ rot.T)))
        jjt = jac @ jac.T + p.damping**2 * np.eye(6)
        q = self.data.qpos[self.qadr]
        pinv_j = jac.T @ np.linalg.solve(jjt, jac)
        posture = (np.eye(7) - pinv_j) @ (p.nullspace_gain * (Q_HOME - q))
        return jac, err, jjt, posture

    def joint_speed_scale(self, twist: NDArray[np.float64], margin: float = 0.95) -> float:
        """The largest factor ``s`` in [0, 1] by which ``twist`` [6] can be scaled so that the
        joint velocities solving it from the current state (with this interface's pose
        correction and posture term) stay within ``margin`` × the Panda's joint speed limits.

        The interface itself never scales (it aborts, as the Franka does); this is the query a
        robot-side command filter uses to slow a command down along its own direction before
        sending it (1.0: the command fits as it is).
        """
        jac, err, jjt, posture = self._ik_terms()
        # q̇(s) = s·a + b: the command's part scales, the pose correction and posture do not
        a = jac.T @ np.linalg.solve(jjt, np.asarray(twist, dtype=np.float64))
        b = jac.T @ np.linalg.solve(jjt, self.params.pose_gain * err) + posture
        lim = margin * _JOINT_SPEED
        scale = 1.0
        for ai, bi, li in zip(a, b, lim, strict=True):
            if abs(ai + bi) <= li or abs(ai) < 1e-12:
                continue
            # |s a + b| <= l on the side a points to: s <= (l - b sign(a)) / |a|
            scale = min(scale, (li - bi * np.sign(ai)) / abs(ai))
        return float(min(1.0, max(0.0, scale)))

    def _apply(self, qdot: NDArray[np.float64]) -> None:
        self.data.ctrl[:7] = self.q_ref
        self.data.ctrl[7:14] = qdot


def reference_fault(
    model: mujoco.MjModel,
    start: mujoco.MjData,
    reference: NDArray[np.float64],
    period: float,
    params: ControllerParams,
) -> str:
    """Why the arm, starting from the state ``start``, could not execute the twists
    ``reference`` [T, 6] (one per control period of ``period`` s, ramped linearly): the first
    joint speed or range limit the kinematics would break, with its step; '' when none.

    Kinematics only (a scratch copy of ``start``; the interface's joint velocities at its IK
    rate, without the pose feedback), so a path is judged before the arm moves.
    """
    d = mujoco.MjData(model)
    d.qpos[:] = start.qpos
    qadr, dadr = arm_addresses(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    sub = max(1, round(period * params.ik_rate))
    h = period / sub
    lam2 = params.damping**2
    prev = np.zeros(6)
    for k, tw in enumerate(np.asarray(reference, dtype=np.float64)):
        for j in range(sub):
            xi = prev + (j + 1) / sub * (tw - prev)
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            mujoco.mj_jacSite(model, d, jacp, jacr, site)
            jac = np.vstack((jacp[:, dadr], jacr[:, dadr]))
            jjt = jac @ jac.T + lam2 * np.eye(6)
            qdot = jac.T @ np.linalg.solve(jjt, xi)
            q = d.qpos[qadr]
            qdot += (np.eye(7) - jac.T @ np.linalg.solve(jjt, jac)) @ (
                params.nullspace_gain * (Q_HOME - q)
            )
            q = q + h * qdot
            fault = joint_fault(qdot, q)
            if fault:
                return f"step {k} of the reference: {fault}"
            d.qpos[qadr] = q
        prev = tw
    return ""


def joint_fault(qdot: NDArray[np.float64], q: NDArray[np.float64]) -> str:
    """Why joint velocities ``qdot`` [7] (rad/s) at joint angles ``q`` [7] (rad) would make a
    Franka abort the motion ('' when they would not)."""
    over = np.abs(qdot) > _JOINT_SPEED
    if over.any():
        i = int(np.argmax(np.abs(qdot) / _JOINT_SPEED))
        return (
            f"joint {i + 1} speed {abs(qdot[i]):.3f} rad/s exceeds the Panda's "
            f"{_JOINT_SPEED[i]} rad/s (joint_velocity_limits_violation)"
        )
    out = (q < _JOINT_LO) | (q > _JOINT_HI)
    if out.any():
        i = int(np.argmax(out))
        return (
            f"joint {i + 1} at {q[i]:.3f} rad leaves its range [{_JOINT_LO[i]}, {_JOINT_HI[i]}] "
            "(joint_position_limits_violation)"
        )
    return ""


def solve_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pos: NDArray[np.float64],
    rot: NDArray[np.float64],
    q0: NDArray[np.float64] = Q_HOME,
    iters: int = 200,
    tol: float = 1e-6,
) -> NDArray[np.float64]:
    """Joint angles [7] that put the TCP at ``pos`` [3] (m) with orientation ``rot`` [3, 3].

    Damped Newton iterations from ``q0``; writes the solution into ``data.qpos``.

    Raises:
        RuntimeError: the pose is not reachable within the joint limits.
    """
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    qadr, dadr = arm_addresses(model)
    lo, hi = _JOINT_LO, _JOINT_HI
    q = np.array(q0, dtype=np.float64)
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    err = np.full(6, np.inf)
    for _ in range(iters):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        cur_p = data.site_xpos[site]
        cur_r = data.site_xmat[site].reshape(3, 3)
        err = np.concatenate((pos - cur_p, rotvec_from_matrix(rot @ cur_r.T)))
        if np.linalg.norm(err) < tol:
            break
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        jac = np.vstack((jacp[:, dadr], jacr[:, dadr]))
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
        dq += 0.1 * (np.eye(7) - np.linalg.pinv(jac) @ jac) @ (Q_HOME - q)
        q = np.clip(q + dq, lo, hi)
    if np.linalg.norm(err) > 1e-4:
        res = float(np.linalg.norm(err))
        raise RuntimeError(
            f"pose {np.round(pos, 3).tolist()} is not reachable (IK residual {res:.2e})"
        )
    return q
