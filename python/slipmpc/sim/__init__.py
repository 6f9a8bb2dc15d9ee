"""MuJoCo simulation of a Franka Panda with tactile finger pads holding a box.

Public entry points:

* :class:`~slipmpc.sim.env.SlipEnv`, :class:`~slipmpc.sim.env.Observation`,
  :class:`~slipmpc.sim.env.EnvConfig` — the environment (reset/step at 20 Hz);
* :mod:`~slipmpc.sim.objects` — object catalogue (``TRAIN_OBJECTS``, ``TEST_OBJECTS``),
  :func:`~slipmpc.sim.objects.resolve_objects`, TOML user objects;
* :mod:`~slipmpc.sim.trajectories` — velocity profiles, task motions TM-1/2/3, random
  motions;
* :mod:`~slipmpc.sim.tactile` — taxel layout, frame conventions, shear features;
* :mod:`~slipmpc.sim.gripper` — constant-force and MHZ2-like grippers.
"""

from slipmpc.contract import SLIP_THRESHOLD_DEG, Observation
from slipmpc.sim.env import EnvConfig, EnvError, GraspError, SlipEnv
from slipmpc.sim.gripper import GRIPPER_KINDS, GripperError, GripperParams
from slipmpc.sim.objects import (
    ALL_OBJECTS,
    TEST_OBJECTS,
    TRAIN_OBJECTS,
    ObjectSpec,
    ObjectSpecError,
    get_object,
    load_objects_toml,
    resolve_objects,
)
from slipmpc.sim.tactile import FRAME_SIZE, TactileConfig, shear_features
from slipmpc.sim.trajectories import (
    DEFAULT_GOAL,
    DEFAULT_START,
    MOTIONS,
    NOVEL_GOAL,
    NOVEL_START,
    PROFILES,
    TrajectoryError,
    TrapezoidParams,
    reference_twists,
)

__all__ = [
    "ALL_OBJECTS",
    "DEFAULT_GOAL",
    "DEFAULT_START",
    "FRAME_SIZE",
    "GRIPPER_KINDS",
    "MOTIONS",
    "NOVEL_GOAL",
    "NOVEL_START",
    "PROFILES",
    "SLIP_THRESHOLD_DEG",
    "TEST_OBJECTS",
    "TRAIN_OBJECTS",
    "EnvConfig",
    "EnvError",
    "GraspError",
    "GripperError",
    "GripperParams",
    "ObjectSpec",
    "ObjectSpecError",
    "Observation",
    "SlipEnv",
    "TactileConfig",
    "TrajectoryError",
    "TrapezoidParams",
    "get_object",
    "load_objects_toml",
    "reference_twists",
    "resolve_objects",
    "shear_features",
]
