"""Adapter from the collected HDF5 data set (:mod:`slipmpc.data`) to :class:`Trial` arrays.

The models use one finger's 48 values (finger 0), the measured twist as the robot state,
the commanded twist as the action and, as the slip label the models learn, the data set's
``sliding``: the object slides over the skin at that step
(:func:`slipmpc.data.dataset.sliding_label`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from slipmpc.model_files import ModelFileError

from .windows import Trial

FINGER = 0
"""The finger whose 48 values the models use (0 = left/+y pad)."""


def load_trials(
    paths: str | Path | Sequence[str | Path], finger: int = FINGER, limit: int | None = None
) -> list[Trial]:
    """Read every trial of one or more data set files written by ``slipmpc collect``.

    Trial ids are ``<file stem>/<group name>`` (``train600/trial_00000``), so ids from
    several files never collide and a run's ``split.json`` matches whichever files are read.

    Raises:
        ModelFileError: a file is missing, not HDF5 or not in the data set layout.
    """
    from slipmpc.data.dataset import DatasetError, iter_trials

    if isinstance(paths, str | Path):
        paths = [paths]
    _refuse_repeated([Path(p) for p in paths])
    stems: dict[str, Path] = {}
    for named in map(Path, paths):
        if named.stem in stems and stems[named.stem] != named:
            raise ModelFileError(
                f"data sets {str(stems[named.stem])!r} and {str(named)!r} have the same name: "
                f"trial ids are <file name>/<trial> (a run's split.json lists them), so give "
                f"each data set a name of its own"
            )
        stems[named.stem] = named
    trials: list[Trial] = []
    for path in paths:
        p = Path(path)
        try:
            for td in iter_trials(p):
                tid = f"{p.stem}/{td.name}"
                trials.append(
                    Trial(
                        trial_id=tid,
                        object_name=td.object,
                        tactile=td.finger(finger),
                        robot=td.twist,
                        action=td.command,
                        slip=td.sliding,
                        rotation_deg=td.rotation_deg,
                    )
                )
                if limit is not None and len(trials) >= limit:
                    return trials
        except DatasetError as e:
            raise ModelFileError(str(e)) from e
    return trials


def _refuse_repeated(paths: Sequence[Path]) -> None:
    """ModelFileError if two of ``paths`` hold the same bytes (the same file twice, or a
    copy): its trials would count twice, or land in training and validation both."""
    by_size: dict[int, list[Path]] = {}
    for p in paths:
        try:
            by_size.setdefault(p.stat().st_size, []).append(p)
        except OSError:
            continue  # missing: iter_trials says so
    for same_size in by_size.values():
        seen: dict[str, Path] = {}
        for p in same_size if len(same_size) > 1 else ():
            digest = file_sha256(p)
            if digest in seen:
                raise ModelFileError(
                    f"data sets {str(seen[digest])!r} and {str(p)!r} hold the same bytes: give "
                    f"each data set once"
                )
            seen[digest] = p


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file (data set provenance in the model card)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
