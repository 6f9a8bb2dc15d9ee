"""The MuJoCo world as a robot-loop backend: what :func:`slipmpc.eval.runner.run_trial` runs.

:class:`MujocoBackend` wraps :class:`~slipmpc.sim.env.SlipEnv` for one
:class:`~slipmpc.eval.runner.TrialSpec`: ``start`` resets the world as the runner does (the
controller's gripper and starting force, the task's reference and step limit, the trial's
seed), ``send`` executes one control period, ``read`` returns the observation after it. It is
a lock-step backend (``paced = False``): the world only moves when commanded, so the loop runs
as fast as the simulation, and a run gives the runner's commands bit for bit
(``tests/test_robot_mujoco.py``). ``paced=True`` runs it on the wall clock at 20 Hz instead,
to rehearse a real-time run (the world still moves exactly one period per command).

The one backend allowed to import the simulation (``slipmpc.sim``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipmpc.contract import Observation
from slipmpc.eval.runner import TrialSpec
from slipmpc.sim.env import SlipEnv
from slipmpc.sim.gripper import GRIPPER_KINDS

from .limits import CartesianLimits
from .loop import StopBounds, Task


class MujocoBackend:
    """:class:`~slipmpc.sim.env.SlipEnv` behind the :class:`~slipmpc.robot.loop.Backend`
    protocol.

    Args:
        spec: the trial (object, start and goal, seed); its motion and profile name the task.
        env: the simulation (reused across trials; default a new one).
        paced: run on the wall clock (default: lock-step, like the runner).
    """

    name = "mujoco"
    grippers: tuple[str, ...] = tuple(GRIPPER_KINDS)
    limits = CartesianLimits()

    def __init__(self, spec: TrialSpec, env: SlipEnv | None = None, paced: bool = False) -> None:
        self.spec = spec
        self.env = env or SlipEnv()
        self.paced = paced
        self._obs: Observation | None = None

    def start(self, task: Task, gripper: str, grip_force: float, bounds: StopBounds) -> Observation:
        """Grasp the spec's object with ``gripper`` at ``grip_force`` N and return the
        observation at the start of the motion (the runner's ``env.reset``)."""
        s = self.spec
        self._obs = self.env.reset(
            object=s.object,
            motion=s.motion,
            profile=s.profile,
            start=s.start,
            goal=s.goal,
            reference=task.reference,
            gripper=gripper,
            grip_force=grip_force,
            seed=s.seed,
            max_steps=task.steps,
        )
        return self._obs

    def read(self) -> Observation:
        """The observation after the last period."""
        if self._obs is None:
            raise RuntimeError("MujocoBackend.read() before start()")
        return self._obs

    def send(
        self, twist: NDArray[np.float64], force: float | None, stopping: bool = False
    ) -> NDArray[np.float64]:
        """Execute one control period (``SlipEnv.step``) with ``twist`` slowed along its
        direction where the joints cannot follow it, as the runner does; returns the twist
        executed. A stop ramp after the world aborted the motion has nothing to move: it is
        skipped (and the twist returned as given)."""
        if stopping and self._obs is not None and self._obs.fault:
            return twist
        twist, _ = self.env.slow_to_joint_limits(twist)
        self._obs = self.env.step(twist, force)
        return twist

    def latencies(self) -> list[float]:
        """None measured: a command takes effect over its own period, by construction."""
        return []

    def finish(self) -> None:
        """Nothing to wait for: the world is at rest after the zero command's period."""

    def halt(self) -> None:
        """Nothing to halt: the world moves only when stepped."""

    def close(self) -> None:
        """Nothing to release."""

    def describe(self) -> dict[str, Any]:
        """The trial and the world's rates."""
        return {
            "name": self.name,
            "paced": self.paced,
            "trial": self.spec.to_dict(),
            "control_period": self.env.config.control_period,
            "timestep": self.env.config.timestep,
        }


__all__ = ["MujocoBackend"]
