"""Learned models: ACTP tactile forward model and LSTM slip classifier (PyTorch → ONNX).

Importing this package does not import torch (torch is in the optional ``train`` extra);
the torch-based pieces are loaded on first use:

* :func:`train_main` (``slipmpc train``), :func:`export_main` (``slipmpc export``),
  :func:`evaluate_main` (``slipmpc evaluate-models``), :func:`quantize_main` (``slipmpc
  quantize``), :func:`train_ensemble_main` (``slipmpc train-ensemble``): argparse entry
  points taking ``argv``;
* :func:`export_random`: randomly initialised models of the real architecture, exported with
  the exact ONNX contract (for the Rust controller's tests and benches);
* :class:`ACTP`, :class:`SlipClassifier`, :class:`SlipEnsemble` (K slip classifiers on
  predicted frames and planned actions, :mod:`.ensemble`) and their configs (torch modules);
* torch-free: :mod:`.windows` (trials, windows, split), :mod:`.evaluate`.

The model files' contract (names, variants, metadata, I/O) is :mod:`slipmpc.model_files`.
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib import import_module
from pathlib import Path
from typing import Any

from slipmpc import model_files as mf

from .windows import TEST_OBJECTS, Split, Trial, Windows, make_windows, split_trials

_LAZY = {
    "ACTP": ".actp",
    "ACTPConfig": ".actp",
    "SlipClassifier": ".classifier",
    "ClassifierConfig": ".classifier",
    "load_model": ".checkpoint",
    "save_model": ".checkpoint",
    "export_models": ".export",
    "train_models": ".train",
    "TrainConfig": ".train",
    "evaluate_models": ".evaluate",
    "load_trials": ".data",
    "import_models": ".onnx_import",
    "export_int8_rollout": ".quantize",
    "SlipEnsemble": ".ensemble",
    "EnsembleConfig": ".ensemble",
    "EnsembleTrainConfig": ".ensemble",
    "train_ensemble": ".ensemble",
    "load_ensemble": ".ensemble",
    "export_ensemble": ".export",
    "export_random_ensemble": ".export",
    "export_int8_ensemble": ".quantize",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def train_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc train`` (see ``slipmpc train --help``)."""
    from .train_cli import train_main as f

    return f(argv)


def export_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc export`` (see ``slipmpc export --help``)."""
    from .export import export_main as f

    return f(argv)


def evaluate_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc evaluate-models`` (see ``slipmpc evaluate-models --help``)."""
    from .evaluate import evaluate_main as f

    return f(argv)


def quantize_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc quantize`` (see ``slipmpc quantize --help``)."""
    from .quantize import quantize_main as f

    return f(argv)


def train_ensemble_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc train-ensemble`` (see ``slipmpc train-ensemble --help``)."""
    from .ensemble import train_ensemble_main as f

    return f(argv)


def export_random(
    out_dir: str | Path, hidden: int = 200, seed: int = 0, variant: str = mf.DEFAULT_VARIANT
) -> dict[str, Any]:
    """Export randomly initialised ACTP + classifier (hidden size ``hidden``) to ``out_dir``.

    Writes ``variant``'s ``actp.onnx``, ``slip_classifier.onnx`` and the extra graphs
    (``actp_slip``, ``actp_encode``, ``actp_rollout``, ``actp_rollout_slip``); returns the
    parity report. Needs torch.
    """
    from .export import export_random as f

    return f(out_dir, hidden=hidden, seed=seed, variant=variant)


__all__ = [
    "TEST_OBJECTS",
    "Split",
    "Trial",
    "Windows",
    "evaluate_main",
    "export_main",
    "export_random",
    "quantize_main",
    "make_windows",
    "split_trials",
    "train_ensemble_main",
    "train_main",
    *_LAZY,
]
