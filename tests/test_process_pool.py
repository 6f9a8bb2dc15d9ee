"""Worker pools fail loudly: a failing set-up, a dead worker and a failing task all raise."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from slipmpc.process_pool import WorkerDiedError, run_unordered

_OFFSET = 0


def _setup(offset: int) -> None:
    global _OFFSET
    if offset < 0:
        raise ValueError(f"offset must be >= 0, got {offset}")
    _OFFSET = offset


def _add(x: int) -> int:
    if x == -13:
        raise KeyError("thirteen")
    if x == -666:
        os._exit(1)  # what the OOM killer looks like from the parent
    return x + _OFFSET


def _run(items: list[int], offset: int, check: bool = False) -> list[int]:
    out: list[int] = []
    run_unordered(
        _add,
        items,
        2,
        _setup,
        (offset,),
        out.append,
        context="fork",
        check_setup=(lambda: _setup(offset)) if check else None,
    )
    return sorted(out)


def test_results_of_every_item_with_the_workers_set_up() -> None:
    assert _run(list(range(20)), 100) == list(range(100, 120))


def test_a_failing_set_up_raises_its_own_error_when_checked() -> None:
    with pytest.raises(ValueError, match="offset must be >= 0"):
        _run([1, 2, 3], -1, check=True)


def test_a_failing_set_up_without_a_check_is_a_dead_worker() -> None:
    with pytest.raises(WorkerDiedError, match="worker process died"):
        _run([1, 2, 3], -1)


def test_a_killed_worker_is_reported_not_waited_for() -> None:
    with pytest.raises(WorkerDiedError):
        _run([1, -666, 2], 0, check=True)


def test_a_failing_task_raises_its_error() -> None:
    with pytest.raises(KeyError, match="thirteen"):
        _run([1, -13, 2], 0)


def _mark(path: Path) -> Path:
    time.sleep(0.02)
    path.touch()
    return path


def test_a_failing_consumer_cancels_the_rest(tmp_path: Path) -> None:
    def stop(_: Path) -> None:
        raise RuntimeError("consumer gave up")

    items = [tmp_path / f"{i}" for i in range(200)]
    with pytest.raises(RuntimeError, match="consumer gave up"):
        run_unordered(_mark, items, 2, _setup, (0,), stop, context="fork")
    # The two running and the few already queued finish; the other ~190 never start.
    assert len(list(tmp_path.iterdir())) < 20
