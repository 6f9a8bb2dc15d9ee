"""What the world, the models and the controllers agree on: shapes, units, limits, observations.

The lowest layer of the package: it imports neither MuJoCo nor torch, so that a controller on a
real arm can use everything above it without the simulator. The shape constants come from the
compiled core (``slipmpc._core``), which checks every array against them.

Units: tactile values in newtons (per taxel: shear x, shear y, normal z; see
:mod:`slipmpc.sim.tactile` for the frames), twists ``[v_x, v_y, v_z, ω_x, ω_y, ω_z]`` in m/s and
rad/s in the robot base frame, forces in newtons per finger, angles in degrees where named
``_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from slipmpc._core import CONTEXT, HORIZON, MAX_TACTILE, STATE_NAMES, TACTILE_DIM, TWIST_DIM

FINGER = 0
"""The finger whose 48 tactile values the models read (0: the pad on the hand's +y side)."""
SLIP_THRESHOLD_DEG = 6.0
"""In-hand rotation (degrees) beyond which an object counts as slipped (the paper's RTS/MOR)."""
MHZ2_MIN_FORCE = 6.8
"""N per finger, the force-controlled gripper's least force: an SMC MHZ2-16D (34 N per finger
at 0.5 MPa, external gripping) at its lowest operating pressure, 0.1 MPa."""
MHZ2_MAX_FORCE = 47.6
"""N per finger, the force-controlled gripper's largest force: the MHZ2-16D at 0.7 MPa."""

# Franka Control Interface limits of the Cartesian motion generator (libfranka docs).
MAX_LINEAR_SPEED = 1.7
"""m/s, largest TCP speed."""
MAX_ANGULAR_SPEED = 2.5
"""rad/s, largest TCP angular speed."""
MAX_LINEAR_ACCELERATION = 13.0
"""m/s², largest TCP acceleration."""
MAX_ANGULAR_ACCELERATION = 25.0
"""rad/s², largest TCP angular acceleration."""
MAX_LINEAR_JERK = 6500.0
"""m/s³, largest TCP jerk."""
MAX_ANGULAR_JERK = 12500.0
"""rad/s³, largest TCP angular jerk."""
MAX_JOINT_SPEED: tuple[float, ...] = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
"""rad/s per joint (libfranka ``kMaxJointVelocity``)."""


@dataclass(frozen=True)
class Observation:
    """What the robot observes at the end of a control period.

    Attributes:
        tactile: [2, 48] float64, N; finger 0 (+y side) and finger 1; per taxel (shear x,
            shear y, normal z).
        twist: [6] measured TCP twist (m/s, rad/s), base frame.
        hand_pos: [3] TCP position, m, base frame.
        hand_quat: [4] TCP orientation quaternion (w, x, y, z), base frame.
        rotation_deg: in-hand rotation of the object about the grip axis (hand y) relative
            to the start of the motion, degrees (positive about +y of the hand); NaN where
            nothing measures it (a real arm without a camera on the object).
        slip: ``|rotation_deg| > SLIP_THRESHOLD_DEG``.
        time: s since the start of the task motion.
        step: control steps taken since the start of the task motion.
        done: the motion is over: the reference has been executed, the object was dropped, or
            the arm aborted the motion (``fault``).
        dropped: the object left the grasp.
        grip_force: applied grip force per finger, N.
        fault: why the arm aborted the motion, as a Franka reports it (a joint or Cartesian
            limit the command would break); '' while it runs.
        crushed: the grip force has exceeded the object's safe force at some time in the
            trial (the packet would be dented or its contents broken).
        slide_deg: of ``rotation_deg``, the part by which the object has slid over the pads'
            skin, degrees: the rest is the skin's elastic turn, which springs back (NaN where
            nothing measures it).
    """

    tactile: NDArray[np.float64]
    twist: NDArray[np.float64]
    hand_pos: NDArray[np.float64]
    hand_quat: NDArray[np.float64]
    rotation_deg: float
    slip: bool
    time: float
    step: int
    done: bool
    dropped: bool
    grip_force: float
    fault: str = ""
    crushed: bool = False
    slide_deg: float = float("nan")


__all__ = [
    "CONTEXT",
    "FINGER",
    "HORIZON",
    "MAX_ANGULAR_ACCELERATION",
    "MAX_ANGULAR_JERK",
    "MAX_ANGULAR_SPEED",
    "MAX_JOINT_SPEED",
    "MAX_LINEAR_ACCELERATION",
    "MAX_LINEAR_JERK",
    "MAX_LINEAR_SPEED",
    "MAX_TACTILE",
    "MHZ2_MAX_FORCE",
    "MHZ2_MIN_FORCE",
    "SLIP_THRESHOLD_DEG",
    "STATE_NAMES",
    "TACTILE_DIM",
    "TWIST_DIM",
    "Observation",
]
