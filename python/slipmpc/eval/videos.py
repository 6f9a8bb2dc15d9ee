"""Which trials of an experiment are rendered, where their videos go, and their titles.

``slipmpc experiment NAME --out DIR --videos N`` renders the first ``N`` trials of the
experiment's job list (the order it queues them in) into ``DIR/videos/``, one file a
trial named ``<index>_<controller>_<object>_<motion>_<profile>_seed<seed>.mp4``. The videos are
made in the worker that runs the trial (:class:`slipmpc.video.TrialRecorder`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from .parallel import Job
from .runner import TrialSpec, motion_label

VIDEO_DIR = "videos"
"""The folder under an experiment's ``--out`` that holds its videos."""


def video_name(
    index: int, controller: str, spec: TrialSpec, ext: str = ".mp4", tag: str = ""
) -> str:
    """The file name of job ``index``'s video (letters, digits, ``-`` and ``_`` only); a job's
    ``tag`` follows the controller, so that the ablation's video is not named like the
    proactive controller's."""
    who = (controller, tag) if tag else (controller,)
    parts = (*who, spec.object_name, motion_label(spec.motion), spec.profile)
    slug = "_".join(re.sub(r"[^A-Za-z0-9-]+", "-", p).strip("-") for p in parts)
    return f"{index:03d}_{slug}_seed{spec.seed}{ext}"


def with_videos(jobs: Sequence[Job], folder: Path, n: int, ext: str = ".mp4") -> list[Job]:
    """``jobs`` with the first ``n`` set to be rendered into ``folder``."""
    if n < 0:
        raise ValueError(f"the number of videos must be >= 0, got {n}")
    return [
        replace(job, video=str(folder / video_name(i, job.controller, job.spec, ext, job.tag)))
        if i < n
        else job
        for i, job in enumerate(jobs)
    ]


__all__ = ["VIDEO_DIR", "video_name", "with_videos"]
