"""Argument types shared by the command lines (``slipmpc``, its ``robot`` subcommand and the
model commands)."""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path

#: Options whose value is a position (``x,y,z``), which may start with a minus sign.
POSITION_OPTIONS = frozenset({"--start", "--goal"})
_NEGATIVE_VALUE = re.compile(r"-(\.?\d|inf|nan)", re.IGNORECASE)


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


def join_negative_positions(argv: Sequence[str]) -> list[str]:
    """``--goal -0.5,0,0.3`` → ``--goal=-0.5,0,0.3``.

    argparse takes a value that starts with ``-`` and is not a plain number for another
    option ("expected one argument"); a position with a negative first coordinate is such a
    value, so it is joined to its option before parsing. Tokens after ``--`` are left alone.
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token == "--":
            out.extend(argv[i:])
            break
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if token in POSITION_OPTIONS and _NEGATIVE_VALUE.match(nxt):
            out.append(f"{token}={nxt}")
            i += 2
            continue
        out.append(token)
        i += 1
    return out


def _integer(text: str, low: int, expected: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if v < low:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {v}")
    return v


def positive_int(text: str) -> int:
    """An integer ≥ 1 (argparse type)."""
    return _integer(text, 1, "a positive integer")


def nonneg_int(text: str) -> int:
    """An integer ≥ 0 (argparse type)."""
    return _integer(text, 0, "an integer >= 0")


def bounded_int(low: int, high: int) -> Callable[[str], int]:
    """An argparse type: an integer in [low, high]."""

    def parse(text: str) -> int:
        v = _integer(text, low, f"an integer in [{low}, {high}]")
        if v > high:
            raise argparse.ArgumentTypeError(f"expected an integer in [{low}, {high}], got {v}")
        return v

    parse.__name__ = f"integer in [{low}, {high}]"  # argparse names the type in errors
    return parse


def _number(text: str, ok: Callable[[float], bool], expected: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if not ok(v):  # NaN fails every range
        raise argparse.ArgumentTypeError(f"expected {expected}, got {v}")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0 (argparse type)."""
    return _number(text, lambda v: 0.0 < v < math.inf, "a finite number > 0")


def unit_interval(text: str) -> float:
    """A number in (0, 1]: a probability threshold, a dynamics factor (argparse type)."""
    return _number(text, lambda v: 0.0 < v <= 1.0, "a number in (0, 1]")


def path(text: str) -> Path:
    """A path that is not empty (argparse type): ``Path("")`` would be the current directory."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty one ('.' for here)")
    return Path(text)


def file_path(text: str) -> Path:
    """A path to a file (argparse type): not empty, and not ending in a separator, which
    ``Path`` drops (``plots/`` would be written as a file named ``plots``)."""
    if text.endswith(("/", "\\")) or text.rstrip("/\\") in ("", ".", ".."):
        raise argparse.ArgumentTypeError(
            f"expected the path of a file (e.g. plots/trial.png), got {text!r}"
        )
    return path(text)


def name_list(text: str, flag: str) -> list[str]:
    """The names of a comma-separated option (``TM-1,TM-2``), stripped; ValueError on an empty
    list or an empty name in it (``TM-1,,TM-3``: a name left out by mistake, not dropped)."""
    items = [t.strip() for t in text.split(",")]
    if not all(items):
        what = "names nothing" if not any(items) else f"has an empty name in {text!r}"
        raise ValueError(f"{flag} {what}; give names separated by single commas")
    return items


def check_proactive_flags(ensemble: bool | None, precision: str | None, controller: str) -> None:
    """Refuse ``--ensemble`` / ``--no-ensemble`` (``ensemble`` not None) and ``--precision``
    for a controller other than the proactive one, which alone scores plans with rollouts
    (ValueError): the others would run as if they had not been given."""
    if controller == "proactive":
        return
    if ensemble is not None:
        flag = "--ensemble" if ensemble else "--no-ensemble"
        raise ValueError(f"{flag} is for the proactive controller, not {controller}")
    if precision is not None:
        raise ValueError(
            f"--precision chooses the proactive controller's rollout graph; {controller} has none"
        )
