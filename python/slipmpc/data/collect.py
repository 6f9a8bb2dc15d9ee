"""Open-loop data collection: randomised trials → one HDF5 file (layout: :mod:`.dataset`).

Trials
------
Trial ``i`` of a collection with seed ``S`` handles object ``objects[i % len(objects)]``
(equal numbers per object, as in the paper) and draws everything else from its own seed
``SeedSequence([S, i])``: a start pose in the workspace (TCP x ∈ [0.3, 0.55] m,
y ∈ [−0.35, 0.35] m, z ∈ [0.3, 0.4] m, wrist yaw ∈ [−π/4, π/4]), a constant grip force of
0.8–2 × the object's gentle grasp, and a motion: with probability 0.6 an "automatic" trapezoid
(random task motion TM-1/2/3 and goal, peak speed 0.2–0.7 m/s, acceleration 0.5–3 m/s²),
otherwise a "kinaesthetic"-like smooth motion (2–4 random minimum-jerk segments at 0.1–0.5 m/s
mean speed with yaw changes). A draw the arm could not run (a start pose out of reach, a motion
beyond its joint speed or range limits) is drawn again from the same generator. A trial
therefore depends only on ``(S, i, objects)``: the same seed gives the same file contents,
whatever the number of workers or interruptions.

Safety and resuming
-------------------
One collection writes ``<out>`` at a time: it holds an advisory lock (``flock``) on
``<out>.lock`` for the whole run, and a second one started on the same ``<out>`` fails at once
with a :class:`CollectError` that names the holder, without touching the first one's files.
``<out>`` must be a new path or a regular file (HDF5 needs random access: a FIFO, a device or a
directory is refused before any trial runs); a symbolic link is followed, and the data set, its
parts and its lock live beside the file it points to.

Each worker writes its finished trial to ``<out>.parts/trial_XXXXX.h5`` through a
temporary file and an atomic rename, so a crash or Ctrl-C never leaves a half-written
trial behind. When all trials exist they are merged into a new file beside ``<out>``
(``<out>.<random>.partial``), which is renamed onto ``<out>`` (atomic), and the parts are
removed. A rerun of the same command skips the trials already in the parts directory or in an
existing ``<out>`` (a finished file can thus be extended with more trials); a rerun with a
different seed or object list is refused.

Domain randomisation (``randomise``, off by default) draws each trial's world from its own
generator ``(randomisation seed, S, i)``, apart from the draws above, which it leaves as they
are: the object's properties around its catalogue values, the pads' gain and drift and the
command latency (:class:`~slipmpc.sim.randomise.Randomisation`). The grip force still comes
from the catalogue object, as a collector who knows only the catalogue would set it.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import shutil
import socket
import stat
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from slipmpc.contract import SLIP_THRESHOLD_DEG
from slipmpc.data.dataset import (
    FORMAT_VERSION,
    STEP_DATASETS,
    TRIAL_PREFIX,
    load,
    sliding_label,
    slip_statistics,
    trial_name,
)
from slipmpc.result_files import create_partial, file_kind
from slipmpc.sim.env import EnvConfig, EnvError, SlipEnv, check_clearance
from slipmpc.sim.gripper import ConstantForceGripper
from slipmpc.sim.objects import ObjectSpec, check_holdable
from slipmpc.sim.randomise import Randomisation, TrialEffects
from slipmpc.sim.trajectories import (
    WORKSPACE,
    random_smooth_motion,
    random_trapezoid_motion,
)
from slipmpc.sweep import Backend, run_tasks

START_BOX = ((0.3, 0.55), (-0.35, 0.35), (0.3, 0.4))  # m
YAW_RANGE = (-math.pi / 4, math.pi / 4)  # rad
GRIP_SCALE_RANGE = (0.8, 2.0)
"""The grip force of a trial, as a multiple of the object's gentle grasp: from a little below it
(slip) to twice it (firm)."""
P_TRAPEZOID = 0.6
MAX_DRAWS = 40
"""Draws a trial may take before it is given up as one the world cannot run."""


class CollectError(ValueError):
    """Invalid collection arguments, or an output that belongs to another collection."""


@dataclass(frozen=True)
class TrialPlan:
    """What trial ``index`` does: its object, its own seed and its drawn world (None: the
    nominal one)."""

    index: int
    object: ObjectSpec
    seed: int
    effects: TrialEffects | None = None


@dataclass(frozen=True)
class CollectResult:
    """Outcome of :func:`collect`.

    Attributes:
        path: the HDF5 file.
        n_trials: trials in the file.
        n_new: trials simulated by this call (the rest were resumed).
        wall_time: s spent in this call.
        stats: :func:`~slipmpc.data.dataset.slip_statistics` of the whole file.
    """

    path: Path
    n_trials: int
    n_new: int
    wall_time: float
    stats: dict[str, dict[str, float]]


def data_set_path(out: str | Path) -> Path:
    """The file a collection into ``out`` writes: ``out``, or the file a symbolic link there
    points to (its parts ``<file>.parts`` and lock ``<file>.lock`` are beside it)."""
    out = Path(out)
    return Path(os.path.realpath(out)) if out.is_symlink() else out


def parts_dir(out: str | Path) -> Path:
    """Where a collection into ``out`` keeps its finished trials until the merge."""
    path = data_set_path(out)
    return path.with_name(path.name + ".parts")


def _check_out(out: Path, given: Path) -> None:
    """Refuse an output HDF5 cannot be written to, before any work."""
    try:
        st = os.stat(out)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise CollectError(f"cannot write {str(given)!r}: {exc.strerror}") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise CollectError(
            f"--out {str(given)!r} is {file_kind(st.st_mode)}; a data set is an HDF5 file, "
            "which needs a regular file (random access): give a new path or an existing data set"
        )
    if not os.access(out.parent, os.W_OK | os.X_OK):
        raise CollectError(
            f"cannot write {str(given)!r}: the directory {str(out.parent)!r} is not writable "
            "(the data set, its parts and its lock are created there)"
        )


@contextlib.contextmanager
def writer_lock(out: Path) -> Iterator[Path]:
    """Hold the advisory lock ``<out>.lock`` (``flock``) for the block: one writer at a time.

    Raises:
        CollectError: another process holds it (the message names it, as written in the
            lock file).
    """
    path = out.with_name(out.name + ".lock")
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
    while True:
        try:
            fd = os.open(path, flags, 0o666)
        except OSError as exc:
            raise CollectError(f"cannot create the lock {str(path)!r}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "unknown"
            os.close(fd)
            raise CollectError(
                f"{out} is being written by another collection ({holder}, holding "
                f"{path}); wait for it to finish, or choose another --out"
            ) from None
        try:  # the holder before us may have removed the file: lock the one on disk
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode())
        yield path
    finally:
        path.unlink(missing_ok=True)  # while still holding it
        os.close(fd)


MAX_TRIALS = 1_000_000
"""Most trials one data set is planned for: about two days of simulation on 2 cores (about 7
trials/s), and a plan, built before any trial, of about a minute and 200 MB."""


def plan_trials(
    n: int, objects: Sequence[ObjectSpec], seed: int, randomise: Randomisation | None = None
) -> list[TrialPlan]:
    """The deterministic plan of ``n`` trials over ``objects`` for ``seed`` (and
    ``randomise``'s draws)."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_TRIALS:
        raise CollectError(f"trials must be an integer in [1, {MAX_TRIALS:,}], got {n!r}")
    if not objects:
        raise CollectError("at least one object is needed")
    # HDF5 stores the seed as a 64-bit attribute: a larger one failed only at the merge.
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**64:
        raise CollectError(f"seed must be an integer in [0, 2**64), got {seed!r}")
    if randomise is not None:
        randomise.check(objects)
    out = []
    for i in range(n):
        s = int(np.random.SeedSequence([seed, i]).generate_state(1, dtype=np.uint32)[0])
        obj = objects[i % len(objects)]
        fx = None if randomise is None else randomise.draw(obj, (seed, i))
        out.append(TrialPlan(i, obj, s, fx))
    return out


def run_trial(env: SlipEnv, plan: TrialPlan) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Simulate one planned trial.

    A draw whose start pose the arm cannot reach, whose motion the arm could not execute (a
    joint speed or range limit, checked before the motion and watched during it), or whose grasp
    fails is drawn again from the trial's own generator, so the data hold only what a real
    Franka would have run.

    Returns:
        per-step arrays (see :mod:`slipmpc.data.dataset`) and the group attributes.

    Raises:
        CollectError: no draw in :data:`MAX_DRAWS` could be run (the object cannot be held, or
            the workspace does not suit it); the message says which it was.
    """
    rng = np.random.default_rng(plan.seed)
    fx = plan.effects or TrialEffects()
    world = plan.object if fx.object is None else fx.object
    why: list[str] = []
    for _attempt in range(MAX_DRAWS):
        start = np.array([rng.uniform(*r) for r in START_BOX])
        yaw0 = float(rng.uniform(*YAW_RANGE))
        scale = float(rng.uniform(*GRIP_SCALE_RANGE))
        force = scale * plan.object.gentle_grip_force  # within the gripper's range
        force = min(ConstantForceGripper.max_force, max(ConstantForceGripper.min_force, force))
        if rng.uniform() < P_TRAPEZOID:
            twists, info = random_trapezoid_motion(rng, start, env.config.control_period)
        else:
            twists, info = random_smooth_motion(rng, start, env.config.control_period)
        try:
            obs = env.reset(
                world,
                start=start,
                grip_force=force,
                seed=plan.seed,
                reference=twists,
                yaw=yaw0,
                sensor=fx.sensor,
                latency=fx.latency,
            )
        except (RuntimeError, EnvError) as exc:  # unreachable pose, or a motion beyond the arm
            why.append(str(exc))
            continue
        if obs.done:  # the grasp failed
            why.append(f"the grasp failed with {force:.1f} N ({obs.fault or 'object dropped'})")
            continue
        rows: dict[str, list[Any]] = {k: [] for k in STEP_DATASETS if k != "sliding"}
        while True:
            cmd = np.zeros(6) if obs.done else twists[obs.step]
            rows["tactile"].append(obs.tactile)
            rows["twist"].append(obs.twist)
            rows["command"].append(cmd)
            rows["hand_pose"].append(np.concatenate((obs.hand_pos, obs.hand_quat)))
            rows["rotation_deg"].append(obs.rotation_deg)
            rows["slip"].append(obs.slip)
            rows["slide_deg"].append(obs.slide_deg)
            rows["time"].append(obs.time)
            rows["grip_force"].append(obs.grip_force)
            if obs.done:
                break
            obs = env.step(cmd)
        if obs.fault:  # the arm aborted the motion
            why.append(obs.fault)
            continue
        break
    else:
        raise CollectError(
            f"trial {plan.index} ({plan.object.name}): no draw in {MAX_DRAWS} could be run; "
            f"the last reasons: {why[-3:]}"
        )
    arrays = {
        k: np.asarray(v, dtype=np.uint8 if k == "slip" else np.float32) for k, v in rows.items()
    }
    arrays["sliding"] = sliding_label(arrays["slide_deg"], obs.dropped).astype(np.uint8)
    o = world  # what was simulated; a randomised trial's nominal object is in nominal_object
    attrs: dict[str, Any] = {
        "object": o.name,
        "object_size": np.asarray(o.size),
        "object_mass": o.mass,
        "object_com_offset": np.asarray(o.com_offset),
        "object_friction": o.friction,
        "object_safe_force": o.max_grip_force,
        "index": plan.index,
        "seed": plan.seed,
        "start": start,
        "yaw0": yaw0,
        "gripper": "franka",
        "grip_force": force,
        "dropped": bool(obs.dropped),
        "redraws": len(why),
        "complete": True,
    }
    for k, v in info.items():
        attrs[k] = np.asarray(v) if isinstance(v, np.ndarray) else v
    if plan.effects is not None:
        d = plan.effects.to_dict()
        attrs["randomised"] = True
        attrs["nominal_object_json"] = json.dumps(plan.object.to_json())
        attrs["sensor_gain"] = np.asarray(d["sensor_gain"] or (1.0, 1.0))
        attrs["sensor_drift"] = np.asarray(d["sensor_drift"] or (0.0, 0.0))
        attrs["command_latency"] = d["command_latency_s"]
    return arrays, attrs


def _write_trial(
    path: Path, name: str, arrays: dict[str, np.ndarray], attrs: dict[str, Any]
) -> None:
    """Write one trial file atomically (temp file + rename)."""
    import h5py

    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with h5py.File(tmp, "w") as f:
        g = f.create_group(name)
        for k, v in arrays.items():
            g.create_dataset(k, data=v, compression="gzip", compression_opts=4, shuffle=True)
        for k, v in attrs.items():
            g.attrs[k] = v
    os.replace(tmp, path)


_WORKER_ENV: SlipEnv | None = None
_WORKER_PARTS: Path | None = None


def _init_worker(config: EnvConfig, parts: Path | None) -> None:
    global _WORKER_ENV, _WORKER_PARTS  # one environment (model cache) per process
    _WORKER_ENV = SlipEnv(config)
    _WORKER_PARTS = parts


def _work(plan: TrialPlan) -> int:
    assert _WORKER_ENV is not None
    assert _WORKER_PARTS is not None
    arrays, attrs = run_trial(_WORKER_ENV, plan)
    name = trial_name(plan.index)
    _write_trial(_WORKER_PARTS / f"{name}.h5", name, arrays, attrs)
    return plan.index


def _simulate(plan: TrialPlan) -> tuple[int, dict[str, np.ndarray], dict[str, Any]]:
    """A worker that may run on another machine (Ray): the trial goes back to be written."""
    assert _WORKER_ENV is not None
    return (plan.index, *run_trial(_WORKER_ENV, plan))


def _manifest(
    objects: Sequence[ObjectSpec],
    seed: int,
    config: EnvConfig,
    randomise: Randomisation | None = None,
) -> dict[str, Any]:
    extra = {} if randomise is None else {"randomisation": randomise.to_dict()}
    return {
        "format_version": FORMAT_VERSION,
        "seed": seed,
        "objects": [
            {
                "name": o.name,
                "size": list(o.size),
                "mass": o.mass,
                "com_offset": list(o.com_offset),
                "friction": o.friction,
                "safe_force": o.max_grip_force,
            }
            for o in objects
        ],
        "control_period": config.control_period,
        "timestep": config.timestep,
        # Everything else the trials depend on (sensor noise, grasp, gripper), as JSON would
        # read it back, so that a resume cannot mix settings.
        "env_config": json.loads(json.dumps(asdict(config))),
        # only in randomised collections: files without it are unchanged (format 2 as before)
        **json.loads(json.dumps(extra)),
    }


def _file_attrs(manifest: dict[str, Any], n: int) -> dict[str, Any]:
    import h5py
    import mujoco

    from slipmpc import __version__

    return {
        "format_version": FORMAT_VERSION,
        "seed": manifest["seed"],
        "n_trials": n,
        "objects": [o["name"] for o in manifest["objects"]],
        "objects_json": json.dumps(manifest["objects"]),
        "control_period": manifest["control_period"],
        "timestep": manifest["timestep"],
        "env_config_json": json.dumps(manifest["env_config"]),
        **(
            {"randomisation_json": json.dumps(manifest["randomisation"])}
            if "randomisation" in manifest
            else {}
        ),
        "slip_threshold_deg": SLIP_THRESHOLD_DEG,
        "slipmpc_version": __version__,
        "mujoco_version": mujoco.__version__,
        "h5py_version": h5py.__version__,
        "numpy_version": np.__version__,
    }


def _existing_manifest(out: Path) -> dict[str, Any] | None:
    import h5py

    if not out.exists():
        return None
    try:
        with h5py.File(out, "r") as f:
            rnd = f.attrs.get("randomisation_json")
            return {
                **({} if rnd is None else {"randomisation": json.loads(rnd)}),
                "format_version": int(f.attrs["format_version"]),
                "seed": int(f.attrs["seed"]),
                "objects": json.loads(f.attrs["objects_json"]),
                "control_period": float(f.attrs["control_period"]),
                "timestep": float(f.attrs["timestep"]),
                # Files written before it was recorded read None: they cannot be resumed.
                "env_config": json.loads(f.attrs.get("env_config_json", "null")),
            }
    except (OSError, KeyError, TypeError, ValueError) as exc:  # ValueError: bad JSON, a string
        raise CollectError(
            f"{out} exists but is not a slipmpc data set ({type(exc).__name__}: {exc}); "
            "choose another --out"
        ) from exc


def collect(
    trials: int,
    out: str | Path,
    objects: Sequence[ObjectSpec],
    seed: int = 0,
    workers: int = 1,
    config: EnvConfig | None = None,
    progress: bool = True,
    randomise: Randomisation | None = None,
    backend: Backend | None = None,
) -> CollectResult:
    """Run ``trials`` open-loop trials over ``objects`` and write them to ``out`` (HDF5).

    Args:
        trials: number of trials in the finished file (≥ 1).
        out: output path; ``<out>.parts/`` holds finished trials until the merge.
        objects: object specs, used in turn.
        seed: collection seed (same seed → same contents).
        workers: processes (≥ 1).
        config: environment settings (rates, noise, grasp); all of it is part of the resume
            check.
        progress: show a tqdm bar.
        randomise: domain randomisation of every trial's world (None: none); recorded in
            the file and part of the resume check.
        backend: where the workers run (default: processes here); with Ray each trial comes
            back to this process to be written, so the workers need no shared disk.

    Raises:
        CollectError: bad arguments, or ``out``/its parts belong to a different collection.
        KeyboardInterrupt: re-raised after the pool is stopped; finished trials are kept.
    """
    t0 = time.perf_counter()
    cfg = config or EnvConfig()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise CollectError(f"workers must be a positive integer, got {workers!r}")
    objs = list(objects)
    try:
        plans = plan_trials(trials, objs, seed, randomise)
    except CollectError:
        raise
    except ValueError as exc:  # the randomisation's ranges
        raise CollectError(str(exc)) from None
    check_holdable(objs)  # at once, not after 40 draws of each of its trials
    _check_fits_draws(objs, cfg)
    given = Path(out)
    if given.suffix.lower() not in (".h5", ".hdf5"):
        raise CollectError(f"output must end in .h5 or .hdf5, got {str(given)!r}")
    path = data_set_path(given)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        raise CollectError(
            f"cannot write {str(given)!r}: a file is in the way of its directory ({exc})"
        ) from exc
    except PermissionError as exc:
        raise CollectError(f"cannot write {str(given)!r}: {exc}") from exc
    _check_out(path, given)
    with writer_lock(path):
        return _collect(plans, path, objs, seed, workers, cfg, progress, t0, randomise, backend)


def _check_fits_draws(objs: Sequence[ObjectSpec], cfg: EnvConfig) -> None:
    """Refuse an object too tall for every draw (the highest start would still hang it into
    the table it is picked from), before the first trial instead of after its 40 draws."""
    highest_start = [float(np.mean(START_BOX[0])), float(np.mean(START_BOX[1])), START_BOX[2][1]]
    highest_goal = [float(np.mean(WORKSPACE[0])), float(np.mean(WORKSPACE[1])), WORKSPACE[2][1]]
    for obj in objs:
        try:
            check_clearance(obj, highest_start, highest_goal, cfg)
        except EnvError as exc:
            raise CollectError(
                f"{obj.name} cannot be collected: the trials start at heights up to "
                f"{START_BOX[2][1]} m and end at heights up to {WORKSPACE[2][1]} m, and at the "
                f"highest {exc}"
            ) from None


def _differences(old: Any, new: Any, where: str = "") -> str:
    """The settings that differ between a data set's manifest and this call's, as
    ``key then, key now`` (nested keys dotted), not the two manifests whole."""
    if isinstance(old, dict) and isinstance(new, dict):
        return "; ".join(
            _differences(old.get(k), new.get(k), f"{where}.{k}" if where else str(k))
            for k in sorted(set(old) | set(new), key=str)
            if old.get(k) != new.get(k)
        )
    return f"{where or 'settings'} {old!r} then, {new!r} now"


def _collect(
    plans: list[TrialPlan],
    out: Path,
    objs: list[ObjectSpec],
    seed: int,
    workers: int,
    cfg: EnvConfig,
    progress: bool,
    t0: float,
    randomise: Randomisation | None,
    backend: Backend | None,
) -> CollectResult:
    """:func:`collect` once its arguments are checked and its lock is held."""
    import h5py

    trials = len(plans)
    parts = parts_dir(out)
    manifest = _manifest(objs, seed, cfg, randomise)

    old = _existing_manifest(out)
    if old is not None and old.get("env_config") is None:
        raise CollectError(
            f"{out} was written before data sets recorded their environment settings, so a "
            "resume cannot check that they match; use another --out or delete it"
        )
    if old is not None and old != manifest:
        raise CollectError(
            f"{out} was collected with other settings: {_differences(old, manifest)}; resume "
            "with the same ones, or use another --out or delete it"
        )
    if old is not None:  # before anything is written beside it
        with h5py.File(out, "r") as f:
            held = sum(1 for k in f if k.startswith(TRIAL_PREFIX))
        if held > trials:
            raise CollectError(
                f"{out} already holds {held} trials, more than trials={trials}: a data set "
                f"is extended, never trimmed; ask for ≥ {held} trials or use another --out"
            )
    parts.mkdir(exist_ok=True)
    mpath = parts / "manifest.json"
    # A run that failed before its first trial leaves only the manifest: nothing to keep.
    if mpath.exists() and any(parts.glob(f"{TRIAL_PREFIX}*.h5")):
        stored, wanted = json.loads(mpath.read_text()), json.loads(json.dumps(manifest))
        if stored != wanted:
            raise CollectError(
                f"{parts} holds trials of a different collection: "
                f"{_differences(stored, wanted)}; resume with the same settings, or use another "
                "--out or delete it"
            )
    else:
        tmp = mpath.with_suffix(".tmp")
        tmp.write_text(json.dumps(manifest, indent=1))
        os.replace(tmp, mpath)
    for stale in parts.glob("*.tmp*"):  # leftovers of an interrupted write
        stale.unlink()
    # Trials an interrupted collection of more trials left: merged, they would make the data
    # set larger than asked for (and refused by the same command next time).
    beyond = sorted(
        i
        for i in (int(p.stem[len(TRIAL_PREFIX) :]) for p in parts.glob(f"{TRIAL_PREFIX}*.h5"))
        if i >= trials
    )
    if beyond:
        raise CollectError(
            f"{parts} holds {len(beyond)} finished trials of an interrupted collection of more "
            f"trials (up to trial {beyond[-1]}), beyond trials={trials}: resume with "
            f"trials ≥ {beyond[-1] + 1} to keep them, or delete {parts}"
        )

    done: set[int] = set()
    if old is not None:
        with h5py.File(out, "r") as f:
            done |= {int(k[len(TRIAL_PREFIX) :]) for k in f if k.startswith(TRIAL_PREFIX)}
    done |= {int(p.stem[len(TRIAL_PREFIX) :]) for p in parts.glob(f"{TRIAL_PREFIX}*.h5")}
    pending = [p for p in plans if p.index not in done]

    if pending:
        bar = tqdm(
            total=len(plans),
            initial=len(plans) - len(pending),
            desc="collect",
            unit="trial",
            disable=not progress,
            smoothing=0.05,
        )
        try:
            b = backend or Backend()
            if workers == 1 and b.kind == "process":
                _init_worker(cfg, parts)
                for p in pending:
                    _work(p)
                    bar.update()
            elif b.kind == "process":
                run_tasks(
                    _work,
                    pending,
                    min(workers, len(pending)),  # no worker without a trial to run
                    _init_worker,
                    (cfg, parts),
                    lambda _: bar.update(),
                    context="fork",
                    check_setup=lambda: SlipEnv(cfg),
                )
            else:

                def save(item: tuple[int, dict[str, np.ndarray], dict[str, Any]]) -> None:
                    name = trial_name(item[0])
                    _write_trial(parts / f"{name}.h5", name, item[1], item[2])
                    bar.update()

                run_tasks(
                    _simulate,
                    pending,
                    workers,
                    _init_worker,
                    (cfg, None),
                    save,
                    backend=b,
                    check_setup=lambda: SlipEnv(cfg),
                )
        finally:
            bar.close()

    _merge(out, parts, [p.index for p in plans], manifest)
    trials_data = load(out)
    return CollectResult(
        path=out,
        n_trials=len(trials_data),
        n_new=len(pending),
        wall_time=time.perf_counter() - t0,
        stats=slip_statistics(trials_data),
    )


def _merge(out: Path, parts: Path, indices: Sequence[int], manifest: dict[str, Any]) -> None:
    """Copy existing trials of ``out`` and the part files into a partial file beside it, rename
    that onto ``out`` and remove the parts."""
    import h5py

    have_old = out.exists()
    names_new = {p.stem for p in parts.glob(f"{TRIAL_PREFIX}*.h5")}
    if have_old and not names_new:
        with h5py.File(out, "r") as f:
            n_old = sum(1 for k in f if k.startswith(TRIAL_PREFIX))
        if n_old >= len(indices):
            shutil.rmtree(parts, ignore_errors=True)
            return
    fd, tmp = create_partial(out)  # a new file of its own: never one of the user's
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as dst:
            src_old = h5py.File(out, "r") if have_old else None
            try:
                names_old = set(src_old.keys()) if src_old is not None else set()
                for name in sorted(names_old | names_new):
                    if name in names_new:
                        with h5py.File(parts / f"{name}.h5", "r") as src:
                            src.copy(src[name], dst, name)
                    elif src_old is not None:
                        src_old.copy(src_old[name], dst, name)
                n = sum(1 for k in dst if k.startswith(TRIAL_PREFIX))
                for k, v in _file_attrs(manifest, n).items():
                    dst.attrs[k] = v
            finally:
                if src_old is not None:
                    src_old.close()
        if have_old:  # the data set keeps its permission bits
            os.chmod(tmp, stat.S_IMODE(os.stat(out).st_mode))
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    shutil.rmtree(parts, ignore_errors=True)
