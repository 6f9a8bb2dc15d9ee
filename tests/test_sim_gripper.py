"""Gripper models: constant force and the MHZ2-like lagged response."""

from __future__ import annotations

from itertools import pairwise

import pytest

from slipmpc.sim.gripper import (
    ConstantForceGripper,
    GripperError,
    GripperParams,
    LaggedForceGripper,
    make_gripper,
)

DT = 0.002


def test_constant_force_gripper_rejects_run_time_commands() -> None:
    g = make_gripper("franka", 6.0, DT)
    assert isinstance(g, ConstantForceGripper)
    assert g.update(DT) == 6.0
    with pytest.raises(GripperError, match="use gripper='mhz2'"):
        g.command(10.0)


def test_lagged_gripper_has_dead_time_lag_and_rate_limit() -> None:
    p = GripperParams(dead_time=0.03, time_constant=0.05, max_rate=150.0)
    g = make_gripper("mhz2", 6.0, DT, p)
    assert isinstance(g, LaggedForceGripper)
    g.command(30.0)
    forces = [g.update(DT) for _ in range(400)]  # 0.8 s
    n_dead = round(0.03 / DT)
    assert all(f == pytest.approx(6.0) for f in forces[: n_dead - 1])
    assert forces[n_dead + 5] > 6.0
    rates = [(b - a) / DT for a, b in pairwise(forces)]
    assert max(rates) <= 150.0 + 1e-6
    assert forces[-1] == pytest.approx(30.0, abs=0.1)
    # first-order lag: well below the target one time constant after the dead time
    assert forces[n_dead + round(0.05 / DT)] < 6.0 + 0.7 * 24.0


@pytest.mark.parametrize("bad", [float("nan"), -1.0, 100.0, "strong", True])
def test_force_commands_are_checked(bad: object) -> None:
    g = make_gripper("mhz2", 6.0, DT)
    with pytest.raises(GripperError):
        g.command(bad)  # type: ignore[arg-type]


def test_unknown_kind_lists_valid_kinds() -> None:
    with pytest.raises(GripperError, match=r"valid kinds: \['franka', 'mhz2'\]"):
        make_gripper("robotiq", 6.0, DT)


def test_bad_params() -> None:
    with pytest.raises(GripperError, match="max_force > min_force"):
        GripperParams(min_force=10.0, max_force=5.0)
