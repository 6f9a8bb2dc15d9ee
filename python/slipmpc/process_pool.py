"""Work spread over worker processes that fails loudly instead of hanging.

``multiprocessing.Pool`` restarts a worker whose initializer raises (a missing model file, a
bad configuration), forever, and loses the task of a worker that is killed (out of memory),
so ``imap_unordered`` never returns. :func:`imap_unordered` here runs on
:class:`concurrent.futures.ProcessPoolExecutor`, which reports both as a broken pool; it then
lets the caller re-run the set-up in this process (so that its own error, which names what is
wrong, reaches the user) before raising.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class WorkerDiedError(RuntimeError):
    """A worker process ended without finishing its task (killed, crashed)."""


def imap_unordered(
    fn: Callable[[T], R],
    items: Iterable[T],
    workers: int,
    initializer: Callable[..., None],
    initargs: tuple[Any, ...] = (),
    context: str = "spawn",
    check_setup: Callable[[], object] | None = None,
) -> Iterator[R]:
    """Yield ``fn(item)`` for every item as the ``workers`` processes finish them.

    Each worker runs ``initializer(*initargs)`` once. If ``fn`` raises, or the consumer stops
    (Ctrl-C, an error), the tasks not yet started are cancelled before the error propagates.
    If a worker dies, ``check_setup()`` runs here first (it should do what the initializer
    does and raise its error); then :class:`WorkerDiedError` is raised.
    """
    ctx = mp.get_context(context)
    try:
        with ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=initializer, initargs=initargs
        ) as pool:
            futures = [pool.submit(fn, item) for item in items]
            try:
                for future in as_completed(futures):
                    yield future.result()
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    except BrokenProcessPool as exc:
        if check_setup is not None:
            check_setup()
        raise WorkerDiedError(
            "a worker process died before finishing its task (out of memory, or a crash: "
            "its output is above)"
        ) from exc


__all__ = ["WorkerDiedError", "imap_unordered"]
