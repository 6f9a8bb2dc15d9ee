"""``slipmpc train``: the command line of :func:`.train.train_models` (and ``--export``).

Kept apart from :mod:`.train` so that training does not import the exporter, which imports
the ensemble, which trains with :mod:`.train`'s loop.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from slipmpc import model_files as mf
from slipmpc.arguments import bounded_int, positive_float, positive_int
from slipmpc.arguments import path as arg_path
from slipmpc.result_files import check_output_dir, write_json

from .export import export_models, load_trained
from .train import (
    MAX_BATCH,
    MAX_EPOCHS,
    MAX_HIDDEN,
    MAX_SEED,
    MAX_THREADS,
    RUN_FILES,
    TrainConfig,
    refuse_finished_run,
    train_models,
)
from .windows import make_windows


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slipmpc train",
        description="Train ACTP and the LSTM slip classifier on a collected HDF5 data set (CPU).",
    )
    p.add_argument("--data", type=arg_path, nargs="+", required=True, help="HDF5 file(s)")
    p.add_argument("--out", type=arg_path, required=True, help="run directory for checkpoints")
    d = TrainConfig()
    size = bounded_int(1, MAX_HIDDEN)
    count = bounded_int(1, MAX_EPOCHS)
    p.add_argument("--hidden", type=size, default=d.hidden, help=f"LSTM size [{d.hidden}]")
    p.add_argument("--classifier-hidden", type=size, default=None, help="[= --hidden]")
    p.add_argument("--epochs", type=count, default=d.epochs, help=f"ACTP max epochs [{d.epochs}]")
    p.add_argument(
        "--classifier-epochs", type=count, default=d.classifier_epochs, help="classifier max epochs"
    )
    p.add_argument("--patience", type=count, default=d.patience, help="early stopping patience")
    p.add_argument("--batch-size", type=bounded_int(1, MAX_BATCH), default=d.batch_size)
    p.add_argument("--lr", type=positive_float, default=d.lr)
    p.add_argument("--classifier-lr", type=positive_float, default=d.classifier_lr)
    p.add_argument(
        "--pos-weight", type=positive_float, default=d.pos_weight, help="BCE slip weight [3]"
    )
    p.add_argument("--seed", type=bounded_int(0, MAX_SEED), default=d.seed)
    p.add_argument("--val-fraction", type=float, default=d.val_fraction)
    p.add_argument("--stride", type=count, default=d.stride, help="training window stride [1]")
    p.add_argument(
        "--threads", type=bounded_int(1, MAX_THREADS), default=d.threads, help="torch threads [1]"
    )
    p.add_argument("--classifier-input", choices=["pred", "gt", "both"], default=d.classifier_input)
    p.add_argument(
        "--residual", action="store_true", help="ACTP predicts frame changes (not the paper's)"
    )
    p.add_argument(
        "--time-budget", type=positive_float, default=None, help="ACTP wall-time budget, s"
    )
    p.add_argument(
        "--limit-trials", type=positive_int, default=None, help="read only the first N trials"
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted run")
    p.add_argument(
        "--export", type=arg_path, default=None, help="also export ONNX graphs into this directory"
    )
    p.add_argument(
        "--variant",
        choices=mf.VARIANTS,
        default=mf.DEFAULT_VARIANT,
        help="variant the --export files are named for [paper]",
    )
    return p


def train_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc train``: parse ``argv``, train, write ``metrics.json`` (and ONNX with --export)."""
    from .data import file_sha256, load_trials

    a = build_parser().parse_args(argv)
    cfg = TrainConfig(
        hidden=a.hidden,
        classifier_hidden=a.classifier_hidden,
        epochs=a.epochs,
        classifier_epochs=a.classifier_epochs,
        patience=a.patience,
        batch_size=a.batch_size,
        lr=a.lr,
        classifier_lr=a.classifier_lr,
        pos_weight=a.pos_weight,
        seed=a.seed,
        val_fraction=a.val_fraction,
        stride=a.stride,
        threads=a.threads,
        classifier_input=a.classifier_input,
        residual=a.residual,
        time_budget_s=a.time_budget,
    )
    # Checked before the data are read: a finished run is not written over, and an export
    # place that cannot be written fails now, not after hours of training.
    check_output_dir(a.out, "--out")
    refuse_finished_run(a.out, RUN_FILES, a.resume, "--resume it or give another --out")
    if a.export is not None:
        check_output_dir(a.export, "--export")
    trials = load_trials(a.data, limit=a.limit_trials)
    info = {
        "files": json.dumps([str(p) for p in a.data]),
        "sha256": json.dumps([file_sha256(p) for p in a.data]),
        "n_trials_read": len(trials),
    }
    metrics = train_models(trials, a.out, cfg, resume=a.resume, data_info=info)
    if a.export is not None:
        actp, clf, meta = load_trained(Path(a.out) / "actp.pt", Path(a.out) / "classifier.pt")
        report = export_models(
            actp,
            clf,
            a.export,
            variant=a.variant,
            meta={**meta, "data_sha256": info["sha256"]},
            windows=make_windows(trials[:4]),
        )
        metrics["export"] = report
        write_json(Path(a.out) / "metrics.json", metrics)
    print(
        json.dumps(
            {
                "actp_best_val_loss": metrics["actp"]["best_val_loss"],
                "classifier_best_val_loss": metrics["classifier"]["best_val_loss"],
                "train_wall_time_s": metrics["train_wall_time_s"],
                "metrics": str(Path(a.out) / "metrics.json"),
            },
            indent=1,
        )
    )
    return 0
