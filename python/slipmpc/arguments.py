"""Argument types shared by the command lines (``slipmpc`` and its ``robot`` subcommand)."""

from __future__ import annotations

import argparse
import math


def position(text: str) -> tuple[float, float, float]:
    """``x,y,z`` in metres → a 3-tuple (argparse type)."""
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a position 'x,y,z' in metres (e.g. 0.4,-0.3,0.3), got {text!r}"
        ) from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(
            f"expected three finite numbers 'x,y,z' in metres (e.g. 0.4,-0.3,0.3), got {text!r}"
        )
    return (vals[0], vals[1], vals[2])


def check_ensemble_flag(ensemble: bool | None, controller: str) -> None:
    """Refuse ``--ensemble`` / ``--no-ensemble`` (``ensemble`` not None) for a controller other
    than the proactive one, which alone scores plans (ValueError)."""
    if ensemble is not None and controller != "proactive":
        flag = "--ensemble" if ensemble else "--no-ensemble"
        raise ValueError(f"{flag} is for the proactive controller, not {controller}")
