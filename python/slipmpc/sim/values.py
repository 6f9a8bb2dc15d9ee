"""The one rule for the numbers the simulation takes as parameters."""

from __future__ import annotations

import numbers

import numpy as np


def is_real(value: object) -> bool:
    """A real number, numpy's scalars included, but not a bool (which Python counts as 0/1)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


__all__ = ["is_real"]
