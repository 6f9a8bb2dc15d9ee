"""Classification and regression metrics (numpy only)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def prf(pred: npt.ArrayLike, target: npt.ArrayLike) -> dict[str, float | int | None]:
    """Precision, recall, F1 and accuracy of boolean ``pred`` against ``target`` (any shape).

    Undefined ratios are ``None`` (JSON ``null``): precision without predicted positives,
    recall without actual positives, F1 = 2TP / (2TP + FP + FN) without either.
    """
    p = np.asarray(pred, dtype=bool).ravel()
    t = np.asarray(target, dtype=bool).ravel()
    tp = int(np.sum(p & t))
    fp = int(np.sum(p & ~t))
    fn = int(np.sum(~p & t))
    tn = int(np.sum(~p & ~t))
    precision = tp / (tp + fp) if tp + fp else None
    recall = tp / (tp + fn) if tp + fn else None
    f1 = 2 * tp / (2 * tp + fp + fn) if 2 * tp + fp + fn else None
    n = max(tp + fp + fn + tn, 1)
    return {
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "accuracy": float((tp + tn) / n),
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
        "positives": tp + fn,
        "n": tp + fp + fn + tn,
    }


def horizon_metrics(
    prob: npt.NDArray[np.floating], target: npt.NDArray[np.bool_], threshold: float = 0.5
) -> dict[str, object]:
    """Per-step and "slip anywhere in the horizon" P/R/F1 of [N, h] probabilities."""
    pred = np.asarray(prob) >= threshold
    tgt = np.asarray(target, dtype=bool)
    return {
        "all_steps": prf(pred, tgt),
        "anywhere": prf(pred.any(axis=1), tgt.any(axis=1)),
        "per_step": [prf(pred[:, k], tgt[:, k]) for k in range(tgt.shape[1])],
    }
