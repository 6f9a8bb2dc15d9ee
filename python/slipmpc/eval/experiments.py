"""The paper's experiments in simulation, one function per experiment.

Each writes into ``out``: ``<name>.json`` (settings, per-trial rows, aggregates), ``<name>.md``
(a markdown table laid out like the paper's) and PNG figures. Trials run in parallel over
the cores (:func:`slipmpc.eval.parallel.run_jobs`).

========================  ====================================================================
``table1``                4 controllers × TM-1/2/3 × trapezoid/cubic/quintic, test objects
``table2``                proactive (and open loop for scale) per object, train + test, TM-1
                          trapezoid
``table3``                novel start (0.3, 0.4, 0.3) → goal (0.15, −0.2, 0.3), test objects
``reactive-vs-proactive`` TM-1 trapezoid, Domino, ten trials each
``fig3``                  Domino, TM-1, three profiles: reference vs modulated acceleration and
                          rotation with (proactive) and without (open loop) control
``tune``                  grids for the baselines and the trajectory controllers on training
                          objects (how the defaults in :mod:`slipmpc.control.factory` were set)
========================  ====================================================================
"""

from __future__ import annotations

import contextlib
import json
import math
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipmpc import model_files as mf
from slipmpc._core import OptimiserConfig
from slipmpc.control.baselines import GripForceConfig
from slipmpc.control.factory import CONTROLLERS, EXTRA_CONTROLLERS, LABELS, ControllerSettings
from slipmpc.control.proactive import per_step_bounds
from slipmpc.result_files import check_output_dir, write_json, write_text
from slipmpc.sim.objects import TEST_OBJECTS, TRAIN_OBJECTS
from slipmpc.sim.randomise import ObjectRanges, Randomisation, random_pose_pair
from slipmpc.sim.trajectories import MOTIONS, NOVEL_GOAL, NOVEL_START, PROFILES
from slipmpc.values import is_integer

from .metrics import METRIC_KEYS, Stat, aggregate, reduction, stat
from .parallel import Backend, Job, TrialResult, randomise_jobs, run_jobs
from .runner import TrialSpec, motion_label
from .videos import VIDEO_DIR, with_videos

EXPERIMENTS: tuple[str, ...] = (
    "table1",
    "table2",
    "table3",
    "reactive-vs-proactive",
    "fig3",
    "tune",
    "robustness",
)
TABLE_CONTROLLERS: tuple[str, ...] = (*CONTROLLERS, *EXTRA_CONTROLLERS)
"""The controllers the condition tables run: the four, and grip force without its cap."""
BASELINES: tuple[str, ...] = ("open-loop", "grip-force", "grip-force-uncapped", "reactive-traj")


@dataclass(frozen=True)
class ExperimentConfig:
    """Common options.

    Attributes:
        out: output directory.
        settings: how controllers are built (models directory, threads, overrides).
        workers: processes (None: all cores).
        repeats: repeats per condition (None: the experiment's default).
        progress: show a progress bar.
        objects: override of the experiment's object list (None: the paper's).
        motions: override of the motions (None: all three).
        profiles: override of the profiles (None: all three).
        controllers: the controllers whose grids ``tune`` runs (None: all; open loop always
            runs, for scale).
        videos: render the first this many trials into ``out/videos/`` (MP4).
        randomise: domain randomisation of every trial's world (None: the nominal world);
            one draw per task and seed, met by every controller.
        backend: where the trials run (processes here, or Ray).
    """

    out: Path
    settings: ControllerSettings = field(default_factory=ControllerSettings)
    workers: int | None = None
    repeats: int | None = None
    progress: bool = True
    objects: tuple[str, ...] | None = None
    motions: tuple[str, ...] | None = None
    profiles: tuple[str, ...] | None = None
    controllers: tuple[str, ...] | None = None
    videos: int = 0
    randomise: Randomisation | None = None
    backend: Backend = field(default_factory=Backend)

    def __post_init__(self) -> None:
        if isinstance(self.out, str):
            object.__setattr__(self, "out", Path(self.out))
        if not isinstance(self.out, Path):
            raise ValueError(f"out must be a path, got {self.out!r}")
        if not isinstance(self.settings, ControllerSettings):
            raise ValueError(f"settings must be a ControllerSettings, got {self.settings!r}")
        for key in ("workers", "repeats"):
            v = getattr(self, key)
            # 0 read as "the default" and a negative count wrote empty tables over results
            if v is not None and not is_integer(v, 1):
                raise ValueError(f"{key} must be a positive integer or None, got {v!r}")
            object.__setattr__(self, key, None if v is None else int(v))
        if not is_integer(self.videos, 0):
            raise ValueError(f"videos must be an integer >= 0, got {self.videos!r}")
        object.__setattr__(self, "videos", int(self.videos))
        for key in ("objects", "motions", "profiles", "controllers"):
            v = getattr(self, key)
            if v is None:
                continue
            # a str is a sequence too: "Domino" ran objects "D", "o", "m", ...
            names = tuple(v) if isinstance(v, Iterable) and not isinstance(v, str) else None
            if not names or not all(isinstance(x, str) for x in names):  # () read as the defaults
                raise ValueError(f"{key} must be a non-empty sequence of names or None, got {v!r}")
            object.__setattr__(self, key, names)
        if self.randomise is not None and not isinstance(self.randomise, Randomisation):
            raise ValueError(f"randomise must be a Randomisation or None, got {self.randomise!r}")
        if not isinstance(self.backend, Backend):
            raise ValueError(f"backend must be a Backend, got {self.backend!r}")


def _objects_label(objects: Sequence[str]) -> str:
    """The Markdown's name for an object list: "Test objects" when they all are, else
    "Objects"."""
    return "Test objects" if all(o in TEST_OBJECTS for o in objects) else "Objects"


def _controller_configs(results: Sequence[TrialResult]) -> list[dict[str, Any]]:
    """The settings each controller (and tuning row) ran with, as it reports them (resolved:
    thresholds, the reactive controller's own defaults), once per controller and tag; the
    grasp's force is each trial's own (the rows have it)."""
    seen: dict[tuple[str, str], dict[str, Any]] = {}
    for r in results:
        key = (r.job.controller, r.job.tag)
        if key not in seen:
            seen[key] = {k: v for k, v in r.config.items() if k != "grip_force"}
    return [{"controller": c, "tag": t, "config": v} for (c, t), v in seen.items()]


def _header(
    cfg: ExperimentConfig, name: str, wall: float, repeats: int, results: Sequence[TrialResult]
) -> dict[str, Any]:
    root = mf.models_dir_or_default(cfg.settings.models_dir)
    precision, ensemble = mf.resolve_precision_and_ensemble(
        root, cfg.settings.variant, cfg.settings.precision, cfg.settings.ensemble
    )
    return {
        "experiment": name,
        "repeats": repeats,
        "wall_time_s": round(wall, 1),
        "workers": cfg.workers,
        "models_dir": cfg.settings.models_dir or "shipped",
        "model_variant": cfg.settings.variant or "paper",
        "precision": precision,
        "ensemble": ensemble,
        # The overrides asked for, then what each controller ran with (resolved).
        "trajectory_config": OptimiserConfig(**cfg.settings.trajectory).to_dict(),
        "grip_force_config": asdict(GripForceConfig(**cfg.settings.grip)),
        "controller_configs": _controller_configs(results),
        "grip_force": "each object's gentle grasp (ObjectSpec.gentle_grip_force)",
        "machine": platform.platform(),
        # Only when used: a run without them writes the keys it always wrote.
        **({} if cfg.randomise is None else {"randomisation": cfg.randomise.to_dict()}),
        **({} if cfg.backend == Backend() else cfg.backend.describe()),
    }


def _stats_json(stats: dict[str, Stat]) -> dict[str, dict[str, float]]:
    return {k: {"mean": s.mean, "std": s.std, "n": s.n} for k, s in stats.items()}


def _write(cfg: ExperimentConfig, name: str, payload: dict[str, Any], md: str) -> None:
    # Atomic, strict JSON (NaN → null): a run stopped mid-write keeps the previous results.
    write_json(cfg.out / f"{name}.json", payload)
    if cfg.randomise is not None:
        md += f"\nRandomised world (each task and seed drawn once): {cfg.randomise.to_dict()}.\n"
    write_text(cfg.out / f"{name}.md", md)


def _run(cfg: ExperimentConfig, jobs: list[Job], desc: str) -> tuple[list[TrialResult], float]:
    t0 = time.perf_counter()
    if cfg.randomise is not None:
        jobs = randomise_jobs(jobs, cfg.randomise)
    if cfg.videos:
        jobs = with_videos(jobs, cfg.out / VIDEO_DIR, cfg.videos)
    res = run_jobs(jobs, cfg.settings, cfg.workers, cfg.progress, desc, cfg.backend)
    return res, time.perf_counter() - t0


def _fmt_row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _metric_cells(s: dict[str, Stat], controller: str) -> list[str]:
    cells = [s["rts"].fmt(1), s["mor_deg"].fmt(2)]
    if controller in ("proactive", "reactive-traj", ABLATION):
        cells += [s["drt"].fmt(2), s["rov"].fmt(3), s["et_ms"].fmt(1)]
    elif controller.startswith("grip-force"):
        cells += ["-", "-", s["et_ms"].fmt(2)]
    else:
        cells += ["-", "-", "-"]
    cells += [s["goal_error_mm"].fmt(1), s["overrun"].fmt(2)]
    return cells


HEAD = ["RTS↓", "MOR (°)↓", "DRT (m/s)", "ROV↓", "ET (ms)↓", "goal error (mm)", "overrun"]

ABLATION = "projection-only"
"""Table 1's ablation row: the reference projected onto the trajectory controllers' bounds and
never optimised (the proactive controller at threshold 1), i.e. what the bounds do alone."""
ROW_LABELS: dict[str, str] = {
    **LABELS,
    ABLATION: "Reference projected on the bounds (ablation, no prediction)",
}


def _ctl(r: TrialResult) -> str:
    """Row key of a result: its controller, or the ablation."""
    return ABLATION if r.job.tag == ABLATION else r.job.controller


# --------------------------------------------------------------------- paired comparisons
def _condition_key(r: TrialResult) -> tuple[str, ...]:
    s = r.job.spec
    return (s.object_name, s.motion, s.profile, str(s.start), str(s.goal))


def paired_difference(
    results: Sequence[TrialResult],
    a: str,
    b: str,
    key: str = "rts",
    resamples: int = 4000,
    seed: int = 0,
) -> dict[str, Any]:
    """Mean of ``key`` under controller ``b`` minus under ``a`` over the trials both ran (same
    condition and seed), with a 95 % bootstrap interval that resamples *conditions* (object ×
    motion × profile × poses, with all their seeds: trials of one condition are not
    independent), and how many conditions have ``b``'s mean above ``a``'s."""
    by: dict[tuple[Any, ...], dict[str, float]] = {}
    for r in results:
        c = _ctl(r)
        if c not in (a, b):
            continue
        k = (*_condition_key(r), r.job.spec.seed)
        by.setdefault(k, {})[c] = float(r.metrics[key])
    pairs = [(k, v[b] - v[a]) for k, v in by.items() if a in v and b in v]
    if not pairs:
        return {"a": a, "b": b, "key": key, "trials": 0}
    conds: dict[tuple[Any, ...], list[float]] = {}
    for k, d in pairs:
        conds.setdefault(k[:-1], []).append(d)
    per_cond = np.array([np.mean(v) for v in conds.values()])
    weights = np.array([len(v) for v in conds.values()], dtype=np.float64)
    lo, hi = _bootstrap_interval(per_cond, weights, resamples, seed)
    return {
        "a": a,
        "b": b,
        "key": key,
        "trials": len(pairs),
        "conditions": len(per_cond),
        "mean_difference": float(np.mean([d for _, d in pairs])),
        "ci95_conditions": [float(lo), float(hi)],
        "conditions_b_above_a": int(np.sum(per_cond > 1e-12)),
        "conditions_b_below_a": int(np.sum(per_cond < -1e-12)),
    }


def _bootstrap_interval(
    per_condition: NDArray[np.float64],
    weights: NDArray[np.float64] | None,
    resamples: int,
    seed: int,
) -> tuple[float, float]:
    """95 % bootstrap interval of the (``weights``-weighted) mean of ``per_condition``,
    resampling conditions."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(per_condition), (resamples, len(per_condition)))
    if weights is None:
        boot = per_condition[idx].mean(axis=1)
    else:
        boot = (per_condition[idx] * weights[idx]).sum(1) / weights[idx].sum(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return float(lo), float(hi)


def _paired_md(diffs: Sequence[dict[str, Any]]) -> str:
    lines = [
        "| comparison | trials (conditions) | mean Δ | 95 % interval (conditions) | "
        "conditions worse / better |",
        "|---|---|---|---|---|",
    ]
    for d in diffs:
        if not d.get("trials"):
            continue
        lo, hi = d["ci95_conditions"]
        lines.append(
            f"| {d['key']}: {ROW_LABELS.get(d['b'], d['b'])} − {ROW_LABELS.get(d['a'], d['a'])} "
            f"| {d['trials']} ({d['conditions']}) | {d['mean_difference']:+.2f} | "
            f"[{lo:+.2f}, {hi:+.2f}] | {d['conditions_b_above_a']} / "
            f"{d['conditions_b_below_a']} |"
        )
    return "\n".join(lines) + "\n"


def _comparisons(results: Sequence[TrialResult], baselines: Sequence[str]) -> list[dict[str, Any]]:
    present = {_ctl(r) for r in results}
    out = []
    for base in baselines:
        if base in present and "proactive" in present:
            for key in ("rts", "mor_deg"):
                out.append(paired_difference(results, base, "proactive", key))
    return out


# --------------------------------------------------------------------- condition tables
def _condition_table(
    results: list[TrialResult],
    controllers: Sequence[str],
    motions: Sequence[str],
    profiles: Sequence[str],
) -> tuple[str, dict[str, Any]]:
    """Paper Table 1 layout: per controller, motion, profile; a Mean row per controller
    (mean ± std over the condition means, as the paper's Mean rows)."""
    lines = [
        _fmt_row(["Control", "Test motion", "Reference trajectory", *HEAD]),
        _fmt_row(["---"] * (3 + len(HEAD))),
    ]
    agg: dict[str, Any] = {}
    for c in controllers:
        agg[c] = {"conditions": {}}
        cond_means: dict[str, list[float]] = {k: [] for k in METRIC_KEYS}
        for m in motions:
            for p in profiles:
                rows = [
                    r.metrics
                    for r in results
                    if _ctl(r) == c and r.job.spec.motion == m and r.job.spec.profile == p
                ]
                s = aggregate(rows)
                agg[c]["conditions"][f"{motion_label(m)}/{p}"] = _stats_json(s)
                for k in METRIC_KEYS:
                    cond_means[k].append(s[k].mean)
                lines.append(
                    _fmt_row([ROW_LABELS[c], motion_label(m), p.capitalize(), *_metric_cells(s, c)])
                )
        mean = {k: stat(v) for k, v in cond_means.items()}
        all_rows = [r.metrics for r in results if _ctl(r) == c]
        agg[c]["mean_of_conditions"] = _stats_json(mean)
        agg[c]["all_trials"] = _stats_json(aggregate(all_rows))
        agg[c]["rts_zero_share"] = (
            float(np.mean([r["rts"] == 0 for r in all_rows])) if all_rows else float("nan")
        )
        agg[c]["dropped"] = int(sum(bool(r["dropped"]) for r in all_rows))
        agg[c]["crushed"] = int(sum(bool(r.get("crushed", False)) for r in all_rows))
        agg[c]["faults"] = int(sum(bool(r.get("fault", "")) for r in all_rows))
        arrived = [not math.isnan(float(r["completion_s"])) for r in all_rows]
        agg[c]["arrived_share"] = float(np.mean(arrived)) if all_rows else float("nan")
        lines.append(_fmt_row([f"**{ROW_LABELS[c]}**", "-", "**Mean**", *_metric_cells(mean, c)]))
    return "\n".join(lines) + "\n", agg


def _targets(agg: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The issue's target claims, measured on the aggregate of a condition table."""
    out: dict[str, Any] = {}
    lines = ["| claim (paper) | target | measured | met |", "|---|---|---|---|"]

    def mean_of(c: str, k: str) -> float:
        return float(agg[c]["all_trials"][k]["mean"])

    def claim(label: str, target: float, value: float, key: str) -> None:
        met = (not math.isnan(value)) and value >= target
        out[key] = {"target": target, "measured": value, "met": met}
        shown = "n/a (baseline 0)" if math.isnan(value) else f"{value:.0%}"
        lines.append(f"| {label} | ≥ {target:.0%} | {shown} | {'yes' if met else 'no'} |")

    if "proactive" in agg and "grip-force" in agg:
        claim(
            "proactive lowers mean RTS vs grip force",
            0.8,
            reduction(mean_of("grip-force", "rts"), mean_of("proactive", "rts")),
            "rts_vs_grip_force",
        )
        claim(
            "proactive lowers mean MOR vs grip force",
            0.4,
            reduction(mean_of("grip-force", "mor_deg"), mean_of("proactive", "mor_deg")),
            "mor_vs_grip_force",
        )
    if "proactive" in agg and "reactive-traj" in agg:
        claim(
            "proactive lowers mean RTS vs reactive trajectory modulation",
            0.6,
            reduction(mean_of("reactive-traj", "rts"), mean_of("proactive", "rts")),
            "rts_vs_reactive_traj",
        )
    if "proactive" in agg:
        share = float(agg["proactive"]["rts_zero_share"])
        met = share > 0.5
        out["proactive_rts_zero_share"] = {"target": 0.5, "measured": share, "met": met}
        lines.append(
            f"| proactive keeps RTS = 0 in most trials | > 50 % | {share:.0%} | "
            f"{'yes' if met else 'no'} |"
        )
    lines.append("")
    lines.append(
        "Reductions are of the mean over all trials of the table; for scale, the paper's: "
        "RTS 27.37 → 3.1 (−89 %), MOR 11.51° → 6.48° (−44 %); vs reactive trajectory "
        "modulation −63 % RTS, −35 % MOR."
    )
    lines.append("")
    lines.append("Share of trials with RTS = 0 and drops per controller:")
    lines.append("")
    for c, a in agg.items():
        lines.append(
            f"- {ROW_LABELS[c]}: RTS = 0 in {a['rts_zero_share']:.0%}, dropped {a['dropped']}"
        )
    return "\n".join(lines) + "\n", out


def _grid_jobs(
    controllers: Sequence[str],
    objects: Sequence[str],
    motions: Sequence[str],
    profiles: Sequence[str],
    repeats: int,
    start: Any = None,
    goal: Any = None,
    keep_series: bool = False,
) -> list[Job]:
    pose: dict[str, Any] = {}
    if start is not None:
        pose = {"start": start, "goal": goal}
    jobs = []
    for c in controllers:
        for o in objects:
            for m in motions:
                for p in profiles:
                    for r in range(repeats):
                        spec = TrialSpec(o, m, p, seed=r, **pose)
                        jobs.append(Job(c, spec, keep_series=keep_series))
    # interleave controllers so that slow ones are spread over the workers
    return sorted(jobs, key=lambda j: (j.spec.seed, j.spec.object_name, j.spec.motion))


def _rows(results: list[TrialResult]) -> list[dict[str, Any]]:
    return [r.row() for r in results]


def table1(cfg: ExperimentConfig) -> dict[str, Any]:
    """Four controllers × TM-1/2/3 × three profiles on the test objects."""
    repeats = cfg.repeats or 5
    objects = cfg.objects or tuple(TEST_OBJECTS)
    motions = cfg.motions or MOTIONS
    profiles = cfg.profiles or PROFILES
    jobs = _grid_jobs(TABLE_CONTROLLERS, objects, motions, profiles, repeats)
    # The single classifier's probabilities stay below 1, so at threshold 1 nothing is ever
    # optimised (the ensemble's bound is clamped to 1 and could reach it).
    ablation = json.dumps({"ensemble": False, "trajectory": {"threshold": PROJECTION_ONLY}})
    jobs += [
        Job("proactive", j.spec, ablation, tag=ABLATION)
        for j in jobs
        if j.controller == "proactive"
    ]
    results, wall = _run(cfg, jobs, "table1")
    md_table, agg = _condition_table(results, (*TABLE_CONTROLLERS, ABLATION), motions, profiles)
    md_targets, targets = _targets(agg)
    comparisons = _comparisons(results, (*BASELINES, ABLATION))
    md = (
        "# Table 1 (simulation): controllers × task motions × reference trajectories\n\n"
        f"{_objects_label(objects)} {list(objects)}, {repeats} repeats "
        f"(seeds 0..{repeats - 1}) per object and condition, {len(jobs)} trials, "
        f"{wall / 60:.1f} min on {cfg.workers or 'all'} workers. Mean ± std over the trials of "
        f"a condition; Mean rows: mean ± std over the {len(motions) * len(profiles)} "
        "condition means.\n\n"
        + md_table
        + "\n## Paired differences (proactive − baseline, same trials)\n\n"
        + _paired_md(comparisons)
        + "\n## Targets\n\n"
        + md_targets
    )
    payload = {
        **_header(cfg, "table1", wall, repeats, results),
        "objects": list(objects),
        "aggregate": agg,
        "paired": comparisons,
        "targets": targets,
        "trials": _rows(results),
    }
    _write(cfg, "table1", payload, md)
    from .plots import plot_condition_bars

    main_rows = [r for r in results if _ctl(r) != ABLATION]
    plot_condition_bars(main_rows, CONTROLLERS, motions, profiles, cfg.out / "table1.png")
    return payload


def table3(cfg: ExperimentConfig) -> dict[str, Any]:
    """Novel start/goal, TM-1/2/3 × profiles, test objects (proactive as in the paper, with
    the other controllers for comparison)."""
    repeats = cfg.repeats or 3
    objects = cfg.objects or tuple(TEST_OBJECTS)
    motions = cfg.motions or MOTIONS
    profiles = cfg.profiles or PROFILES
    jobs = _grid_jobs(
        TABLE_CONTROLLERS, objects, motions, profiles, repeats, start=NOVEL_START, goal=NOVEL_GOAL
    )
    results, wall = _run(cfg, jobs, "table3")
    md_table, agg = _condition_table(results, TABLE_CONTROLLERS, motions, profiles)
    md_targets, targets = _targets(agg)
    comparisons = _comparisons(results, BASELINES)
    md = (
        "# Table 3 (simulation): novel start (0.3, 0.4, 0.3) → goal (0.15, −0.2, 0.3)\n\n"
        f"{_objects_label(objects)} {list(objects)}, {repeats} repeats, {len(jobs)} trials, "
        f"{wall / 60:.1f} min.\n\n"
        + md_table
        + "\n## Paired differences (proactive − baseline, same trials)\n\n"
        + _paired_md(comparisons)
        + "\n## Targets on the novel poses\n\n"
        + md_targets
    )
    payload = {
        **_header(cfg, "table3", wall, repeats, results),
        "start": NOVEL_START,
        "goal": NOVEL_GOAL,
        "aggregate": agg,
        "paired": comparisons,
        "targets": targets,
        "trials": _rows(results),
    }
    _write(cfg, "table3", payload, md)
    from .plots import plot_condition_bars

    plot_condition_bars(results, CONTROLLERS, motions, profiles, cfg.out / "table3.png")
    return payload


def table2(cfg: ExperimentConfig) -> dict[str, Any]:
    """Proactive per object (train and test), TM-1 trapezoid; open loop for scale."""
    _reject(cfg, "table2", "it runs TM-1 trapezoid for every object (the paper's Table 2)")
    if cfg.objects is not None:
        known = {**TRAIN_OBJECTS, **TEST_OBJECTS}
        if unknown := [o for o in cfg.objects if o not in known]:
            raise ValueError(
                f"table2 reports catalogue objects by set (train/test); {unknown} are not "
                f"among them: {sorted(known)}"
            )
    repeats = cfg.repeats or 5
    train = [o for o in (cfg.objects or TRAIN_OBJECTS) if o in TRAIN_OBJECTS]
    test = [o for o in (cfg.objects or TEST_OBJECTS) if o in TEST_OBJECTS]
    controllers = ("open-loop", "proactive")
    jobs = _grid_jobs(controllers, train + test, ("tm1",), ("trapezoid",), repeats)
    results, wall = _run(cfg, jobs, "table2")
    lines = [
        _fmt_row(["Set", "Object", *HEAD, "open-loop RTS", "open-loop MOR (°)"]),
        _fmt_row(["---"] * (2 + len(HEAD) + 2)),
    ]
    per_obj: dict[str, Any] = {}
    for group, names in (("Train", train), ("Test", test)):
        means: dict[str, list[float]] = {k: [] for k in METRIC_KEYS}
        ol_means: dict[str, list[float]] = {"rts": [], "mor_deg": []}
        for o in names:
            pro = aggregate(
                [
                    r.metrics
                    for r in results
                    if r.job.controller == "proactive" and r.job.spec.object_name == o
                ]
            )
            ol = aggregate(
                [
                    r.metrics
                    for r in results
                    if r.job.controller == "open-loop" and r.job.spec.object_name == o
                ]
            )
            per_obj[o] = {
                "set": group.lower(),
                "proactive": _stats_json(pro),
                "open-loop": _stats_json(ol),
            }
            for k in METRIC_KEYS:
                means[k].append(pro[k].mean)
            for k in ol_means:
                ol_means[k].append(ol[k].mean)
            lines.append(
                _fmt_row(
                    [
                        group,
                        o,
                        *_metric_cells(pro, "proactive"),
                        ol["rts"].fmt(1),
                        ol["mor_deg"].fmt(2),
                    ]
                )
            )
        if names:
            m = {k: stat(v) for k, v in means.items()}
            olm = {k: stat(v) for k, v in ol_means.items()}
            per_obj[f"mean_{group.lower()}"] = _stats_json(m)
            lines.append(
                _fmt_row(
                    [
                        f"**{group}**",
                        "**Mean**",
                        *_metric_cells(m, "proactive"),
                        olm["rts"].fmt(1),
                        olm["mor_deg"].fmt(2),
                    ]
                )
            )
    md = (
        "# Table 2 (simulation): proactive controller per object, TM-1 trapezoid\n\n"
        f"{repeats} repeats per object, {len(jobs)} trials, {wall / 60:.1f} min. The last two "
        "columns are the open-loop (reference executed as is) values for scale.\n\n"
        + "\n".join(lines)
        + "\n"
    )
    payload = {
        **_header(cfg, "table2", wall, repeats, results),
        "aggregate": per_obj,
        "trials": _rows(results),
    }
    _write(cfg, "table2", payload, md)
    from .plots import plot_object_bars

    plot_object_bars(results, train + test, cfg.out / "table2.png")
    return payload


def reactive_vs_proactive(cfg: ExperimentConfig) -> dict[str, Any]:
    """Proactive vs reactive trajectory modulation, TM-1 trapezoid, Domino, ten trials."""
    repeats = cfg.repeats or 10
    objects = cfg.objects or ("Domino",)
    motions = cfg.motions or ("tm1",)
    profiles = cfg.profiles or ("trapezoid",)
    controllers = ("open-loop", "reactive-traj", "proactive")
    jobs = _grid_jobs(controllers, objects, motions, profiles, repeats, keep_series=True)
    results, wall = _run(cfg, jobs, "reactive-vs-proactive")
    lines = [_fmt_row(["Control", *HEAD]), _fmt_row(["---"] * (1 + len(HEAD)))]
    agg: dict[str, Any] = {}
    for c in controllers:
        s = aggregate([r.metrics for r in results if r.job.controller == c])
        agg[c] = _stats_json(s)
        lines.append(_fmt_row([LABELS[c], *_metric_cells(s, c)]))
    r_rts = reduction(agg["reactive-traj"]["rts"]["mean"], agg["proactive"]["rts"]["mean"])
    r_mor = reduction(agg["reactive-traj"]["mor_deg"]["mean"], agg["proactive"]["mor_deg"]["mean"])

    def fmt(v: float, metric: str) -> str:
        return f"n/a (reactive {metric} 0)" if math.isnan(v) else f"{v:.0%}"

    rts_text, mor_text = fmt(r_rts, "RTS"), fmt(r_mor, "MOR")
    md = (
        "# Proactive vs reactive trajectory modulation (simulation): "
        f"{', '.join(motion_label(m) for m in motions)} {', '.join(profiles)}, "
        f"{', '.join(objects)}\n\n{repeats} trials per controller and condition, "
        f"{wall:.0f} s.\n\n"
        + "\n".join(lines)
        + f"\n\nProactive vs reactive: RTS reduction {rts_text} (paper 63 %, target ≥ 60 %), "
        f"MOR reduction {mor_text} (paper 35 %).\n"
    )
    payload = {
        **_header(cfg, "reactive-vs-proactive", wall, repeats, results),
        "aggregate": agg,
        "rts_reduction": r_rts,
        "mor_reduction": r_mor,
        "trials": _rows(results),
    }
    _write(cfg, "reactive_vs_proactive", payload, md)
    from .plots import plot_rotation_overlay

    plot_rotation_overlay(results, controllers, cfg.out / "reactive_vs_proactive.png")
    return payload


def fig3(cfg: ExperimentConfig) -> dict[str, Any]:
    """Reference vs modulated acceleration and rotation with and without control (Domino)."""
    _reject(cfg, "fig3", "it shows TM-1 under all three profiles (the paper's Fig. 3)")
    if cfg.objects is not None and len(cfg.objects) != 1:
        raise ValueError(f"fig3 shows one object, got --objects {','.join(cfg.objects)}")
    repeats = cfg.repeats or 5
    objects = cfg.objects or ("Domino",)
    jobs = _grid_jobs(
        ("open-loop", "proactive"), objects, ("tm1",), PROFILES, repeats, keep_series=True
    )
    results, wall = _run(cfg, jobs, "fig3")
    from .plots import plot_fig3

    plot_fig3(results, cfg.out / "fig3.png")
    lines = [_fmt_row(["Profile", "Control", *HEAD]), _fmt_row(["---"] * (2 + len(HEAD)))]
    agg: dict[str, Any] = {}
    for p in PROFILES:
        for c in ("open-loop", "proactive"):
            s = aggregate(
                [r.metrics for r in results if r.job.controller == c and r.job.spec.profile == p]
            )
            agg[f"{p}/{c}"] = _stats_json(s)
            lines.append(_fmt_row([p.capitalize(), LABELS[c], *_metric_cells(s, c)]))
    md = (
        f"# Fig. 3 (simulation): {objects[0]}, TM-1, {repeats} repeats\n\n"
        "![fig3](fig3.png)\n\n" + "\n".join(lines) + "\n"
    )
    payload = {
        **_header(cfg, "fig3", wall, repeats, results),
        "aggregate": agg,
        "trials": [{**r.row(), "series": r.series} for r in results],
    }
    _write(cfg, "fig3", payload, md)
    return payload


# --------------------------------------------------------------------- tuning
GRIP_GRID: dict[str, tuple[Any, ...]] = {
    "force_step": (2.0, 5.0, 10.0),
    "threshold": (None, 0.5),
    "release_after": (0, 4),
}
"""Force step (N) × detection threshold (None: the classifier's calibrated threshold) × steps
without slip before the force is lowered again (0: never)."""
TRAJ_GRID: dict[str, tuple[Any, ...]] = {
    "min_risk_reduction": (0.05, 0.15, 0.3, 0.45),
    "uncertainty": (None, 1.0),
    "gentle_bends": (True, False),
}
"""The proactive controller's margin of predicted safety a bend must win by × how plans are
scored: None, the single classifier; a number, κ of the slip ensemble's bound mean + κ·std
(κ 0 and 2 ranked below κ 1 at the shipped margin in earlier grids) × gentle bends (plans
capped at the reference's own largest acceleration) or any plan in the bounds."""
REACTIVE_GRID: dict[str, tuple[Any, ...]] = {
    "bound": (0.05, 0.1),
    "threshold": (None, 0.5),
    "gentle_bends": (True, False),
    "hasten": (False, True),
}
"""The reactive trajectory controller's per-step linear bound (m/s; angular 8/3 of it) ×
detection threshold × gentle bends or any plan in the bounds × whether bends may make the hand
faster than the reference."""
HASTEN_MARGINS: tuple[float, ...] = (0.05,)
"""Margins at which the proactive grid also runs bends that may make the hand faster than the
reference (``hasten``; the grid's other rows cap each step's speed at the reference's)."""
NARROW_SEARCH: dict[str, Any] = {
    "initial_std": list(OptimiserConfig().initial_std),
    "warm_start": False,
}
"""The optimiser's defaults: a narrow initial spread and no warm start, which keeps the search
near the reference, where the learned models were trained (wide searches find plans the models
wrongly call safe)."""
MAX_TUNED_OVERRUN = 0.3
"""Largest mean completion-time overrun of a setting the tuning may choose: the target
(overrun ≤ 30 %) a user's cycle time sets, which slowing bends could otherwise trade away."""
PROJECTION_ONLY = 1.0
"""Threshold of the ablation "reference projected onto the bounds, never optimised" (no step
is ever predicted to slip at threshold 1): what the acceleration bounds do on their own."""


TUNE_OBJECTS: tuple[str, ...] = ("Grissini", "RavitaThins", "BreadSticks", "Rice", "Cheezeit")
"""Training objects that slip most in open loop (docs/figures/slip_calibration.json: 8, 5, 4, 2
and 1 of their 18 conditions; Cheez-It of the four with one, by the largest rotation)."""


def _label(ov: dict[str, Any]) -> str:
    """Short text of a grid point."""
    if "grip" in ov:
        g = ov["grip"]
        th = "calibrated" if g.get("threshold") is None else f"{g['threshold']:g}"
        rel = (
            "never released"
            if not g.get("release_after")
            else (f"released after {g['release_after']} calm steps")
        )
        return f"force step {g['force_step']:g} N, threshold {th}, {rel}"
    if "trajectory" in ov:
        t = ov["trajectory"]
        parts = []
        if "upper" in t:
            parts.append(f"bound ±{t['upper'][0]:g} m/s, ±{t['upper'][3]:.2f} rad/s per step")
        if t.get("threshold") == PROJECTION_ONLY:
            return ", ".join([*parts, "projection only (never optimised)"])
        if t.get("threshold") is not None:
            parts.append(f"threshold {t['threshold']:g}")
        if "min_risk_reduction" in t:
            parts.append(f"margin {t['min_risk_reduction']:g}")
        if ov.get("ensemble"):
            parts.append(f"ensemble, κ {t.get('uncertainty', 1.0):g}")
        elif "min_risk_reduction" in t:
            parts.append("single classifier")
        if "gentle_bends" in t:
            parts.append("gentle bends" if t["gentle_bends"] else "any bend in the bounds")
        if t.get("hasten"):
            parts.append("bends may hasten")
        return ", ".join(parts) or "defaults"
    return "reference as is"


def _condition_means(results: Sequence[TrialResult]) -> dict[tuple[str, ...], float]:
    """Mean RTS per condition (object, motion, profile, poses) over its repeats."""
    by: dict[tuple[str, ...], list[float]] = {}
    for r in results:
        by.setdefault(_condition_key(r), []).append(float(r.metrics["rts"]))
    return {k: float(np.mean(v)) for k, v in by.items()}


def condition_difference(
    means: dict[tuple[str, ...], float],
    baseline: dict[tuple[str, ...], float],
    resamples: int = 4000,
    seed: int = 0,
) -> dict[str, Any]:
    """Mean of ``means − baseline`` over the conditions both have (per-condition means, e.g.
    RTS over repeats) and its 95 % bootstrap interval resampling conditions."""
    diffs = np.array([means[k] - baseline[k] for k in means if k in baseline])
    if not diffs.size:
        return {"conditions": 0}
    lo, hi = _bootstrap_interval(diffs, None, resamples, seed)
    return {
        "conditions": int(diffs.size),
        "mean_difference": float(diffs.mean()),
        "ci95_conditions": [float(lo), float(hi)],
    }


def choose_setting(entries: Sequence[dict[str, Any]], ablations: Sequence[str] = ()) -> Any:
    """The overrides of the first of ``entries`` (ranked) that is not an ablation (its
    overrides' sorted JSON in ``ablations``) and whose mean overrun is at most
    :data:`MAX_TUNED_OVERRUN` (not NaN); the first non-ablation if none is that quick."""
    candidates = [e for e in entries if json.dumps(e["overrides"], sort_keys=True) not in ablations]
    if not candidates:
        raise ValueError("no setting to choose from: every entry is an ablation")
    in_time = [e for e in candidates if e["overrun"] <= MAX_TUNED_OVERRUN]  # NaN: never arrived
    return (in_time or candidates)[0]["overrides"]


def tune(cfg: ExperimentConfig) -> dict[str, Any]:
    """Grids on *training* objects: grip force (force step × threshold × release), reactive
    trajectory modulation (bound × threshold × gentle bends × hastening bends) and the
    proactive controller (margin × κ × gentle bends, and hastening bends at
    :data:`HASTEN_MARGINS`); ranks by mean RTS, then MOR, then DRT, and counts the
    conditions in which each setting is worse or better than open loop (paired, mean over
    repeats)."""
    objects = cfg.objects or TUNE_OBJECTS
    motions = cfg.motions or MOTIONS
    profiles = cfg.profiles or ("trapezoid", "quintic")
    repeats = cfg.repeats or 1
    bad = [o for o in objects if o in TEST_OBJECTS]
    if bad:
        raise ValueError(f"tuning must not use test objects, got {bad}")
    if cfg.settings.ensemble is not None:  # the grid's rows would override it, half of them
        raise ValueError(
            "tune scores the proactive controller both with and without the slip ensemble (its "
            "grid sets it per row); it takes no --ensemble / --no-ensemble"
        )
    grid: list[tuple[str, dict[str, Any]]] = []
    for fs in GRIP_GRID["force_step"]:
        for th in GRIP_GRID["threshold"]:
            for rel in GRIP_GRID["release_after"]:
                grip = {"force_step": fs, "threshold": th, "release_after": rel}
                grid.append(("grip-force", {"grip": grip}))
    for hasten in REACTIVE_GRID["hasten"]:
        for gentle in REACTIVE_GRID["gentle_bends"]:
            for b in REACTIVE_GRID["bound"]:
                for th in REACTIVE_GRID["threshold"]:
                    traj = {**per_step_bounds(b), "threshold": th}  # None: the calibrated one
                    traj |= {"gentle_bends": gentle} | ({"hasten": True} if hasten else {})
                    grid.append(("reactive-traj", {"trajectory": traj}))
    for gentle in TRAJ_GRID["gentle_bends"]:
        for margin in TRAJ_GRID["min_risk_reduction"]:
            for kappa in TRAJ_GRID["uncertainty"]:
                for hasten in (False, True) if margin in HASTEN_MARGINS else (False,):
                    traj = {"min_risk_reduction": margin, "gentle_bends": gentle}
                    traj |= {"hasten": True} if hasten else {}
                    if kappa is None:
                        grid.append(("proactive", {"ensemble": False, "trajectory": traj}))
                    else:
                        traj = {**traj, "uncertainty": kappa}
                        grid.append(("proactive", {"ensemble": True, "trajectory": traj}))
    # The ablation: the bounds alone. Listed with the proactive rows, never chosen as best.
    ablation = [("proactive", {"ensemble": False, "trajectory": {"threshold": PROJECTION_ONLY}})]
    grid += ablation
    if cfg.controllers is not None:
        tuned = sorted({c for c, _ in grid})
        untuned = [c for c in cfg.controllers if c not in (*tuned, "open-loop")]
        if untuned:  # it ran open loop alone and reported that as the best setting
            raise ValueError(
                f"tune has no grid for {untuned}; it tunes {tuned} (open loop always runs)"
            )
        grid = [(c, ov) for c, ov in grid if c in cfg.controllers]
    jobs = []
    for c, ov in grid:
        text = json.dumps(ov, sort_keys=True)
        for o in objects:
            for m in motions:
                for p in profiles:
                    for r in range(repeats):
                        jobs.append(Job(c, TrialSpec(o, m, p, seed=100 + r), text, tag=text))
    jobs += [
        Job("open-loop", TrialSpec(o, m, p, seed=100), tag="{}")
        for o in objects
        for m in motions
        for p in profiles
    ]
    results, wall = _run(cfg, jobs, "tune")
    open_loop = _condition_means([r for r in results if r.job.controller == "open-loop"])
    table: dict[str, list[dict[str, Any]]] = {}
    for c, ov in [("open-loop", {}), *grid]:
        text = json.dumps(ov, sort_keys=True)
        picked = [r for r in results if r.job.controller == c and r.job.tag == text]
        s = aggregate([r.metrics for r in picked])
        means = _condition_means(picked)
        table.setdefault(c, []).append(
            {
                "overrides": ov,
                **{k: v.mean for k, v in s.items()},
                "trials": len(picked),
                "conditions": len(means),
                "worse_than_open_loop": sum(means[k] > open_loop[k] for k in means),
                "better_than_open_loop": sum(means[k] < open_loop[k] for k in means),
                "rts_minus_open_loop": condition_difference(means, open_loop),
            }
        )
    best: dict[str, Any] = {}
    md = [
        "# Tuning on training objects\n",
        f"Objects {list(objects)}, motions {[motion_label(m) for m in motions]}, profiles "
        f"{list(profiles)}, {repeats} repeat(s), seeds from 100; {len(jobs)} trials, "
        f"{wall / 60:.1f} min. Ranked by mean RTS, then MOR, then DRT. 'Worse / better': "
        "the conditions (object × motion × profile) in which a setting's mean RTS over the "
        "repeats is above / below open loop's; 'RTS − open loop': the mean of the per-condition "
        "differences with its 95 % bootstrap interval over the conditions (an interval that "
        "holds 0 is a setting not told apart from open loop on these trials). 'Projection "
        "only' rows are the ablation (the bounds without any prediction), never chosen; nor "
        f"is a setting whose mean overrun exceeds {MAX_TUNED_OVERRUN:.0%} (the completion-time "
        "target: it would buy its RTS with time).\n",
    ]
    ablations = [json.dumps(ov, sort_keys=True) for _, ov in ablation]
    for c, entries in table.items():
        entries.sort(key=lambda e: (e["rts"], e["mor_deg"], e["drt"]))
        best[c] = choose_setting(entries, ablations)
        md.append(f"\n## {LABELS[c]}\n")
        md.append(
            "| settings | worse / better | RTS | RTS − open loop [95 %] | MOR (°) | DRT | ET (ms) "
            "| overrun |\n"
            "|---|---|---|---|---|---|---|---|"
        )
        for e in entries:
            d = e["rts_minus_open_loop"]
            lo, hi = d.get("ci95_conditions", (float("nan"), float("nan")))
            delta = f"{d.get('mean_difference', float('nan')):+.2f} [{lo:+.2f}, {hi:+.2f}]"
            md.append(
                f"| {_label(e['overrides'])} | {e['worse_than_open_loop']} / "
                f"{e['better_than_open_loop']} | {e['rts']:.2f} | {delta} | "
                f"{e['mor_deg']:.2f} | {e['drt']:.2f} | {e['et_ms']:.2f} | {e['overrun']:.2f} |"
            )
    payload = {
        **_header(cfg, "tune", wall, repeats, results),
        "objects": list(objects),
        "grid": table,
        "best": best,
    }
    _write(cfg, "tune", payload, "\n".join(md) + "\n")
    return payload


# --------------------------------------------------------------------- robustness
ROBUSTNESS_DRAWS = 200
"""Draws of the robustness experiment (object, poses, motion, profile), each run by every
controller."""


#: Most robustness draws one call makes (a draw runs a grasp: ~0.1 s each).
MAX_ROBUSTNESS_DRAWS = 100_000


def robustness_draws(n: int, seed: int = 0, ranges: ObjectRanges | None = None) -> list[TrialSpec]:
    """``n`` feasible trials: an object drawn from ``ranges`` (wider than the catalogue), a
    start/goal pair in the workspace, a motion and a profile. A draw the arm cannot execute or
    whose object the gentle grasp cannot lift is drawn again (deterministically). A draw whose
    object turns past the slip threshold in the hand while it is grasped and lifted (a centre
    of mass off the pads' centre in a grasp set by its weight), before any controller acts, is
    no test of a controller either: it is replaced in its place (its name and seed) by a draw
    from a second stream, so that the other draws are the same with or without the rule.

    Raises:
        ValueError: ``n``, ``seed`` or ``ranges`` out of their domain, or fewer than ``n``
            feasible draws in ``20 n`` tries in all (the message gives the last reasons).
    """
    from slipmpc.contract import SLIP_THRESHOLD_DEG
    from slipmpc.sim.env import EnvError, SlipEnv, check_clearance
    from slipmpc.sim.objects import hold_error

    if not is_integer(n, 1) or n > MAX_ROBUSTNESS_DRAWS:
        raise ValueError(f"n must be an integer in [1, {MAX_ROBUSTNESS_DRAWS:,}], got {n!r}")
    if not is_integer(seed, 0) or seed >= 2**32:
        raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}")
    n, seed = int(n), int(seed)
    if ranges is None:
        ranges = ObjectRanges()
    elif not isinstance(ranges, ObjectRanges):
        raise ValueError(f"ranges must be an ObjectRanges, got {type(ranges).__name__}")
    env = SlipEnv()
    why: list[str] = []

    def draw(entropy: list[int], k: int) -> tuple[TrialSpec, float] | None:
        """Draw ``k`` from its generator: the trial and its grasp's turn, or None (unfit)."""
        rng = np.random.default_rng(np.random.SeedSequence(entropy))
        obj = ranges.draw(rng, f"R{k:03d}")
        start, goal = random_pose_pair(rng)
        motion = str(rng.choice(MOTIONS))
        profile = str(rng.choice(PROFILES))
        spec = TrialSpec(obj, motion, profile, start=start, goal=goal, seed=k)
        reason = hold_error(obj)  # two pads cannot hold it within its safe force
        if reason:
            why.append(reason)
            return None
        try:
            check_clearance(obj, start, goal, env.config)
            obs = env.reset(obj, motion, profile, start=start, goal=goal)
        except (EnvError, RuntimeError) as exc:  # beyond the arm, or a pose out of reach
            why.append(str(exc))
            return None
        if obs.done:
            why.append("the grasp could not hold it")
            return None
        return spec, env.grasp_turn_deg

    specs: list[TrialSpec] = []
    tries = spare = 0

    def check_budget() -> None:
        if tries + spare >= 20 * n:
            raise ValueError(
                f"only {len(specs)} of {n} draws were feasible in {tries + spare} tries; the "
                f"last reasons: {why[-3:]}"
            )

    while len(specs) < n:
        k = len(specs)
        got = None
        while got is None:
            check_budget()
            got = draw([seed, tries], k)
            tries += 1
        spec, turn = got
        while abs(turn) > SLIP_THRESHOLD_DEG:  # it slipped in the grasp: replace it in place
            why.append(f"it turned {turn:+.1f} deg in the hand during the grasp")
            check_budget()
            # [seed, spare, 1] is never one of the main stream's [seed, i] (zero-padded alike)
            again = draw([seed, spare, 1], k)
            spare += 1
            if again is not None:
                spec, turn = again
        specs.append(spec)
    return specs


def robustness(cfg: ExperimentConfig) -> dict[str, Any]:
    """Every controller on the same draws of objects wider than the catalogue and random
    feasible poses; per draw, proactive against open loop (paired)."""
    _reject(cfg, "robustness", "it draws motions and profiles at random")
    if cfg.objects is not None:
        raise ValueError("robustness draws its objects; it takes no --objects")
    n = cfg.repeats or ROBUSTNESS_DRAWS
    ranges = ObjectRanges()
    specs = robustness_draws(n, 0, ranges)
    controllers = TABLE_CONTROLLERS
    jobs = [Job(c, s) for s in specs for c in controllers]
    results, wall = _run(cfg, jobs, "robustness")
    agg: dict[str, Any] = {}
    for c in controllers:
        rows = [r.metrics for r in results if r.job.controller == c]
        agg[c] = {
            "all_trials": _stats_json(aggregate(rows)),
            "rts_zero_share": float(np.mean([r["rts"] == 0 for r in rows])),
            "dropped": int(sum(bool(r["dropped"]) for r in rows)),
            "crushed": int(sum(bool(r.get("crushed", False)) for r in rows)),
            "arrived_share": float(
                np.mean([not math.isnan(float(r["completion_s"])) for r in rows])
            ),
        }
    comparisons = _comparisons(results, BASELINES)
    by = {(r.job.controller, r.job.spec.seed): r.metrics for r in results}
    worse = [
        i for i in range(len(specs)) if by[("proactive", i)]["rts"] > by[("open-loop", i)]["rts"]
    ]
    ol = agg["open-loop"]["all_trials"]["rts"]["mean"]
    pro = agg["proactive"]["all_trials"]["rts"]["mean"]
    share = pro / ol if ol else float("nan")
    targets: dict[str, dict[str, Any]] = {
        "no_draw_worse_than_open_loop": {"measured": len(worse), "met": not worse},
        "rts_at_most_half_of_open_loop": {"measured": share, "met": bool(ol) and pro <= 0.5 * ol},
    }
    lines = [
        _fmt_row(["Control", *HEAD, "RTS = 0", "dropped", "crushed", "arrived"]),
        _fmt_row(["---"] * (5 + len(HEAD))),
    ]
    for c in controllers:
        st = aggregate([r.metrics for r in results if r.job.controller == c])
        a = agg[c]
        lines.append(
            _fmt_row(
                [
                    ROW_LABELS[c],
                    *_metric_cells(st, c),
                    f"{a['rts_zero_share']:.0%}",
                    str(a["dropped"]),
                    str(a["crushed"]),
                    f"{a['arrived_share']:.0%}",
                ]
            )
        )
    md = (
        "# Robustness (simulation): objects wider than the catalogue, random poses\n\n"
        f"{n} draws (object from {ranges.to_dict()}, start/goal in the workspace, motion and "
        f"profile at random), each run by every controller: {len(jobs)} trials, "
        f"{wall / 60:.1f} min.\n\n"
        + "\n".join(lines)
        + "\n\n## Paired differences (proactive − baseline, same draws)\n\n"
        + _paired_md(comparisons)
        + f"\nDraws where proactive's RTS is above open loop's: {len(worse)} of {n}"
        + (f" ({', '.join(specs[i].object_name for i in worse)})" if worse else "")
        + (
            f"; proactive's mean RTS is {share:.0%} of open loop's.\n"
            if ol
            else "; open loop does not slip in any draw (no ratio to it).\n"
        )
    )
    payload = {
        **_header(cfg, "robustness", wall, 1, results),
        "draws": n,
        "object_ranges": ranges.to_dict(),
        "aggregate": agg,
        "paired": comparisons,
        "targets": targets,
        "draws_worse_than_open_loop": [specs[i].to_dict() for i in worse],
        "trials": [{**r.row(), "object_spec": r.job.spec.object_spec.to_json()} for r in results],
    }
    _write(cfg, "robustness", payload, md)
    from .plots import plot_robustness

    plot_robustness(payload["trials"], cfg.out / "robustness.png")
    return payload


RUNNERS: dict[str, Callable[[ExperimentConfig], dict[str, Any]]] = {
    "table1": table1,
    "table2": table2,
    "table3": table3,
    "reactive-vs-proactive": reactive_vs_proactive,
    "fig3": fig3,
    "tune": tune,
    "robustness": robustness,
}


def _reject(cfg: ExperimentConfig, name: str, why: str) -> None:
    """Options an experiment has no use for are an error, not silently ignored."""
    given = [opt for opt, v in (("--motions", cfg.motions), ("--profiles", cfg.profiles)) if v]
    if given:
        raise ValueError(f"{name} takes no {' or '.join(given)}: {why}")


def run_experiment(name: str, cfg: ExperimentConfig) -> dict[str, Any]:
    """Run experiment ``name`` (one of :data:`EXPERIMENTS`); ValueError lists the valid ones,
    or names an option the experiment does not take, or an ``out`` that is not a directory, or
    a video folder that cannot be written (checked before the run, not after it)."""
    if name not in RUNNERS:
        raise ValueError(f"unknown experiment {name!r}; valid experiments: {list(EXPERIMENTS)}")
    check_output_dir(cfg.out)
    if cfg.videos:
        from slipmpc.sim.render import check_rendering
        from slipmpc.video import check_video_folder

        check_video_folder(cfg.out / VIDEO_DIR)
        check_rendering()
    created = not cfg.out.exists()
    cfg.out.mkdir(parents=True, exist_ok=True)
    try:
        return RUNNERS[name](cfg)
    except BaseException:
        if created:  # a run that failed before writing anything leaves no empty folder behind
            with contextlib.suppress(OSError):
                cfg.out.rmdir()  # only when empty: results already written stay
        raise


__all__ = ["EXPERIMENTS", "ExperimentConfig", "run_experiment"]
