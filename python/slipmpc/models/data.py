"""Adapter from the collected HDF5 data set to :class:`~slipmpc.models.windows.Trial` arrays.

Provisional reader (used until :mod:`slipmpc.data` offers one): one group per trial holding
per-step datasets; tactile frames of one finger (48 values) are taken from the dataset
``tactile`` ([T, 2, 48] or [T, 96] for both fingers, or [T, 48]).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from slipmpc import InputError

from .runtime import ModelFileError
from .windows import TACTILE_DIM, Trial

FINGER = 0
"""The finger whose 48 values the models use (0 = left/+y pad)."""

_ALIASES = {
    "tactile": ("tactile", "tactile_frames", "frames"),
    "robot": ("twist", "measured_twist", "robot_twist", "robot"),
    "action": ("command", "commanded_twist", "action", "actions", "cmd_twist"),
    "slip": ("slip", "slip_label", "labels"),
    "rotation_deg": ("rotation_deg", "rotation"),
}


def _finger_frames(arr: np.ndarray, finger: int, where: str) -> np.ndarray:
    a = np.asarray(arr, dtype=np.float32)
    if a.ndim == 3 and a.shape[2] == TACTILE_DIM:
        return a[:, finger]
    if a.ndim == 2 and a.shape[1] == TACTILE_DIM:
        return a
    if a.ndim == 2 and a.shape[1] % TACTILE_DIM == 0:
        return a[:, finger * TACTILE_DIM : (finger + 1) * TACTILE_DIM]
    raise InputError(
        f"{where}: tactile must be [T, 48], [T, fingers, 48] or [T, fingers·48], got "
        f"{list(a.shape)}"
    )


def _pick(group: object, key: str, where: str, required: bool = True) -> np.ndarray | None:
    for name in _ALIASES[key]:
        if name in group:  # type: ignore[operator]
            return np.asarray(group[name])  # type: ignore[index]
    if required:
        raise InputError(
            f"{where}: no dataset for {key} (looked for {list(_ALIASES[key])}; found "
            f"{sorted(group.keys())})"  # type: ignore[attr-defined]
        )
    return None


def load_trials(
    paths: str | Path | Sequence[str | Path], finger: int = FINGER, limit: int | None = None
) -> list[Trial]:
    """Read every trial of one or more HDF5 files (trial ids prefixed by the file stem when
    several files are given).

    Raises:
        ModelFileError: a file is missing or not HDF5.
        InputError: a group lacks a required dataset or has inconsistent shapes.
    """
    import h5py

    if isinstance(paths, str | Path):
        paths = [paths]
    trials: list[Trial] = []
    for path in paths:
        p = Path(path)
        if not p.is_file():
            raise ModelFileError(f"data set {str(p)!r} does not exist (run `slipmpc collect`)")
        try:
            f = h5py.File(p, "r")
        except OSError as e:
            raise ModelFileError(f"data set {str(p)!r} is not a readable HDF5 file: {e}") from e
        with f:
            for name in sorted(f.keys()):
                g = f[name]
                if not isinstance(g, h5py.Group):
                    continue
                where = f"{p.name}:{name}"
                obj = g.attrs.get("object", g.attrs.get("object_name"))
                if obj is None:
                    raise InputError(f"{where}: group has no 'object' attribute")
                if isinstance(obj, bytes):
                    obj = obj.decode()
                tid = name if len(paths) == 1 else f"{p.stem}/{name}"
                trials.append(
                    Trial(
                        trial_id=tid,
                        object_name=str(obj),
                        tactile=_finger_frames(_pick(g, "tactile", where), finger, where),
                        robot=_pick(g, "robot", where),
                        action=_pick(g, "action", where),
                        slip=_pick(g, "slip", where),
                        rotation_deg=_pick(g, "rotation_deg", where, required=False),
                    )
                )
                if limit is not None and len(trials) >= limit:
                    return trials
    return trials


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file (data set provenance in the model card)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
