"""Evaluation of the exported models (onnxruntime, no torch) per object.

For every object (test objects: all their trials; training objects: the held-out validation
trials of the run's ``split.json`` when given, else all their trials) over sliding windows:

* ACTP mean absolute error per predicted step (sensor units), beside the error of the
  trivial "last context frame persists" prediction for scale;
* classifier precision / recall / F1 for "slip at step k of the horizon" and for "slip
  anywhere in the horizon", on ground-truth future frames and on ACTP-predicted frames;
* detection on current frames (what a reactive controller sees: the classifier over the last
  10 observed frames, read at the newest one);
* lead time of the proactive alarm ("slip predicted anywhere in the next 10 steps") over the
  reactive one at each slip onset, in control steps (50 ms).
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from slipmpc import InputError
from slipmpc import model_files as mf
from slipmpc.arguments import file_path, positive_int, unit_interval
from slipmpc.arguments import path as arg_path
from slipmpc.contract import CONTEXT
from slipmpc.model_files import load_session, run_batched
from slipmpc.result_files import check_distinct, check_output, write_json, write_text

from .metrics import horizon_metrics, prf
from .windows import Trial, Windows, is_test_object, make_windows, slip_onsets

DT = 0.05
"""Control period (s)."""


def _reactive_alarm(clf: Any, trial: Trial, threshold: float, context: int) -> np.ndarray:
    """[T] bool: classifier over frames t-c+1..t says slip at t (False for t < c-1)."""
    t_len = len(trial)
    alarm = np.zeros(t_len, dtype=bool)
    if t_len < context:
        return alarm
    idx = np.arange(t_len - context + 1)[:, None] + np.arange(context)[None, :]
    prob = run_batched(clf, {"tactile": trial.tactile[idx]})[0]
    alarm[context - 1 :] = prob[:, -1] >= threshold
    return alarm


class LeadEvent(TypedDict):
    """One slip onset of :func:`lead_times` and the first alarms near it (None: no alarm)."""

    onset: int
    proactive: int | None
    reactive: int | None


def lead_times(
    proactive: np.ndarray, reactive: np.ndarray, slip: np.ndarray, search: int = 10
) -> list[LeadEvent]:
    """Per slip onset: first proactive and reactive alarm steps within ``onset ± search``.

    Args:
        proactive: [T] bool, alarm raised at step t for the coming horizon.
        reactive: [T] bool, alarm from current frames at step t.
        slip: [T] bool labels.
        search: half-width of the search window around each onset (steps).
    """
    out: list[LeadEvent] = []
    for on in slip_onsets(slip):
        lo, hi = max(0, on - search), min(len(slip), on + search + 1)
        p = np.flatnonzero(proactive[lo:hi])
        r = np.flatnonzero(reactive[lo:hi])
        out.append(
            {
                "onset": int(on),
                "proactive": int(lo + p[0]) if len(p) else None,
                "reactive": int(lo + r[0]) if len(r) else None,
            }
        )
    return out


def _summarise_leads(events: list[LeadEvent]) -> dict[str, Any]:
    leads = np.array(
        [
            e["reactive"] - e["proactive"]
            for e in events
            if e["proactive"] is not None and e["reactive"] is not None
        ],
        dtype=float,
    )
    n = len(events)
    return {
        "onsets": n,
        "proactive_detected": sum(e["proactive"] is not None for e in events),
        "reactive_detected": sum(e["reactive"] is not None for e in events),
        "lead_steps_mean": float(leads.mean()) if len(leads) else None,
        "lead_steps_median": float(np.median(leads)) if len(leads) else None,
        "lead_s_mean": float(leads.mean() * DT) if len(leads) else None,
        "proactive_before_onset": sum(
            e["proactive"] is not None and e["proactive"] < e["onset"] for e in events
        ),
        "reactive_before_onset": sum(
            e["reactive"] is not None and e["reactive"] < e["onset"] for e in events
        ),
    }


ROTATION_BINS_DEG: tuple[float, ...] = (0.0, 2.0, 4.0, 6.0)
"""Bins of the largest |in-hand rotation| in a horizon for the false-alarm breakdown."""


def false_alarm_rotation(
    alarm: np.ndarray, w: Windows, trials: Sequence[Trial]
) -> dict[str, Any] | None:
    """Where the "slip anywhere in the horizon" false alarms fall, by the largest |rotation|
    the object actually reached in that horizon (all below the 6° label by definition).

    Many false alarms at 4–6° mean the classifier sees real rotation and the label's hard 6°
    cut, not the tactile signal, limits precision. None when trials carry no rotation.

    Args:
        alarm: [N] bool, slip predicted anywhere in window i's horizon.
        w: the windows the alarms belong to.
        trials: the trials ``w`` was cut from.
    """
    if any(t.rotation_deg is None for t in trials):
        return None
    # All trials' rotations end to end; a window's horizon steps index into it by offset.
    rot = np.abs(np.concatenate([np.asarray(t.rotation_deg) for t in trials]))
    offset = np.cumsum([0] + [len(t) for t in trials[:-1]])[w.trial_index]
    steps = (offset + w.start + CONTEXT)[:, None] + np.arange(w.slip_target.shape[1])[None, :]
    max_rot = rot[steps].max(axis=1)
    negatives = ~w.slip_target.any(axis=1)
    edges = (*ROTATION_BINS_DEG, np.inf)
    bins = {}
    for lo, hi in itertools.pairwise(edges):
        sel = (max_rot >= lo) & (max_rot < hi) & negatives
        label = f"{lo:g}-{hi:g}" if np.isfinite(hi) else f">={lo:g}"
        bins[label] = {"negatives": int(sel.sum()), "false_alarms": int((alarm & sel).sum())}
    return {"false_alarms": int((alarm & negatives).sum()), "by_max_rotation_deg": bins}


def evaluate_group(
    actp: Any, clf: Any, trials: Sequence[Trial], threshold: float = 0.5
) -> dict[str, Any]:
    """All metrics of the module docstring for one group of trials."""
    w: Windows = make_windows(trials)
    if len(w) == 0:
        raise InputError("no windows: trials shorter than 20 steps")
    pred = run_batched(
        actp,
        {
            "tactile_context": w.tactile_context,
            "robot_context": w.robot_context,
            "actions": w.actions,
        },
    )[0]
    err = np.abs(pred - w.tactile_target)
    persist = np.abs(w.tactile_context[:, -1:] - w.tactile_target)
    p_gt = run_batched(clf, {"tactile": w.tactile_target})[0]
    p_pred = run_batched(clf, {"tactile": pred})[0]
    p_cur = run_batched(clf, {"tactile": w.tactile_context})[0][:, -1]
    events: list[LeadEvent] = []
    for i, tr in enumerate(trials):
        sel = w.trial_index == i
        proactive = np.zeros(len(tr), dtype=bool)
        proactive[w.start[sel] + CONTEXT - 1] = (p_pred[sel] >= threshold).any(axis=1)
        events += lead_times(proactive, _reactive_alarm(clf, tr, threshold, CONTEXT), tr.slip)
    return {
        "trials": len(trials),
        "windows": len(w),
        "slip_fraction_steps": float(w.slip_target.mean()),
        "slip_fraction_windows_anywhere": float(w.slip_target.any(axis=1).mean()),
        "actp_mae": float(err.mean()),
        "actp_mae_per_step": err.mean(axis=(0, 2)).tolist(),
        "persistence_mae": float(persist.mean()),
        "persistence_mae_per_step": persist.mean(axis=(0, 2)).tolist(),
        "classifier_gt": horizon_metrics(p_gt, w.slip_target, threshold),
        "classifier_pred": horizon_metrics(p_pred, w.slip_target, threshold),
        "classifier_current": prf(p_cur >= threshold, w.slip_context[:, -1]),
        "lead_time": _summarise_leads(events),
        "false_alarms_pred": false_alarm_rotation(
            np.asarray((p_pred >= threshold).any(axis=1)), w, trials
        ),
    }


SPLIT_KEYS = ("train", "val", "test")
"""The lists of trial ids in a training run's ``split.json``."""


def read_split(path: str | Path) -> dict[str, list[str]]:
    """A training run's ``split.json``: an object with ``train``, ``val`` and ``test`` lists of
    trial ids.

    Raises:
        InputError: the file cannot be read, is not JSON, or is not of that form.
    """
    form = (
        "a training run's split.json, an object "
        '{"train": [...], "val": [...], "test": [...]} of trial ids'
    )
    try:
        split = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(
            f"--split {str(path)!r}: cannot read it ({exc}); expected {form}"
        ) from None
    bad = (
        "not a JSON object"
        if not isinstance(split, dict)
        else next(
            (
                f"{k!r} is missing or not a list of strings"
                for k in SPLIT_KEYS
                if not (
                    isinstance(split.get(k), list) and all(isinstance(t, str) for t in split[k])
                )
            ),
            None,
        )
    )
    if bad is not None:
        raise InputError(f"--split {str(path)!r}: {bad}; expected {form}")
    return {k: list(split[k]) for k in SPLIT_KEYS}


def evaluate_models(
    actp_path: str | Path,
    classifier_path: str | Path,
    trials: Sequence[Trial],
    split: dict[str, list[str]] | None = None,
    threshold: float = 0.5,
    threads: int = 1,
) -> dict[str, Any]:
    """Evaluate the ONNX models on ``trials`` per object and pooled per set.

    Args:
        actp_path / classifier_path: ``actp.onnx`` and ``slip_classifier.onnx`` files.
        trials: trials of test and/or training objects.
        split: the run's ``split.json`` (train/val/test trial ids); training-object trials
            listed under ``train`` are left out (seen in training).
        threshold: slip probability threshold.
        threads: onnxruntime intra-op threads.
    """
    actp = load_session(actp_path, "actp", threads)
    clf = load_session(classifier_path, "slip_classifier", threads)
    seen = set(split["train"]) if split else set()
    if split is not None:
        known = set(split["train"]) | set(split["val"]) | set(split["test"])
        if not known & {t.trial_id for t in trials}:
            raise InputError(
                "none of the trial ids in the split file occur in the data; pass the data "
                "set the run was trained on (ids look like 'train600/trial_00000')"
            )
    groups: dict[str, list[Trial]] = {}
    for t in trials:
        if t.trial_id not in seen:
            groups.setdefault(t.object_name, []).append(t)
    if not groups:
        raise InputError("no trials left to evaluate (all were used for training)")
    res: dict[str, Any] = {
        "actp_file": str(actp_path),
        "classifier_file": str(classifier_path),
        "actp_metadata": mf.metadata(actp),
        "threshold": threshold,
        "objects": {},
        "pooled": {},
    }
    res["skipped_objects"] = {}
    for name in sorted(groups, key=lambda n: (not is_test_object(n), n)):
        if not make_windows(groups[name]).tactile_context.shape[0]:
            res["skipped_objects"][name] = "no trial of >= 20 steps"
            continue
        r = evaluate_group(actp, clf, groups[name], threshold)
        r["set"] = "test" if is_test_object(name) else ("train-val" if split else "train")
        res["objects"][name] = r
    for set_name in ("test", "train-val", "train"):
        pool = [
            t
            for n, g in groups.items()
            if n in res["objects"] and res["objects"][n]["set"] == set_name
            for t in g
        ]
        if pool:
            res["pooled"][set_name] = {
                **evaluate_group(actp, clf, pool, threshold),
                "set": set_name,
            }
    return res


def _num(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def _f(m: dict[str, Any]) -> str:
    return " / ".join(_num(m[k]) for k in ("precision", "recall", "f1"))


def markdown_table(res: dict[str, Any]) -> str:
    """Markdown summary of :func:`evaluate_models` output."""
    lines = [
        "| object | set | trials | windows | slip steps | ACTP MAE (step 1 / 10) | persist. MAE "
        "| GT frames: anywhere P / R / F1 | ACTP frames: anywhere P / R / F1 "
        "| ACTP frames: per-step P / R / F1 | current frames P / R / F1 | lead (steps) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [(n, r) for n, r in res["objects"].items()]
    rows += [(f"**all {k}**", r) for k, r in res["pooled"].items()]
    for name, r in rows:
        mae = r["actp_mae_per_step"]
        lt = r["lead_time"]
        lead = "-" if lt["lead_steps_mean"] is None else f"{lt['lead_steps_mean']:.1f}"
        lines.append(
            f"| {name} | {r['set']} | {r['trials']} | {r['windows']} "
            f"| {100 * r['slip_fraction_steps']:.1f}% "
            f"| {r['actp_mae']:.4f} ({mae[0]:.4f} / {mae[-1]:.4f}) | {r['persistence_mae']:.4f} "
            f"| {_f(r['classifier_gt']['anywhere'])} | {_f(r['classifier_pred']['anywhere'])} "
            f"| {_f(r['classifier_pred']['all_steps'])} | {_f(r['classifier_current'])} "
            f"| {lead} ({lt['proactive_detected']}/{lt['reactive_detected']}/{lt['onsets']}) |"
        )
    lines.append("")
    lines.append(
        "MAE in sensor units (N), mean over the 48 channels. Lead: mean (reactive - proactive) "
        "first-alarm step around each slip onset (positive = the prediction warns earlier); in "
        "brackets onsets detected proactively / reactively / total."
    )
    for k, r in res["pooled"].items():
        lines.append("")
        lines.append(f"Per-step F1 ({k}, slip at step k of the horizon, k = 1..10):")
        lines.append("")
        lines.append("| frames | " + " | ".join(str(i + 1) for i in range(10)) + " |")
        lines.append("|---|" + "---|" * 10)
        for src in ("gt", "pred"):
            f1 = [m["f1"] for m in r[f"classifier_{src}"]["per_step"]]
            lines.append(f"| {src} | " + " | ".join(_num(v) for v in f1) + " |")
        fa = r.get("false_alarms_pred")
        if fa:
            lines.append("")
            lines.append(
                f"False alarms ({k}, ACTP frames, anywhere) by the largest |rotation| the "
                "object reached in that horizon:"
            )
            lines.append("")
            lines.append("| max rotation (°) | windows without slip | false alarms | rate |")
            lines.append("|---|---|---|---|")
            for label, b in fa["by_max_rotation_deg"].items():
                rate = b["false_alarms"] / b["negatives"] if b["negatives"] else None
                lines.append(f"| {label} | {b['negatives']} | {b['false_alarms']} | {_num(rate)} |")
    return "\n".join(lines) + "\n"


def evaluate_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc evaluate-models``: metrics JSON + markdown table of exported models."""
    from .data import load_trials

    p = argparse.ArgumentParser(
        prog="slipmpc evaluate-models",
        description="Evaluate exported ACTP + slip classifier ONNX models per object.",
    )
    p.add_argument("--data", type=arg_path, nargs="+", required=True, help="HDF5 file(s)")
    p.add_argument("--onnx-dir", type=arg_path, default=Path("onnx"), help="model directory [onnx]")
    p.add_argument("--variant", choices=mf.VARIANTS, default=mf.DEFAULT_VARIANT)
    p.add_argument("--actp", type=arg_path, help="ACTP file (default: the variant's in ONNX_DIR)")
    p.add_argument("--classifier", type=arg_path, help="classifier file (default ...)")
    p.add_argument("--split", type=arg_path, help="split.json of the training run")
    p.add_argument(
        "--threshold",
        type=unit_interval,
        nargs="+",
        default=None,
        help="slip probability threshold(s) [0.5 and the model's calibrated recall-0.9 one]",
    )
    p.add_argument("--threads", type=positive_int, default=1)
    p.add_argument("--out", type=file_path, default=None, help="JSON output [stdout summary only]")
    p.add_argument("--markdown", type=file_path, default=None, help="markdown table output")
    a = p.parse_args(argv)
    actp = a.actp or a.onnx_dir / mf.file_name("actp", a.variant)
    clf = a.classifier or a.onnx_dir / mf.file_name("slip_classifier", a.variant)
    outputs = [
        (flag, path) for flag, path in (("--out", a.out), ("--markdown", a.markdown)) if path
    ]
    inputs = [("--data", d) for d in a.data] + [("--actp", actp), ("--classifier", clf)]
    check_distinct(outputs, inputs + ([("--split", a.split)] if a.split else []))
    for flag, path in outputs:
        check_output(path, flag)
    # The classifier learnt on this ACTP's predictions: a pair of two exports means nothing.
    mf.ensure_one_export({Path(actp): "actp", Path(clf): "slip_classifier"})
    split = read_split(a.split) if a.split else None
    thresholds = a.threshold
    if thresholds is None:
        thresholds = [mf.DEFAULT_SLIP_THRESHOLD]
        cal = mf.slip_threshold(mf.metadata(load_session(clf, "slip_classifier")), clf)
        if cal is not None and cal != mf.DEFAULT_SLIP_THRESHOLD:
            thresholds.append(cal)
    trials = load_trials(a.data)
    results = {}
    md = ""
    for th in thresholds:
        res = evaluate_models(actp, clf, trials, split, th, a.threads)
        res["data_files"] = [str(d) for d in a.data]
        results[f"{th:g}"] = res
        md += f"### Slip threshold {th:g}\n\n" + markdown_table(res) + "\n"
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(a.out, {"thresholds": results})
    if a.markdown:
        a.markdown.parent.mkdir(parents=True, exist_ok=True)
        write_text(a.markdown, md)
    print(md)
    return 0
