"""Worker pools fail loudly: a failing set-up, a dead worker and a failing task all raise."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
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


_ORPHAN_SCRIPT = """
import os, sys, time
from slipmpc.cli import _sigterm_raises
from slipmpc.process_pool import run_unordered

def nap(path):
    open(path + "." + str(os.getpid()), "w").close()
    time.sleep(120)

def nothing():
    pass

if __name__ == "__main__":
    # As the CLI runs it: a SIGTERM handler that a forked worker inherits.
    with _sigterm_raises():
        run_unordered(nap, [sys.argv[1]] * 4, 2, nothing, (), print, context=sys.argv[2])
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"  # a zombie has ended
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("context", ["spawn", "fork"])  # experiment, collect
def test_workers_end_when_their_parent_is_killed(tmp_path: Path, context: str) -> None:
    script = tmp_path / "orphans.py"
    script.write_text(_ORPHAN_SCRIPT)
    mark = tmp_path / "started"
    p = subprocess.Popen([sys.executable, str(script), str(mark), context])
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("started.*"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = [int(f.suffix[1:]) for f in tmp_path.glob("started.*")]
        assert len(workers) == 2, "the workers did not start"
        p.kill()  # SIGKILL: the parent gets no chance to stop them
        p.wait(timeout=10)
        deadline = time.monotonic() + 10
        while any(map(_alive, workers)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(map(_alive, workers)), "workers outlived their killed parent"
    finally:  # a regression must not leave orphans running on the test machine
        for w in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(w, signal.SIGKILL)
        p.kill()
