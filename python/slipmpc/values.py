"""The one rule for the numbers the package takes as parameters (the simulation's, the robot
loop's): numpy's scalars count, bools do not."""

from __future__ import annotations

import numbers

import numpy as np


def is_real(value: object) -> bool:
    """A real number, numpy's scalars included, but not a bool (which Python counts as 0/1)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def is_integer(value: object, low: int) -> bool:
    """An integer ≥ ``low``, numpy's included, but not a bool."""
    return (
        isinstance(value, numbers.Integral)
        and not isinstance(value, bool | np.bool_)
        and int(value) >= low
    )


__all__ = ["is_integer", "is_real"]
