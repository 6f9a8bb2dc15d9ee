"""Running many trials in workers (one env + controllers per worker), with progress.

A :class:`Job` names a controller, optional settings overrides and a :class:`TrialSpec`;
:func:`run_jobs` runs them over ``workers`` workers (``fork``-free ``spawn`` context, one
ONNX Runtime thread each) and returns one :class:`TrialResult` per job in job order.

Where the workers run is the :class:`~slipmpc.sweep.Backend` (re-exported here): ``process``
(worker processes on this machine) or ``ray`` (Ray actors, one CPU each, on a cluster reached
by its address or on a local one started for the run), both through
:func:`~slipmpc.sweep.run_tasks`. A trial's result depends only on its job, so both backends
give the same results for the same jobs.
"""

from __future__ import annotations

import json
import os
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from slipmpc.control.baselines import SlipDetector
from slipmpc.control.factory import ControllerSettings, make_controller
from slipmpc.control.interface import Controller
from slipmpc.sim.env import SlipEnv
from slipmpc.sim.randomise import Randomisation
from slipmpc.sweep import BACKENDS, Backend, BackendError, run_tasks

from .runner import TrialSpec, run_trial, trial_title

__all__ = ["BACKENDS", "Backend", "BackendError", "Job", "TrialResult", "run_jobs", "run_tasks"]


@dataclass(frozen=True)
class Job:
    """One trial to run.

    Attributes:
        controller: registry name.
        spec: the task.
        overrides: JSON object string of :class:`ControllerSettings` field overrides
            (``{"trajectory": {...}}``, ``{"grip": {...}}``, ``{"variant": "small"}``,
            ``{"precision": "int8"}``, ``{"ensemble": true}``), ``""`` for none. The monitor
            keeps the base settings' variant, so the logged detections stay comparable across jobs.
        tag: free label carried to the result (e.g. the tuning grid point).
        keep_series: return the trial's series (else metrics only).
        video: render the trial into this video file (``.mp4``/``.gif``), ``""`` for none.
    """

    controller: str
    spec: TrialSpec
    overrides: str = ""
    tag: str = ""
    keep_series: bool = False
    video: str = ""


@dataclass
class TrialResult:
    """Metrics (and optionally the series) of one finished :class:`Job`."""

    job: Job
    metrics: dict[str, Any]
    series: dict[str, Any] | None = None
    config: dict[str, Any] = field(default_factory=dict)

    def row(self) -> dict[str, Any]:
        """Flat JSON row: controller, tag, trial description, metrics."""
        return {
            "controller": self.job.controller,
            "tag": self.job.tag,
            **self.job.spec.to_dict(),
            **self.metrics,
        }


def trial_key(spec: TrialSpec) -> tuple[int, int]:
    """The key of a trial's randomised draw: its task (object, motion, profile, poses) and
    seed, not its controller, so every controller meets the same world in a task."""
    task = [spec.object_spec.to_json(), spec.motion, spec.profile, spec.start, spec.goal]
    return (zlib.crc32(json.dumps(task).encode()), int(spec.seed))


def randomise_jobs(jobs: Sequence[Job], randomisation: Randomisation) -> list[Job]:
    """``jobs`` with their trials' worlds drawn (:attr:`TrialSpec.effects`).

    Raises:
        RandomisationError: the ranges take an object out of what the world holds.
    """
    objects = {j.spec.object_spec for j in jobs}
    randomisation.check(sorted(objects, key=lambda o: o.name))
    return [
        replace(
            j,
            spec=replace(j.spec, effects=randomisation.draw(j.spec.object_spec, trial_key(j.spec))),
        )
        for j in jobs
    ]


class _Worker:
    """Per-process state: one env, a monitor classifier, controllers built on demand."""

    def __init__(self, base: ControllerSettings) -> None:
        self.base = base
        self.env = SlipEnv()
        self.monitor = SlipDetector(base.models_dir, base.threads, base.variant)
        self.controllers: dict[tuple[str, str], Controller] = {}

    def controller(self, name: str, overrides: str) -> Controller:
        key = (name, overrides)
        if key not in self.controllers:
            extra = json.loads(overrides) if overrides else {}
            settings = ControllerSettings(
                models_dir=self.base.models_dir,
                variant=extra.get("variant", self.base.variant),
                precision=extra.get("precision", self.base.precision),
                ensemble=extra.get("ensemble", self.base.ensemble),
                threads=self.base.threads,
                trajectory={**self.base.trajectory, **extra.get("trajectory", {})},
                grip={**self.base.grip, **extra.get("grip", {})},
            )
            self.controllers[key] = make_controller(name, settings)
        return self.controllers[key]

    def run(self, job: Job) -> TrialResult:
        controller = self.controller(job.controller, job.overrides)
        if job.video:
            from slipmpc.video import TrialRecorder

            with TrialRecorder(
                job.video, title=trial_title(job.controller, job.spec, job.tag)
            ) as rec:
                log = run_trial(self.env, controller, job.spec, self.monitor, on_step=rec)
        else:
            log = run_trial(self.env, controller, job.spec, self.monitor)
        series = log.to_json()["series"] if job.keep_series else None
        return TrialResult(job, log.metrics.to_dict(), series, log.controller_config)


_STATE: _Worker | None = None


def _init(base: ControllerSettings) -> None:
    global _STATE
    _STATE = _Worker(base)


def _run(item: tuple[int, Job]) -> tuple[int, TrialResult]:
    assert _STATE is not None
    return item[0], _STATE.run(item[1])


def run_jobs(
    jobs: Sequence[Job],
    base: ControllerSettings,
    workers: int | None = None,
    progress: bool = True,
    desc: str = "trials",
    backend: Backend | None = None,
) -> list[TrialResult]:
    """Run ``jobs`` over ``workers`` workers of ``backend`` (default: processes; workers
    default: all cores); results in job order.

    ``workers=1`` with the process backend runs in this process (no pool), which tests and
    profiling use.
    """
    b = backend or Backend()
    n = min(len(jobs), workers or os.cpu_count() or 1)
    out: list[TrialResult | None] = [None] * len(jobs)
    if b.kind == "ray" and base.models_dir is not None:  # a Ray worker has its own directory
        base = replace(base, models_dir=str(Path(base.models_dir).resolve()))
    bar = tqdm(total=len(jobs), desc=desc, disable=not progress, unit="trial")
    try:
        if n <= 1 and b.kind == "process":
            _init(base)
            for i, job in enumerate(jobs):
                out[i] = _run((i, job))[1]
                bar.update()
        else:
            # The workers' monitor, loaded here first: a bad models directory is then one
            # error here, not a traceback from every worker's initializer before it.
            SlipDetector(base.models_dir, base.threads, base.variant)

            def done(item: tuple[int, TrialResult]) -> None:
                out[item[0]] = item[1]
                bar.update()

            run_tasks(
                _run,
                list(enumerate(jobs)),
                n,
                _init,
                (base,),
                done,
                backend=b,
                context="spawn",  # not fork: the parent may hold ONNX Runtime threads
                check_setup=lambda: _Worker(base),
            )
    finally:
        bar.close()
    return [r for r in out if r is not None]


__all__ = [
    "BACKENDS",
    "Backend",
    "BackendError",
    "Job",
    "TrialResult",
    "randomise_jobs",
    "run_jobs",
    "run_tasks",
    "trial_key",
]
