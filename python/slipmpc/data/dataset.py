"""The HDF5 layout of a collected data set, and its reader.

One file, one group per trial, named ``trial_00000`` … (index in the collection plan).
Row ``t`` of every per-step dataset is the observation at control step ``t`` (step 0 =
start of the motion, after the grasp), ``T = steps + 1`` rows, 20 Hz by default:

============== ============ ======= ==========================================================
dataset        shape        dtype   meaning (units)
============== ============ ======= ==========================================================
``tactile``    [T, 2, 48]   float32 both fingers' frames, N; per taxel (shear x, shear y,
                                    normal z), see :mod:`slipmpc.sim.tactile`; finger 0 is
                                    the one the models use
``twist``      [T, 6]       float32 measured TCP twist (m/s, rad/s), base frame
``command``    [T, 6]       float32 twist commanded *after* observing row t (reached at the
                                    end of the next period); last row zeros
``hand_pose``  [T, 7]       float32 TCP position (m) and quaternion (w, x, y, z), base frame
``rotation_deg`` [T]        float32 in-hand rotation about the grip axis, degrees
``slip``       [T]          uint8   1 when |rotation_deg| > 6° (the paper's RTS criterion)
``slide_deg``  [T]          float32 of rotation_deg, the part slid over the pads' skin (the rest
                                    is the skin's elastic turn), degrees
``sliding``    [T]          uint8   the slip label the models learn: 1 while the object slides
                                    over the skin (:func:`sliding_label`)
``time``       [T]          float32 s since the start of the motion
``grip_force`` [T]          float32 applied grip force per finger, N
============== ============ ======= ==========================================================

Group attributes: ``object`` (name), ``object_size`` [3] m, ``object_mass`` kg,
``object_com_offset`` [3] m, ``object_friction``, ``object_safe_force`` N, ``index``, ``seed``
(the trial's own
seed), ``motion_kind`` (``trapezoid``/``smooth``), ``motion`` (tm1/tm2/tm3 or ``random``),
``v_max``, ``accel_time`` (trapezoids), ``start`` [3], ``yaw0`` rad, ``gripper``,
``grip_force`` N, ``dropped``, ``complete`` (always true in a finished file). A randomised trial
(``collect --randomise``) also has ``randomised`` (true), ``nominal_object_json`` (the catalogue
object; the ``object_*`` attributes hold the one simulated), ``sensor_gain`` [2],
``sensor_drift`` [2] N/s and ``command_latency`` s.

File attributes: ``format_version``, ``seed``, ``n_trials``, ``objects`` (names),
``control_period`` s, ``timestep`` s, ``slip_threshold_deg``, ``slipmpc_version``,
``mujoco_version``, ``h5py_version``, ``numpy_version``; ``randomisation_json`` (the ranges) in a
randomised collection only. The randomisation's attributes extend format 2 compatibly: a reader
of format 2 ignores them, and files without them are as before.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FORMAT_VERSION = 2
"""2: compliant pads, sub-rate arm interface, pneumatic gripper, slide and sliding (world v2);
1: the first world (rigid pads), whose files this version refuses."""
STEP_DATASETS: tuple[str, ...] = (
    "tactile",
    "twist",
    "command",
    "hand_pose",
    "rotation_deg",
    "slip",
    "slide_deg",
    "sliding",
    "time",
    "grip_force",
)
SLIDE_RATE_DEG = 0.2
"""Degrees per control step (4°/s at 20 Hz) of slide over the skin above which an object is
sliding: 2.5× the largest step seen in trials where nothing slips (elastic sway, 0.08°)."""


def sliding_label(slide_deg: NDArray[np.floating[Any]], dropped: bool) -> NDArray[np.bool_]:
    """The slip label of each step of a trial, [T] bool: the object slid over the skin by more
    than :data:`SLIDE_RATE_DEG` since the step before (either way), or it has been dropped (the
    last step of a trial that ends in a drop, and every step after).

    Slip *to come*, not slip had: an object at rest beyond 6° is not sliding, and the skin's
    elastic turn, which springs back, is not slip.
    """
    s = np.asarray(slide_deg, dtype=np.float64)
    out = np.zeros(s.shape, dtype=bool)
    if s.size > 1:
        out[1:] = np.abs(np.diff(s)) > SLIDE_RATE_DEG
    if dropped and s.size:
        out[-1] = True
    return out


TRIAL_PREFIX = "trial_"


class DatasetError(ValueError):
    """A data set file is missing, unreadable or not in the expected layout."""


def trial_name(index: int) -> str:
    """Group name of trial ``index``."""
    return f"{TRIAL_PREFIX}{index:05d}"


@dataclass
class TrialData:
    """One trial read back from the file (arrays as stored; see the module docstring).

    Attributes:
        name: group name.
        object: object name.
        tactile: [T, 2, 48] N.
        twist: [T, 6] measured twist.
        command: [T, 6] commanded twist.
        hand_pose: [T, 7] position (m) + quaternion (w, x, y, z).
        rotation_deg: [T] degrees.
        slip: [T] bool, |rotation| > 6°.
        slide_deg: [T] degrees slid over the skin.
        sliding: [T] bool, the slip label (:func:`sliding_label`).
        time: [T] s.
        grip_force: [T] N.
        attrs: all group attributes.
    """

    name: str
    object: str
    tactile: NDArray[np.float32]
    twist: NDArray[np.float32]
    command: NDArray[np.float32]
    hand_pose: NDArray[np.float32]
    rotation_deg: NDArray[np.float32]
    slip: NDArray[np.bool_]
    slide_deg: NDArray[np.float32]
    sliding: NDArray[np.bool_]
    time: NDArray[np.float32]
    grip_force: NDArray[np.float32]
    attrs: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.rotation_deg.shape[0])

    def finger(self, k: int = 0) -> NDArray[np.float32]:
        """Frames of finger ``k`` only, [T, 48]."""
        if k not in (0, 1):
            raise DatasetError(f"finger must be 0 or 1, got {k!r}")
        return self.tactile[:, k]


def _attr(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _open(path: str | Path) -> Any:
    import h5py

    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"data set {str(p)!r} does not exist (run `slipmpc collect`)")
    try:
        return h5py.File(p, "r")
    except OSError as exc:
        raise DatasetError(f"{str(p)!r} is not a readable HDF5 file: {exc}") from exc


# Per-step shape after the step axis, for every dataset of a trial group.
_STEP_SHAPES: dict[str, tuple[int, ...]] = {
    "tactile": (2, 48),
    "twist": (6,),
    "command": (6,),
    "hand_pose": (7,),
    "rotation_deg": (),
    "slip": (),
    "slide_deg": (),
    "sliding": (),
    "time": (),
    "grip_force": (),
}


def read_group(name: str, g: Any) -> TrialData:
    """Read one trial group.

    Raises:
        DatasetError: a dataset missing, of the wrong shape or ragged, no steps, a value that
            is not finite, a trial not marked complete, or data that cannot be read (a
            corrupt block).
    """
    missing = [k for k in STEP_DATASETS if k not in g]
    if missing:
        raise DatasetError(f"{name}: missing dataset(s) {missing}; expected {list(STEP_DATASETS)}")
    try:
        arr = {k: np.asarray(g[k]) for k in STEP_DATASETS}
    except OSError as exc:  # h5py's report of a corrupt chunk names neither file nor trial
        raise DatasetError(f"{name}: cannot read its data ({exc}); the file is damaged") from exc
    for k, v in arr.items():
        want = _STEP_SHAPES.get(k)
        if want is not None and (v.ndim != 1 + len(want) or v.shape[1:] != want):
            shape = "[T" + "".join(f", {d}" for d in want) + "]"
            raise DatasetError(f"{name}: {k} must be {shape}, got {list(v.shape)}")
    lengths = {k: v.shape[0] for k, v in arr.items()}
    if len(set(lengths.values())) != 1:
        raise DatasetError(f"{name}: datasets have different lengths {lengths}")
    if not next(iter(lengths.values())):
        raise DatasetError(f"{name}: the trial has no steps")
    for k, v in arr.items():
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise DatasetError(f"{name}: {k} holds values that are not finite (NaN or inf)")
    attrs = {k: _attr(v) for k, v in g.attrs.items()}
    if attrs.get("complete") is False:
        raise DatasetError(f"{name}: the trial is not marked complete")
    return TrialData(
        name=name,
        object=str(attrs.get("object", "")),
        tactile=arr["tactile"],
        twist=arr["twist"],
        command=arr["command"],
        hand_pose=arr["hand_pose"],
        rotation_deg=arr["rotation_deg"],
        slip=arr["slip"].astype(bool),
        slide_deg=arr["slide_deg"],
        sliding=arr["sliding"].astype(bool),
        time=arr["time"],
        grip_force=arr["grip_force"],
        attrs=attrs,
    )


def iter_trials(path: str | Path, objects: Sequence[str] | None = None) -> Iterator[TrialData]:
    """Yield the trials of a data set file in index order, optionally only of ``objects``.

    Raises:
        DatasetError: missing/unreadable file or malformed group.
    """
    from slipmpc.sim.objects import canonical_name

    want = None if objects is None else {canonical_name(o) for o in objects}
    with _open(path) as f:
        _check_layout(path, f)
        for name in sorted(k for k in f if k.startswith(TRIAL_PREFIX)):
            g = f[name]
            obj = str(_attr(g.attrs.get("object", "")))
            if want is not None and canonical_name(obj) not in want:
                continue
            yield read_group(name, g)


def check_format_version(path: str | Path, f: Any) -> None:
    """DatasetError when the open file ``f`` says it is in another format than this slipmpc's
    (a file without the attribute is taken as this format)."""
    version = _attr(f.attrs.get("format_version"))
    if version is None:
        return
    if not isinstance(version, int) or isinstance(version, bool):
        shown = repr(version.tolist() if isinstance(version, np.ndarray) else version)[:60]
        raise DatasetError(
            f"{str(path)!r}: its format_version attribute is {shown}, not a format number; "
            "not a slipmpc data set"
        )
    if version != FORMAT_VERSION:
        why = (
            ": it was collected in the earlier simulated world (rigid pads, no slide label), "
            "whose trials the current world does not reproduce; collect it again"
            if version == 1
            else ""
        )
        raise DatasetError(
            f"{str(path)!r} is in data set format {version}; this slipmpc reads format "
            f"{FORMAT_VERSION}{why}"
        )


def _check_layout(path: str | Path, f: Any) -> None:
    """DatasetError unless ``f`` is a data set file of this format with all its trials."""
    names = [k for k in f if k.startswith(TRIAL_PREFIX)]
    if not names:
        raise DatasetError(
            f"{str(path)!r} holds no trial groups ({TRIAL_PREFIX}*): not a slipmpc data set"
        )
    check_format_version(path, f)
    expected = _attr(f.attrs.get("n_trials"))
    if expected is not None and int(expected) != len(names):
        raise DatasetError(
            f"{str(path)!r} says it holds {expected} trials but has {len(names)}: it is "
            "incomplete or was edited"
        )


def load(path: str | Path, objects: Sequence[str] | None = None) -> list[TrialData]:
    """All trials of a data set file (see :func:`iter_trials`)."""
    return list(iter_trials(path, objects))


def file_attrs(path: str | Path) -> dict[str, Any]:
    """File-level attributes (seed, rates, versions, …)."""
    with _open(path) as f:
        return {k: _attr(v) for k, v in f.attrs.items()}


def slip_statistics(trials: Sequence[TrialData]) -> dict[str, dict[str, float]]:
    """Per object and overall: trials, steps, share of steps beyond 6° and of trials that get
    there, share of sliding steps (the models' label) and of trials with any, share dropped,
    mean max |rotation| (degrees)."""
    groups: dict[str, list[TrialData]] = {}
    for t in trials:
        groups.setdefault(t.object, []).append(t)
    groups["ALL"] = list(trials)
    out: dict[str, dict[str, float]] = {}
    for name, ts in groups.items():
        if not ts:
            continue
        steps = sum(len(t) for t in ts)
        out[name] = {
            "trials": len(ts),
            "steps": steps,
            "slip_step_share": float(sum(int(t.slip.sum()) for t in ts) / max(steps, 1)),
            "slip_trial_share": float(np.mean([bool(t.slip.any()) for t in ts])),
            "sliding_step_share": float(sum(int(t.sliding.sum()) for t in ts) / max(steps, 1)),
            "sliding_trial_share": float(np.mean([bool(t.sliding.any()) for t in ts])),
            "dropped_share": float(np.mean([bool(t.attrs.get("dropped", False)) for t in ts])),
            "mean_max_rotation_deg": float(
                np.mean([float(np.max(np.abs(t.rotation_deg))) for t in ts])
            ),
        }
    return out
