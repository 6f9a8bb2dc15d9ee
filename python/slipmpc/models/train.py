"""Training of ACTP and the slip classifier (CPU, seeded, resumable, early stopping).

Pipeline of :func:`train_models` (``slipmpc train``, :mod:`.train_cli`):

1. split the trials by trial id (test objects excluded, see :func:`split_trials`) and fit the
   normalisation on the training trials only;
2. cut sliding windows (10 context + 10 horizon steps);
3. train ACTP with L1 loss on the 10 predicted frames (normalised units, autoregressive
   rollout), Adam, early stopping on the validation loss;
4. predict the frames of every training and validation window with the best ACTP and train
   the classifier on those *predicted* frames (as in the paper) with class-weighted BCE on
   logits; validation loss and P/R/F1 on both predicted and ground-truth frames, early
   stopping on the predicted-frame validation loss.

Files in the run directory: ``actp.pt`` / ``classifier.pt`` (best weights, normalisation
inside), ``actp_state.pt`` / ``classifier_state.pt`` (resume state after the last finished
epoch), ``split.json`` (trial ids per part), ``metrics.json``.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from tqdm.auto import tqdm

from slipmpc import InputError
from slipmpc.model_files import THRESHOLD_KEY
from slipmpc.result_files import write_json

from .actp import ACTP, ACTPConfig
from .checkpoint import save_model
from .classifier import ClassifierConfig, SlipClassifier, slip_loss
from .metrics import horizon_metrics, prf
from .normalisation import fit_normalisation
from .windows import Split, Trial, Windows, make_windows, split_trials

#: What a run directory holds (see the module's docstring).
RUN_FILES = (
    "actp.pt",
    "classifier.pt",
    "actp_state.pt",
    "classifier_state.pt",
    "split.json",
    "metrics.json",
)

#: Largest LSTM size, torch thread count, epoch count, batch and seed training takes.
MAX_HIDDEN, MAX_THREADS, MAX_EPOCHS, MAX_BATCH, MAX_SEED = 4096, 256, 100_000, 1 << 20, 2**53


def refuse_finished_run(out: str | Path, files: Sequence[str], resume: bool, advice: str) -> None:
    """Refuse a run directory that already holds any of ``files`` unless the run is resumed.

    Raises:
        InputError: naming the files found and ``advice`` (how to resume or where else to go).
    """
    held = [n for n in files if (Path(out) / n).exists()]
    if held and not resume:
        raise InputError(f"{str(out)!r} already holds a training run ({', '.join(held)}); {advice}")


def check_settings(
    config: object,
    integers: Sequence[tuple[str, int, int]],
    positive: Sequence[str] = (),
    optional: Sequence[str] = (),
) -> None:
    """Check a training configuration's fields: ``integers`` (name, low, high) are ints in
    that range, ``positive`` finite numbers > 0; ``optional`` ones may also be None.

    Raises:
        InputError: the first field that is not, with its range.
    """
    name = type(config).__name__
    for key, low, high in integers:
        v = getattr(config, key)
        if v is None and key in optional:
            continue
        if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
            raise InputError(f"{name}.{key} must be an integer in [{low}, {high}], got {v!r}")
    for key in positive:
        v = getattr(config, key)
        if v is None and key in optional:
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 < v < math.inf:
            raise InputError(f"{name}.{key} must be a finite number > 0, got {v!r}")


@dataclass
class TrainConfig:
    """Hyper-parameters (defaults: the paper's public code where it fixes them)."""

    hidden: int = 200
    classifier_hidden: int | None = None
    """Classifier LSTM size (default: ``hidden``)."""
    epochs: int = 30
    classifier_epochs: int = 40
    patience: int = 5
    """Stop after this many epochs without a lower validation loss."""
    batch_size: int = 128
    lr: float = 1e-3
    classifier_lr: float = 1e-3
    pos_weight: float = 3.0
    seed: int = 0
    val_fraction: float = 0.15
    stride: int = 1
    """Step between window starts in the training set (validation always uses 1)."""
    threads: int = 1
    classifier_input: str = "pred"
    """Classifier training frames: ``pred`` (ACTP-predicted, paper), ``gt`` or ``both``."""
    residual: bool = False
    """ACTP predicts frame changes (see :class:`ACTPConfig`); off = the paper's model."""
    time_budget_s: float | None = None
    """Stop the ACTP phase early (after a finished epoch) once this much wall time passed."""

    def __post_init__(self) -> None:
        if self.classifier_input not in ("pred", "gt", "both"):
            raise InputError(
                f"classifier_input must be 'pred', 'gt' or 'both', got {self.classifier_input!r}"
            )
        # Upper bounds where a larger value only ends in an allocation failure or a wait of
        # days: a 1e8-unit LSTM asks for 77 GB, 1e5 threads exhaust the address space.
        check_settings(
            self,
            integers=(
                ("hidden", 1, MAX_HIDDEN),
                ("classifier_hidden", 1, MAX_HIDDEN),
                ("epochs", 1, MAX_EPOCHS),
                ("classifier_epochs", 1, MAX_EPOCHS),
                ("batch_size", 1, MAX_BATCH),
                ("patience", 1, MAX_EPOCHS),
                ("stride", 1, MAX_EPOCHS),
                ("threads", 1, MAX_THREADS),
                ("seed", 0, MAX_SEED),
            ),
            positive=("lr", "classifier_lr", "pos_weight", "time_budget_s"),
            optional=("classifier_hidden", "time_budget_s"),
        )
        if not (isinstance(self.val_fraction, int | float) and 0.0 < self.val_fraction < 1.0):
            raise InputError(f"val_fraction must be in (0, 1), got {self.val_fraction!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _seed_all(seed: int) -> None:
    torch.manual_seed(seed)


def _batches(n: int, batch: int, gen: torch.Generator | None) -> list[Tensor]:
    order = torch.randperm(n, generator=gen) if gen is not None else torch.arange(n)
    return list(torch.split(order, batch))


def _fit(
    phase: str,
    model: nn.Module,
    train: Sequence[Tensor],
    val: dict[str, Sequence[Tensor]],
    loss_fn: Callable[[nn.Module, Sequence[Tensor]], Tensor],
    epochs: int,
    lr: float,
    cfg: TrainConfig,
    out_dir: Path,
    resume: bool,
    extra_val: Callable[[nn.Module], dict[str, Any]] | None = None,
    time_budget_s: float | None = None,
) -> dict[str, Any]:
    """Generic loop: Adam, shuffled mini-batches, early stopping on ``val[first key]``.

    The state after every epoch goes to ``{phase}_state.pt``; with ``resume`` a run continues
    from there (same shuffling: the order of epoch e is seeded by ``seed + e``).
    """
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    state_path = out_dir / f"{phase}_state.pt"
    history: list[dict[str, Any]] = []
    best, best_epoch, bad, start = math.inf, -1, 0, 0
    best_state = {k: v.clone() for k, v in model.state_dict().items()}
    elapsed0 = 0.0
    done = False
    if resume and state_path.is_file():
        st = torch.load(state_path, map_location="cpu", weights_only=False)
        model.load_state_dict(st["model"])
        opt.load_state_dict(st["optimizer"])
        torch.set_rng_state(st["torch_rng"])
        history, best, best_epoch, bad = st["history"], st["best"], st["best_epoch"], st["bad"]
        best_state, start, elapsed0, done = (
            st["best_state"],
            st["epoch"] + 1,
            st["elapsed_s"],
            st["done"],
        )
        tqdm.write(f"[{phase}] resuming after epoch {start - 1} (best val {best:.5f})")
    n = len(train[0])
    val_key = next(iter(val))
    t0 = time.perf_counter() - elapsed0
    stop_reason = "finished" if done else "max_epochs"
    for epoch in range(start, epochs):
        if done:
            break
        model.train()
        gen = torch.Generator().manual_seed(cfg.seed * 1000 + epoch)
        batches = _batches(n, cfg.batch_size, gen)
        total, count = 0.0, 0
        bar = tqdm(
            batches,
            desc=f"{phase} epoch {epoch + 1}/{epochs}",
            leave=False,
            unit="batch",
            mininterval=2.0,
        )
        for idx in bar:
            loss = loss_fn(model, [t[idx] for t in train])
            opt.zero_grad(set_to_none=True)
            loss.backward()  # type: ignore[no-untyped-call]  # torch leaves Tensor.backward unannotated
            nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
            bar.set_postfix(loss=f"{total / count:.4f}", refresh=False)
        row: dict[str, Any] = {"epoch": epoch + 1, "train_loss": total / max(count, 1)}
        row.update({f"val_loss_{k}": _eval_loss(model, v, loss_fn, cfg) for k, v in val.items()})
        if extra_val is not None:
            row.update(extra_val(model))
        row["elapsed_s"] = time.perf_counter() - t0
        history.append(row)
        cur = row[f"val_loss_{val_key}"]
        if cur < best - 1e-6:
            best, best_epoch, bad = cur, epoch + 1, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            bad += 1
        tqdm.write(
            f"[{phase}] epoch {epoch + 1}: train {row['train_loss']:.5f} "
            + " ".join(f"{k} {v:.5f}" for k, v in row.items() if k.startswith("val_loss"))
            + f" ({row['elapsed_s']:.0f} s)"
        )
        if bad >= cfg.patience:
            done, stop_reason = True, f"early_stopping (patience {cfg.patience})"
        elif time_budget_s is not None and row["elapsed_s"] >= time_budget_s:
            done, stop_reason = True, f"time_budget ({time_budget_s:.0f} s)"
        # Atomically: a kill during the write must leave the previous epoch's state to resume.
        partial = state_path.with_name(state_path.name + ".partial")
        torch.save(
            {
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "torch_rng": torch.get_rng_state(),
                "history": history,
                "best": best,
                "best_epoch": best_epoch,
                "bad": bad,
                "best_state": best_state,
                "epoch": epoch,
                "elapsed_s": row["elapsed_s"],
                "done": done,
            },
            partial,
        )
        partial.replace(state_path)
    model.load_state_dict(best_state)
    model.eval()
    return {
        "history": history,
        "best_val_loss": best,
        "best_epoch": best_epoch,
        "epochs_run": len(history),
        "stop_reason": stop_reason,
        "wall_time_s": history[-1]["elapsed_s"] if history else 0.0,
    }


@torch.no_grad()
def _eval_loss(
    model: nn.Module,
    data: Sequence[Tensor],
    loss_fn: Callable[[nn.Module, Sequence[Tensor]], Tensor],
    cfg: TrainConfig,
) -> float:
    model.eval()
    n = len(data[0])
    if n == 0:
        return float("nan")
    total = 0.0
    for idx in _batches(n, 1024, None):
        total += float(loss_fn(model, [t[idx] for t in data])) * len(idx)
    return total / n


def actp_loss(model: nn.Module, batch: Sequence[Tensor]) -> Tensor:
    """L1 loss in normalised tactile units over the h predicted frames."""
    assert isinstance(model, ACTP)
    tc, rc, act, target = batch
    pred = model.forward_normalised(
        model.norm_tactile(tc), model.norm_twist(rc), model.norm_twist(act)
    )
    return (pred - model.norm_tactile(target)).abs().mean()


@torch.no_grad()
def predict_frames(actp: ACTP, w: Windows, batch: int = 1024) -> np.ndarray:
    """[N, h, 48] frames predicted by ``actp`` for every window (raw units)."""
    actp.eval()
    out = []
    for i in range(0, len(w), batch):
        out.append(
            actp(
                torch.from_numpy(w.tactile_context[i : i + batch]),
                torch.from_numpy(w.robot_context[i : i + batch]),
                torch.from_numpy(w.actions[i : i + batch]),
            ).numpy()
        )
    if not out:
        return np.zeros((0, actp.config.horizon, actp.config.tactile_dim), dtype=np.float32)
    return np.concatenate(out)


@torch.no_grad()
def classify(clf: SlipClassifier, frames: np.ndarray, batch: int = 2048) -> np.ndarray:
    """[N, T] slip probabilities of [N, T, 48] raw frames."""
    clf.eval()
    if len(frames) == 0:
        return np.zeros(frames.shape[:2], dtype=np.float32)
    return np.concatenate(
        [clf(torch.from_numpy(frames[i : i + batch])).numpy() for i in range(0, len(frames), batch)]
    )


RECALL_TARGET = 0.9
"""Recall the calibrated operating threshold aims for (slip anywhere in the horizon)."""


def recall_threshold(
    prob: np.ndarray, target: np.ndarray, recall: float = RECALL_TARGET
) -> dict[str, float | None]:
    """Largest probability threshold whose "slip anywhere in the horizon" recall on
    [N, h] validation probabilities reaches ``recall`` (grid step 0.01), with its P/R/F1."""
    anywhere_t = np.asarray(target, dtype=bool).any(axis=1)
    best: dict[str, float | None] = {
        "threshold": 0.01,
        "precision": None,
        "recall": None,
        "f1": None,
    }
    for th in np.arange(0.99, 0.0, -0.01):
        m = prf((prob >= th).any(axis=1), anywhere_t)
        if m["recall"] is not None and m["recall"] >= recall:
            return {
                "threshold": round(float(th), 2),
                **{k: m[k] for k in ("precision", "recall", "f1")},
            }
    # No slip in the validation windows, or none found even at 0.01: the controller would
    # then see slip everywhere, so say so rather than ship it quietly.
    warnings.warn(
        f"no threshold reaches slip recall {recall} on the validation windows "
        f"({int(anywhere_t.sum())} of {anywhere_t.size} hold slip); stored 0.01, which flags "
        "slip almost everywhere: collect more trials with slip",
        stacklevel=2,
    )
    return best


def data_summary(split: Split, windows: dict[str, Windows]) -> dict[str, Any]:
    """Trial/window/slip counts per split part and object."""
    out: dict[str, Any] = {}
    for part, trials in (("train", split.train), ("val", split.val), ("test", split.test)):
        per_obj: dict[str, dict[str, int]] = {}
        for t in trials:
            d = per_obj.setdefault(t.object_name, {"trials": 0, "steps": 0, "slip_steps": 0})
            d["trials"] += 1
            d["steps"] += len(t)
            d["slip_steps"] += int(t.slip.sum())
        steps = sum(len(t) for t in trials)
        slip = sum(int(t.slip.sum()) for t in trials)
        out[part] = {
            "trials": len(trials),
            "steps": steps,
            "slip_fraction": slip / steps if steps else 0.0,
            "windows": len(windows[part]) if part in windows else None,
            "objects": per_obj,
        }
    return out


def train_models(
    trials: Sequence[Trial],
    out_dir: str | Path,
    cfg: TrainConfig | None = None,
    resume: bool = False,
    data_info: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train ACTP then the classifier on ``trials``; write checkpoints + metrics into ``out_dir``.

    Args:
        trials: all trials (test-object trials are set aside, never trained on).
        out_dir: run directory (created; one that holds a run is refused unless ``resume``).
        cfg: hyper-parameters.
        resume: continue from the ``*_state.pt`` files of an interrupted run.
        data_info: provenance recorded in ``metrics.json`` (file names, sha256).

    Returns:
        The metrics dict also written to ``out_dir/metrics.json``.

    Raises:
        InputError: ``out_dir`` holds a run and ``resume`` is false, or the trials are too few.
    """
    cfg = cfg or TrainConfig()
    out = Path(out_dir)
    refuse_finished_run(out, RUN_FILES, resume, "pass resume=True or another out_dir")
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    _seed_all(cfg.seed)
    t_start = time.perf_counter()

    split = split_trials(trials, val_fraction=cfg.val_fraction, seed=cfg.seed)
    if not split.train:
        raise InputError("no training trials (all trials belong to test objects?)")
    if not split.val:
        raise InputError("no validation trials: need at least 2 trials of some training object")
    assert not {t.trial_id for t in split.train} & {t.trial_id for t in split.val}
    write_json(out / "split.json", split.ids())
    norm = fit_normalisation(split.train)
    wt = make_windows(split.train, stride=cfg.stride)
    wv = make_windows(split.val)
    if len(wt) == 0 or len(wv) == 0:
        raise InputError(
            f"too few windows (train {len(wt)}, val {len(wv)}): trials must be ≥ 20 steps long"
        )
    summary = data_summary(split, {"train": wt, "val": wv})
    tqdm.write(
        f"data: {len(split.train)} train / {len(split.val)} val / {len(split.test)} test trials, "
        f"{len(wt)} train / {len(wv)} val windows"
    )

    # -- ACTP ------------------------------------------------------------------------------
    _seed_all(cfg.seed)
    actp = ACTP(ACTPConfig(hidden=cfg.hidden, fc1_out=cfg.hidden, residual=cfg.residual))
    actp.set_normalisation(norm)
    train_t = [
        torch.from_numpy(x)
        for x in (wt.tactile_context, wt.robot_context, wt.actions, wt.tactile_target)
    ]
    val_t = [
        torch.from_numpy(x)
        for x in (wv.tactile_context, wv.robot_context, wv.actions, wv.tactile_target)
    ]
    scale = actp.tactile_scale

    def actp_extra(model: nn.Module) -> dict[str, Any]:
        assert isinstance(model, ACTP)
        pred = torch.from_numpy(predict_frames(model, wv))
        err = (pred - val_t[3]).abs()
        return {
            "val_mae_raw": float(err.mean()),
            "val_mae_raw_per_step": err.mean(dim=(0, 2)).tolist(),
            "val_mae_norm": float((err / scale).mean()),
        }

    actp_res = _fit(
        "actp",
        actp,
        train_t,
        {"pred": val_t},
        actp_loss,
        cfg.epochs,
        cfg.lr,
        cfg,
        out,
        resume,
        extra_val=actp_extra,
        time_budget_s=cfg.time_budget_s,
    )
    meta = {
        "seed": cfg.seed,
        "hidden": cfg.hidden,
        **{k: str(v) for k, v in (data_info or {}).items()},
    }
    save_model(out / "actp.pt", actp, meta)

    # -- classifier ------------------------------------------------------------------------
    pred_t = predict_frames(actp, wt)
    pred_v = predict_frames(actp, wv)
    if cfg.classifier_input == "pred":
        x_train, y_train = pred_t, wt.slip_target
    elif cfg.classifier_input == "gt":
        x_train, y_train = wt.tactile_target, wt.slip_target
    else:
        x_train = np.concatenate([pred_t, wt.tactile_target])
        y_train = np.concatenate([wt.slip_target, wt.slip_target])
    _seed_all(cfg.seed + 1)
    clf = SlipClassifier(ClassifierConfig(hidden=cfg.classifier_hidden or cfg.hidden))
    clf.set_normalisation(norm)

    def clf_loss(model: nn.Module, batch: Sequence[Tensor]) -> Tensor:
        assert isinstance(model, SlipClassifier)
        return slip_loss(model.logits(batch[0]), batch[1], cfg.pos_weight)

    def clf_extra(model: nn.Module) -> dict[str, Any]:
        assert isinstance(model, SlipClassifier)
        res: dict[str, Any] = {}
        for name, frames in (("pred", pred_v), ("gt", wv.tactile_target)):
            m = horizon_metrics(classify(model, frames), wv.slip_target)
            for scope in ("all_steps", "anywhere"):
                for k in ("precision", "recall", "f1"):
                    res[f"val_{name}_{scope}_{k}"] = m[scope][k]  # type: ignore[index]
        return res

    yv = torch.from_numpy(wv.slip_target)
    clf_res = _fit(
        "classifier",
        clf,
        [torch.from_numpy(x_train), torch.from_numpy(y_train)],
        {"pred": [torch.from_numpy(pred_v), yv], "gt": [torch.from_numpy(wv.tactile_target), yv]},
        clf_loss,
        cfg.classifier_epochs,
        cfg.classifier_lr,
        cfg,
        out,
        resume,
        extra_val=clf_extra,
    )
    final = clf_extra(clf)
    operating = recall_threshold(classify(clf, pred_v), wv.slip_target, RECALL_TARGET)
    final["threshold_recall90"] = operating
    save_model(out / "classifier.pt", clf, {**meta, THRESHOLD_KEY: operating["threshold"]})
    metrics = {
        "config": cfg.to_dict(),
        "data": {**(data_info or {}), **summary},
        "normalisation": norm.to_dict(),
        "actp": {**actp_res, "final_val": actp_extra(actp)},
        "classifier": {**clf_res, "final_val": final},
        # Training time summed over all (possibly resumed) invocations; this call's own time.
        "train_wall_time_s": actp_res["wall_time_s"] + clf_res["wall_time_s"],
        "wall_time_s_this_call": time.perf_counter() - t_start,
        "torch_threads": cfg.threads,
        "torch_version": torch.__version__,
    }
    write_json(out / "metrics.json", metrics)
    return metrics
