"""Closed-loop evaluation: the trial runner, the paper's metrics, experiments and figures.

* :mod:`.runner` — :func:`run_trial`, :class:`TrialSpec`, :class:`TrialLog`;
* :mod:`.metrics` — RTS, MOR, DRT, ROV, ET per trial and their aggregates;
* :mod:`.parallel` — trials over worker processes with progress;
* :mod:`.experiments` — Table 1/2/3, reactive vs proactive, Fig. 3, tuning;
* :mod:`.plots` — matplotlib figures.
"""

from .metrics import METRIC_KEYS, TrialMetrics, aggregate, drt, mor, rts, trial_metrics
from .runner import TrialLog, TrialSpec, normalise_motion, normalise_profile, run_trial

__all__ = [
    "METRIC_KEYS",
    "TrialLog",
    "TrialMetrics",
    "TrialSpec",
    "aggregate",
    "drt",
    "mor",
    "normalise_motion",
    "normalise_profile",
    "rts",
    "run_trial",
    "trial_metrics",
]
