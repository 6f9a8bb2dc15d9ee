"""The robot loop, independent of MuJoCo: one 20 Hz loop from a source (tactile frames, the
measured twist) through any controller to a sink (the twist, the grip force), with timing
statistics and a safe stop. See docs/robot.md.

* :mod:`.loop` — :class:`RobotLoop`, :class:`Task`, the :class:`Backend` protocol, results;
* :mod:`.limits` — the Panda's limits: clip (Cartesian), slow or refuse (joints);
* :mod:`.timing` — the pacer and the timing statistics;
* :mod:`.tactile` — tactile sources: HDF5 replay, the XELA uSkin mapping and adapter;
* :mod:`.franky_backend` — a Franka through franky (``pip install 'slipmpc[franky]'``);
* :mod:`.franky_sim` — the franky-sim server as a child process (tests, the CLI);
* :mod:`.mujoco_backend`, :mod:`.trials` — the simulated world and the built-in trials (these
  two import the simulation; nothing else here does).
"""

from .limits import CartesianLimits, JointLimits, LimitError
from .loop import (
    Backend,
    LoopConfig,
    LoopResult,
    LoopTimeoutError,
    RobotLoop,
    Sink,
    Source,
    StopBounds,
    StopReport,
    Task,
)
from .timing import Pacer, TimingStats

__all__ = [
    "Backend",
    "CartesianLimits",
    "JointLimits",
    "LimitError",
    "LoopConfig",
    "LoopResult",
    "LoopTimeoutError",
    "Pacer",
    "RobotLoop",
    "Sink",
    "Source",
    "StopBounds",
    "StopReport",
    "Task",
    "TimingStats",
]
