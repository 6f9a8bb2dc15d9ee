"""Data collection (open-loop trials → HDF5) and the reader used by training code.

* :func:`~slipmpc.data.collect.collect` — run trials in parallel, write one HDF5 file,
  atomic per trial and resumable;
* :func:`~slipmpc.data.dataset.load` / :func:`~slipmpc.data.dataset.iter_trials` —
  read it back as :class:`~slipmpc.data.dataset.TrialData`;
* :func:`~slipmpc.data.dataset.slip_statistics` — share of slipping steps / trials.
"""

from slipmpc.data.collect import CollectError, CollectResult, collect, plan_trials
from slipmpc.data.dataset import (
    FORMAT_VERSION,
    DatasetError,
    TrialData,
    iter_trials,
    load,
    slip_statistics,
)

__all__ = [
    "FORMAT_VERSION",
    "CollectError",
    "CollectResult",
    "DatasetError",
    "TrialData",
    "collect",
    "iter_trials",
    "load",
    "plan_trials",
    "slip_statistics",
]
