"""Parallel-jaw grippers: a Franka-hand-like constant-force gripper and an MHZ2-like one.

Both drive the two finger slide joints with equal and opposite forces (N, per finger,
positive = closing). They differ in how the applied force follows the command:

* :class:`ConstantForceGripper` ("franka"): holds the force it was closed with; a force
  command during the motion is rejected, like the Franka hand's grasp action, which has no
  real-time force interface.
* :class:`LaggedForceGripper` ("mhz2"): a pneumatic SMC MHZ2-16D whose force is commanded
  through an electro-pneumatic pressure regulator (SMC ITV class) at run time. The applied force
  follows the command through a dead time, a first-order lag, a force-rate limit and the force
  range of the part ``[min_force, max_force]``.

Why these figures (:class:`GripperParams`; docs/simulation.md): the finger force of a
double-acting MHZ2 is proportional to its chamber pressure (MHZ2-16D: 34 N per finger at
0.5 MPa, 0.1–0.7 MPa operating range, so 6.8–47.6 N). A pressure step travels from the
regulator's pilot valve through 1–2 m of 4 mm tubing (3–6 ms acoustic delay) after a control
cycle and the pilot's own latency: a dead time of tens of milliseconds. The regulator then fills
the tube and chamber through its main valve, which an ITV-class regulator does in about 0.1 s
unloaded; with the line and the gripper's chamber it settles in 0.1–0.3 s: a first-order lag of
about 0.1 s, with the main valve's flow limiting how fast the force can rise.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

from slipmpc.contract import MHZ2_MAX_FORCE, MHZ2_MIN_FORCE
from slipmpc.values import is_real

GripperKind = Literal["franka", "mhz2"]
GRIPPER_KINDS: tuple[str, ...] = ("franka", "mhz2")


class GripperError(ValueError):
    """Invalid gripper kind, parameter or command."""


@dataclass(frozen=True)
class GripperParams:
    """Response parameters of the force-controlled gripper.

    Attributes:
        dead_time: s, pure delay between command and start of the response.
        time_constant: s, first-order lag of the applied force.
        max_rate: N/s, force-rate limit.
        min_force: N, smallest holding force.
        max_force: N, largest force.
    """

    dead_time: float = 0.04
    time_constant: float = 0.1
    max_rate: float = 300.0
    min_force: float = MHZ2_MIN_FORCE
    max_force: float = MHZ2_MAX_FORCE

    def __post_init__(self) -> None:
        for key in ("dead_time", "time_constant", "max_rate", "min_force", "max_force"):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise GripperError(f"GripperParams.{key} must be a finite number >= 0, got {v!r}")
        if self.max_rate <= 0.0 or self.max_force <= self.min_force:
            raise GripperError("GripperParams needs max_rate > 0 and max_force > min_force")


def _check_force(force: float, lo: float, hi: float) -> float:
    if not is_real(force):  # numpy scalars (np.float32(6.0)) are forces too; bools are not
        raise GripperError(f"grip force must be a number (N), got {force!r}")
    f = float(force)
    if not math.isfinite(f):
        raise GripperError(f"grip force must be finite, got {f}")
    if not lo <= f <= hi:
        raise GripperError(f"grip force {f} N outside the allowed range [{lo}, {hi}] N")
    return f


class ConstantForceGripper:
    """Franka-hand-like: a constant grasp force (N per finger) fixed at reset."""

    kind: GripperKind = "franka"
    min_force = 1.0
    max_force = 70.0

    def __init__(self, force: float) -> None:
        self._force = _check_force(force, self.min_force, self.max_force)

    @property
    def force(self) -> float:
        """Currently applied force per finger, N."""
        return self._force

    @property
    def command_force(self) -> float:
        """Last commanded force, N."""
        return self._force

    def command(self, force: float) -> None:
        """Reject run-time force changes (the Franka hand has no real-time force control)."""
        raise GripperError(
            "the 'franka' gripper holds a constant force; use gripper='mhz2' to command the "
            f"grip force at run time (got a command of {force!r} N)"
        )

    def update(self, dt: float) -> float:
        """Advance by ``dt`` s; returns the applied force per finger, N."""
        return self._force


class LaggedForceGripper:
    """MHZ2-like gripper: dead time + first-order lag + rate and range limits.

    Args:
        force: initial (holding) force, N per finger; the response starts settled there.
        params: response parameters.
        dt: physics time step the response is advanced with, s.
    """

    kind: GripperKind = "mhz2"

    def __init__(self, force: float, params: GripperParams, dt: float) -> None:
        self.params = params
        self.min_force = params.min_force
        self.max_force = params.max_force
        f0 = _check_force(force, params.min_force, params.max_force)
        self._dt = dt
        delay = max(0, round(params.dead_time / dt))
        self._line: deque[float] = deque([f0] * delay, maxlen=delay) if delay else deque()
        self._cmd = f0
        self._lagged = f0
        self._force = f0

    @property
    def force(self) -> float:
        """Currently applied force per finger, N."""
        return self._force

    @property
    def command_force(self) -> float:
        """Last commanded force, N."""
        return self._cmd

    def command(self, force: float) -> None:
        """Set a new target force (N per finger), within ``[min_force, max_force]``."""
        self._cmd = _check_force(force, self.params.min_force, self.params.max_force)

    def update(self, dt: float) -> float:
        """Advance one physics step; returns the applied force per finger, N."""
        if self._line.maxlen:
            delayed = self._line[0]
            self._line.append(self._cmd)
        else:
            delayed = self._cmd
        tau = self.params.time_constant
        alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
        self._lagged += alpha * (delayed - self._lagged)
        step = self.params.max_rate * dt
        self._force += max(-step, min(step, self._lagged - self._force))
        return self._force


Gripper = ConstantForceGripper | LaggedForceGripper


def make_gripper(
    kind: str, force: float, dt: float, params: GripperParams | None = None
) -> Gripper:
    """Create a gripper of ``kind`` ("franka" or "mhz2") holding ``force`` N per finger.

    Raises:
        GripperError: unknown kind (lists the valid kinds) or force out of range.
    """
    if kind == "franka":
        return ConstantForceGripper(force)
    if kind == "mhz2":
        return LaggedForceGripper(force, params or GripperParams(), dt)
    raise GripperError(f"unknown gripper kind {kind!r}; valid kinds: {list(GRIPPER_KINDS)}")
