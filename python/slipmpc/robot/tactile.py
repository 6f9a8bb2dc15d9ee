"""Tactile sources for the robot loop: a replayed HDF5 trial, and a XELA uSkin stream.

A frame is what the controllers read (docs/DESIGN.md §2, :mod:`slipmpc.sim.tactile`): per
finger 48 values in newtons, ``[taxel0.x, taxel0.y, taxel0.z, taxel1.x, …]``, taxel
``k = row * 4 + col``, ``row`` along the sensor ``y`` (row 0 nearest the palm), ``col`` along
the sensor ``x`` (col 0 at the most negative ``x``); ``z`` is the normal, positive when the taxel
is pressed; ``x, y`` are the shear, ``y`` along the finger towards its tip, ``x = y × z``.
Finger 0 is the pad on the hand's ``+y`` side (the models read it), finger 1 its mirror.

* :class:`ReplayTactile` plays the frames of one trial of a data set file
  (:mod:`slipmpc.data.dataset`, format 2), one per control step.
* :func:`uskin_to_frame` maps one uSkin pad's 16 taxels × (x, y, z) onto that order and those
  units with a :class:`UskinCalibration` (taxel order, axis signs and swap, baseline,
  sensitivity); :class:`UskinTactileSource` turns a :class:`UskinStream` — the adapter a
  driver implements, e.g. over XELA's server — into a source. No driver ships here: none could
  be tested without the sensor.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from slipmpc._core import MAX_TACTILE
from slipmpc.contract import TACTILE_DIM

from .loop import LoopTimeoutError

if TYPE_CHECKING:
    from slipmpc.data.dataset import TrialData

TAXELS = 16
FINGERS = 2


@dataclass(frozen=True)
class TactileFrame:
    """Both pads' frames at one instant.

    Attributes:
        frames: [2, 48] float64, N (finger 0, finger 1).
        stamp: s, when the sample was taken (the source's monotonic clock).
        index: the sample's number in its stream (a replay's row).
    """

    frames: NDArray[np.float64]
    stamp: float
    index: int = 0


@runtime_checkable
class TactileSource(Protocol):
    """Where a real-arm backend takes its tactile frames from."""

    def start(self) -> None:
        """Open the stream (called once, before the task's first frame)."""
        ...

    def read(self) -> TactileFrame:
        """The newest frames.

        Raises:
            LoopTimeoutError: the newest sample is older than the source allows (the stream
                stopped).
        """
        ...

    def close(self) -> None:
        """Release the stream (idempotent)."""
        ...

    def describe(self) -> dict[str, object]:
        """What it is, for result files."""
        ...


class ReplayTactile:
    """The tactile frames of one recorded trial, one per :meth:`read` (one per control step).

    Args:
        path: a data set file (:mod:`slipmpc.data.dataset`).
        trial: the trial's group name (``trial_00003``) or its position in the file.
        at_end: ``hold`` the last frame once the recording has run out (default), or ``stop``
            (:class:`LoopTimeoutError`: the loop stops safely).

    Raises:
        slipmpc.data.dataset.DatasetError: the file or trial is missing or malformed (the
            message says which; a ValueError).
        ValueError: a bad ``at_end``.
    """

    def __init__(self, path: str | Path, trial: str | int = 0, at_end: str = "hold") -> None:
        if at_end not in ("hold", "stop"):
            raise ValueError(f"at_end must be 'hold' or 'stop', got {at_end!r}")
        self.path = Path(path)
        self.at_end = at_end
        self.trial: TrialData = _find_trial(self.path, trial)
        self.frames: NDArray[np.float64] = np.asarray(self.trial.tactile, dtype=np.float64)
        from slipmpc.data.dataset import DatasetError

        peak = float(np.abs(self.frames).max(initial=0.0))
        if peak > MAX_TACTILE:  # found now, not by the controller some seconds into a motion
            raise DatasetError(
                f"{self.path}: trial {self.trial.name!r} holds tactile values up to {peak:.3g} N, "
                f"beyond the ±{MAX_TACTILE:g} N a controller accepts"
            )
        self._next = 0

    def start(self) -> None:
        """Rewind to the first frame."""
        self._next = 0

    def read(self) -> TactileFrame:
        """The next recorded frame (the last one again once ``hold``-ing)."""
        n = len(self.frames)
        if self._next >= n:
            if self.at_end == "stop":
                raise LoopTimeoutError(
                    f"the replayed trial {self.trial.name} of {self.path} has run out "
                    f"after {n} frames"
                )
            i = n - 1
        else:
            i = self._next
        self._next += 1
        return TactileFrame(self.frames[i].copy(), time.monotonic(), i)

    def close(self) -> None:
        """Nothing to release."""

    def describe(self) -> dict[str, object]:
        """The file and trial."""
        return {
            "kind": "replay",
            "path": str(self.path),
            "trial": self.trial.name,
            "object": self.trial.object,
            "frames": len(self.frames),
            "at_end": self.at_end,
        }


def _find_trial(path: Path, trial: str | int) -> TrialData:
    """Trial ``trial`` (group name or position) of a data set file, read with
    :func:`slipmpc.data.dataset.read_group` (the file opened here: the data module's iterator
    resolves object names through the simulation's catalogue, which a replay does not need)."""
    import h5py

    # imported here, not at the top: slipmpc.data's __init__ brings in the collector and with
    # it MuJoCo, which only a replay (a development source) should cost
    from slipmpc.data.dataset import TRIAL_PREFIX, DatasetError, check_format_version, read_group

    if not path.is_file():
        what = "is not a regular file" if path.exists() else "does not exist"
        raise DatasetError(
            f"data set {str(path)!r} {what} (a data set is an HDF5 file recorded with "
            "`slipmpc collect`)"
        )
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{str(path)!r} is not a readable HDF5 file: {exc}") from exc
    with f:
        check_format_version(path, f)
        names = sorted(k for k in f if k.startswith(TRIAL_PREFIX))
        if isinstance(trial, int) and not isinstance(trial, bool) and 0 <= trial < len(names):
            return read_group(names[trial], f[names[trial]])
        if isinstance(trial, str) and trial in names:
            return read_group(trial, f[trial])
    shown = names[:5] + (["…"] if len(names) > 5 else [])
    where = f"by name {shown} or by position 0..{len(names) - 1}" if names else "none"
    raise DatasetError(
        f"{str(path)!r} has no trial {trial!r}; it holds {len(names)} trials ({where})"
    )


@dataclass(frozen=True)
class UskinCalibration:
    """How one uSkin pad's stream maps onto this project's frame of that finger.

    A XELA uSkin 4 × 4 pad reports 16 taxels × (x, y, z), in the order its driver gives them
    (XELA's software: ``[x1, y1, z1, …, x16, y16, z16]``), as raw counts (a baseline of
    several thousand and a few counts per mN) or, calibrated, in newtons. Where the pad sits
    on the finger decides the rest; find it once per mounting by pressing single taxels and
    dragging along the finger (docs/robot.md, "uSkin").

    Attributes:
        order: [16] for each of this project's taxels ``k = row * 4 + col`` the index
            (0..15) of the stream's taxel at that place.
        swap_xy: the stream's x axis runs along this project's ``y`` (the pad is turned by a
            quarter).
        sign: [3] +1/−1 per project axis (x, y, z) after the swap: −1 where the stream's axis
            points the other way (its z must come out positive when pressed).
        baseline: [16, 3] the stream's readings with nothing touching, in stream order and
            axes, subtracted first (None: zero, e.g. a stream already zeroed by its driver).
        sensitivity: N per count, per project axis (x, y, z) or one for all (1: the stream is
            in newtons already).
    """

    order: tuple[int, ...] = tuple(range(TAXELS))
    swap_xy: bool = False
    sign: tuple[float, float, float] = (1.0, 1.0, 1.0)
    baseline: NDArray[np.float64] | None = None
    sensitivity: float | tuple[float, float, float] = 1.0

    def __post_init__(self) -> None:
        if sorted(self.order) != list(range(TAXELS)):
            raise ValueError(
                f"UskinCalibration.order must be a permutation of 0..15 (one stream taxel for "
                f"each of the 16 places), got {list(self.order)!r}"
            )
        if len(self.sign) != 3 or any(s not in (1.0, -1.0) for s in self.sign):
            raise ValueError(f"UskinCalibration.sign must be three of +1/-1, got {self.sign!r}")
        sens = np.broadcast_to(np.asarray(self.sensitivity, dtype=np.float64), (3,))
        if not (np.all(np.isfinite(sens)) and np.all(sens > 0)):
            raise ValueError(
                f"UskinCalibration.sensitivity must be one or three finite numbers > 0 (N per "
                f"count), got {self.sensitivity!r}"
            )
        if self.baseline is not None:
            b = np.asarray(self.baseline, dtype=np.float64)
            if b.shape != (TAXELS, 3) or not np.all(np.isfinite(b)):
                raise ValueError(
                    f"UskinCalibration.baseline must be 16 × 3 finite counts (stream order), "
                    f"got shape {b.shape}"
                )
            object.__setattr__(self, "baseline", b)


def uskin_to_frame(
    values: NDArray[np.floating] | Sequence[float], calibration: UskinCalibration | None = None
) -> NDArray[np.float64]:
    """One pad's uSkin reading → this project's 48-value frame of that finger (N).

    Args:
        values: [48] ``[x1, y1, z1, …, x16, y16, z16]`` or [16, 3], in the stream's taxel
            order and axes (counts or N).
        calibration: order, axes, baseline and sensitivity (default: identity, in N).

    Returns:
        [48] float64: ``out[3k + a] = sign[a] · sens[a] · (v − baseline)[order[k], axis(a)]``
        with ``axis = (y, x, z)`` when ``swap_xy`` else ``(x, y, z)``.

    Raises:
        ValueError: not 48 finite numbers (says what came).
    """
    cal = calibration or UskinCalibration()
    try:
        v = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"a uSkin reading must be 48 numbers (16 taxels × x, y, z), got {values!r}"
        ) from None
    if v.shape not in ((TAXELS * 3,), (TAXELS, 3)):
        raise ValueError(
            f"a uSkin reading must be 48 numbers (16 taxels × x, y, z) or [16, 3], got shape "
            f"{v.shape}"
        )
    v = v.reshape(TAXELS, 3)
    if not np.all(np.isfinite(v)):
        raise ValueError("a uSkin reading must be finite (got NaN or inf)")
    if cal.baseline is not None:
        v = v - cal.baseline
    v = v[np.asarray(cal.order)]
    if cal.swap_xy:
        v = v[:, [1, 0, 2]]
    sens = np.broadcast_to(np.asarray(cal.sensitivity, dtype=np.float64), (3,))
    out: NDArray[np.float64] = (v * (np.asarray(cal.sign) * sens)).reshape(TACTILE_DIM)
    return out


@runtime_checkable
class UskinStream(Protocol):
    """What a uSkin driver provides (an adapter over XELA's server, a ROS topic, …): the
    newest reading of the two pads of one gripper."""

    def open(self) -> None:
        """Connect (called once)."""
        ...

    def latest(self) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
        """The newest readings ([16, 3] or [48] each, finger 0 then finger 1, in the stream's
        order and units) and the monotonic time (s) they were received; None before the
        first."""
        ...

    def close(self) -> None:
        """Disconnect (idempotent)."""
        ...


@dataclass
class UskinTactileSource:
    """A :class:`TactileSource` over a :class:`UskinStream`.

    Attributes:
        stream: the driver's adapter.
        calibration: per finger (finger 0, finger 1).
        max_age: s, the oldest reading accepted (beyond it :meth:`read` raises
            :class:`LoopTimeoutError` and the loop stops safely; a uSkin streams at ~100 Hz).
        first_timeout: s to wait for the first reading in :meth:`start`.
    """

    stream: UskinStream
    calibration: tuple[UskinCalibration, UskinCalibration] = field(
        default_factory=lambda: (UskinCalibration(), UskinCalibration())
    )
    max_age: float = 0.1
    first_timeout: float = 2.0
    _count: int = 0

    def __post_init__(self) -> None:
        if len(self.calibration) != FINGERS:
            raise ValueError("UskinTactileSource needs one calibration per finger (two)")
        for name in ("max_age", "first_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"UskinTactileSource.{name} must be a number of s > 0, got {v!r}")

    def start(self) -> None:
        """Open the stream and wait for its first reading."""
        self.stream.open()
        end = time.monotonic() + self.first_timeout
        while self.stream.latest() is None:
            if time.monotonic() > end:
                raise LoopTimeoutError(f"no uSkin reading within {self.first_timeout} s of opening")
            time.sleep(0.005)

    def read(self) -> TactileFrame:
        """The newest readings mapped to frames [2, 48] N."""
        got = self.stream.latest()
        if got is None:
            raise LoopTimeoutError("the uSkin stream has delivered no reading")
        left, right, stamp = got
        age = time.monotonic() - stamp
        if age > self.max_age:
            raise LoopTimeoutError(
                f"the newest uSkin reading is {age * 1e3:.0f} ms old (more than "
                f"{self.max_age * 1e3:.0f} ms): the stream has stopped"
            )
        frames = np.stack(
            [uskin_to_frame(left, self.calibration[0]), uskin_to_frame(right, self.calibration[1])]
        )
        self._count += 1
        return TactileFrame(frames, stamp, self._count)

    def close(self) -> None:
        """Close the stream."""
        self.stream.close()

    def describe(self) -> dict[str, object]:
        """The stream's type and the ages accepted."""
        return {"kind": "uskin", "stream": type(self.stream).__name__, "max_age_s": self.max_age}


__all__ = [
    "ReplayTactile",
    "TactileFrame",
    "TactileSource",
    "UskinCalibration",
    "UskinStream",
    "UskinTactileSource",
    "uskin_to_frame",
]
