"""An ensemble of slip classifiers on ACTP-predicted frames and planned actions (uncertainty).

Each of the ``K`` members (default 5) reads, at every horizon step ``k``, the 32 shear values
of the frame ACTP predicts for that step and the planned action that leads to it
(``actions[k]``, see :mod:`.windows`), standardised inside the model::

    x_k    = cat((shear(f_k) - feature_mean) / feature_std,                     [B, T, 32 + 6]
                 (a_k - action_mean) / action_std)
    o_k    = LSTM(38 → hidden)(x_k)                                              [B, T, hidden]
    logit  = Linear(40 → 1)(Dropout(ReLU(Linear(hidden → 40)(Dropout(o_k)))))    [B, T]

(the head of :class:`.classifier.SlipClassifier`). :class:`SlipEnsemble` returns the members'
probabilities ``slip_members`` [B, K, T]; a controller constrains the per-step bound

    bound = mean_K(p) + κ · std_K(p)          (population std, ddof 0; κ = 1 by default)

which :func:`slipmpc.model_files.ensemble_bound` computes from ``slip_members``.

Training (:func:`train_ensemble`, ``slipmpc train-ensemble --run RUN --data train.h5``): the
frames the run's ACTP predicts for the training and validation windows of the run's
``split.json`` (as the classifier is trained), normalisation statistics fitted on the
training windows (shared by the members), then each member on a bootstrap resample of the
training *trials* (not windows) with its own seed and initialisation, class-weighted BCE on
logits (3:1), Adam, early stopping on the validation loss. The operating threshold of the
bound is calibrated on the validation windows like the classifier's (largest threshold whose
"slip anywhere in the horizon" recall reaches 0.9).

Files in the run directory: ``ensemble.pt`` (weights, normalisation, thresholds, the id of
the ACTP whose predictions it was trained on), ``ensemble_metrics.json``,
``ensemble_state/member{k}_state.pt`` (resume state, see :func:`.train._fit`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn
from tqdm.auto import tqdm

from slipmpc import InputError, ModelFileError, ShapeError
from slipmpc import model_files as mf
from slipmpc.arguments import path as arg_path
from slipmpc.contract import TACTILE_DIM, TWIST_DIM
from slipmpc.model_files import (
    ENSEMBLE_KAPPA_KEY,
    ENSEMBLE_MEMBERS_KEY,
    ENSEMBLE_THRESHOLDS_KEY,
    THRESHOLD_KEY,
    ensemble_bound,
)
from slipmpc.result_files import write_json

from .actp import ACTP, ACTPRollout
from .classifier import SLIP_POS_WEIGHT, slip_loss
from .metrics import prf
from .normalisation import MIN_FEATURE_STD, MIN_TWIST_STD, as_f32, default_shear_indices
from .train import (
    MAX_BATCH,
    MAX_EPOCHS,
    MAX_HIDDEN,
    MAX_SEED,
    MAX_THREADS,
    check_settings,
    refuse_finished_run,
)
from .windows import Trial, make_windows

ENSEMBLE_FILE = "ensemble.pt"
"""The trained ensemble in a run directory."""
ENSEMBLE_METRICS_FILE = "ensemble_metrics.json"
"""Its training metrics (per member: validation loss, epochs, wall time; thresholds)."""
ENSEMBLE_STATE_DIR = "ensemble_state"
"""Per-member resume state (``member{k}_state.pt``) in the run directory."""
ENSEMBLE_RUN_FILES = (ENSEMBLE_FILE, ENSEMBLE_METRICS_FILE)
"""What a finished ensemble leaves in its run (retraining without ``resume`` is refused)."""
DEFAULT_KAPPA = 1.0
"""κ of the bound ``mean + κ · std`` whose threshold the graphs carry."""
KAPPA_GRID: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 3.0)
"""κ values whose recall-0.9 thresholds the metrics record (0 = the mean alone)."""
MEAN_THRESHOLD_KEY = "slip_threshold_recall90_mean"
"""Metadata key: the recall-0.9 threshold of the members' mean probability (κ = 0)."""
ENSEMBLE_ID_KEY = "slipmpc_ensemble_id"
"""Metadata key: a hash of the ensemble's weights (the int8 graph is checked against it)."""
ACTP_ID_KEY = "actp_id"
"""ensemble.pt meta: hash of the weights of the ACTP whose predictions it was trained on."""
FORMAT = "slipmpc-ensemble"
VERSION = 1


@dataclass
class EnsembleConfig:
    """Sizes of :class:`SlipEnsemble`."""

    members: int = 5
    hidden: int = 64
    fc_hidden: int = 40
    dropout: float = 0.5
    tactile_dim: int = TACTILE_DIM
    twist_dim: int = TWIST_DIM
    feature_index: list[int] = field(default_factory=default_shear_indices)
    """Tactile channels each member reads (default: the 32 shear values)."""

    def __post_init__(self) -> None:
        for k in ("members", "hidden", "fc_hidden"):
            if int(getattr(self, k)) < 1:
                raise InputError(f"ensemble {k} must be >= 1, got {getattr(self, k)}")
        if not 0.0 <= self.dropout < 1.0:
            raise InputError(f"ensemble dropout must be in [0, 1), got {self.dropout}")
        idx = list(self.feature_index)
        if not idx or min(idx) < 0 or max(idx) >= self.tactile_dim:
            raise InputError(
                f"feature_index must be non-empty indices into [0, {self.tactile_dim}), got {idx}"
            )

    @property
    def input_dim(self) -> int:
        """Per-step member input: the feature channels and the action."""
        return len(self.feature_index) + self.twist_dim

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class SlipMember(nn.Module):
    """One member: LSTM + the classifier's head on standardised features (no normalisation:
    :class:`SlipEnsemble` standardises once for all members)."""

    def __init__(self, config: EnsembleConfig) -> None:
        super().__init__()
        self.hidden = config.hidden
        self.lstm = nn.LSTM(config.input_dim, config.hidden, batch_first=True)
        self.drop1 = nn.Dropout(config.dropout)
        self.fc1 = nn.Linear(config.hidden, config.fc_hidden)
        self.drop2 = nn.Dropout(config.dropout)
        self.fc2 = nn.Linear(config.fc_hidden, 1)

    def head(self, out: Tensor) -> Tensor:
        """[..., hidden] LSTM outputs → [...] logits."""
        y = self.drop2(torch.relu(self.fc1(self.drop1(out))))
        logits: Tensor = self.fc2(y)
        return logits.squeeze(-1)

    def forward(self, x: Tensor) -> Tensor:
        """[B, T, input_dim] standardised features → [B, T] slip logits."""
        h0 = x.new_zeros(1, x.shape[0], self.hidden)
        out, _ = self.lstm(x, (h0, h0))
        return self.head(out)


@dataclass
class EnsembleNormalisation:
    """Member input statistics, fitted on the training windows (JSON-serialisable).

    Attributes:
        feature_mean / feature_std: [F] of the predicted frames' feature channels (sensor
            units).
        action_mean / action_std: [6] of the planned actions (m/s, rad/s).
    """

    feature_mean: list[float]
    feature_std: list[float]
    action_mean: list[float]
    action_std: list[float]


def fit_member_normalisation(
    frames: npt.NDArray[np.float32],
    actions: npt.NDArray[np.float32],
    feature_index: Sequence[int] | None = None,
) -> EnsembleNormalisation:
    """Per-channel mean and std of [N, T, 48] (predicted) frames' feature channels and of
    [N, T, 6] actions over all windows and steps (std floored as :mod:`.normalisation`)."""
    if frames.ndim != 3 or actions.ndim != 3 or len(frames) == 0:
        raise InputError(
            f"need [N, T, 48] frames and [N, T, 6] actions with N > 0, got "
            f"{list(frames.shape)} and {list(actions.shape)}"
        )
    idx = list(feature_index) if feature_index is not None else default_shear_indices()
    f = frames[..., idx].reshape(-1, len(idx)).astype(np.float64)
    a = actions.reshape(-1, actions.shape[-1]).astype(np.float64)
    return EnsembleNormalisation(
        feature_mean=f.mean(axis=0).tolist(),
        feature_std=np.maximum(f.std(axis=0), MIN_FEATURE_STD).tolist(),
        action_mean=a.mean(axis=0).tolist(),
        action_std=np.maximum(a.std(axis=0), MIN_TWIST_STD).tolist(),
    )


class SlipEnsemble(nn.Module):
    """K slip classifiers on (predicted frame, planned action) per step; see the module
    docstring. Raw units in (sensor units, m/s and rad/s), probabilities out."""

    # Buffers registered in __init__ (nn.Module.__getattr__ is typed Tensor | Module).
    feature_index: Tensor
    feature_mean: Tensor
    feature_std: Tensor
    action_mean: Tensor
    action_std: Tensor

    def __init__(self, config: EnsembleConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or EnsembleConfig()
        n_feat = len(cfg.feature_index)
        self.register_buffer("feature_index", torch.tensor(cfg.feature_index, dtype=torch.long))
        self.register_buffer("feature_mean", torch.zeros(n_feat))
        self.register_buffer("feature_std", torch.ones(n_feat))
        self.register_buffer("action_mean", torch.zeros(cfg.twist_dim))
        self.register_buffer("action_std", torch.ones(cfg.twist_dim))
        self.members = nn.ModuleList(SlipMember(cfg) for _ in range(cfg.members))

    def set_normalisation(self, norm: EnsembleNormalisation) -> None:
        """Copy fitted statistics into the buffers."""
        for name in ("feature_mean", "feature_std", "action_mean", "action_std"):
            value = torch.from_numpy(as_f32(getattr(norm, name)))
            buf = getattr(self, name)
            if value.shape != buf.shape:
                raise ShapeError(
                    f"{name} must have shape {list(buf.shape)}, got {list(value.shape)}"
                )
            buf.copy_(value)

    def member(self, k: int) -> SlipMember:
        m = self.members[k]
        assert isinstance(m, SlipMember)
        return m

    def features(self, tactile: Tensor, actions: Tensor) -> Tensor:
        """[B, T, 48] raw frames + [B, T, 6] raw actions → [B, T, F + 6] standardised."""
        cfg = self.config
        if tactile.dim() != 3 or int(tactile.shape[2]) != cfg.tactile_dim:
            raise ShapeError(
                f"tactile must have shape [B, T, {cfg.tactile_dim}], got {list(tactile.shape)}"
            )
        if actions.dim() != 3 or tuple(actions.shape) != (
            *tactile.shape[:2],
            cfg.twist_dim,
        ):
            raise ShapeError(
                f"actions must have shape [{tactile.shape[0]}, {tactile.shape[1]}, "
                f"{cfg.twist_dim}] (the frames' batch and steps), got {list(actions.shape)}"
            )
        f = (tactile.index_select(2, self.feature_index) - self.feature_mean) / self.feature_std
        a = (actions - self.action_mean) / self.action_std
        return torch.cat([f, a], dim=-1)

    def logits(self, tactile: Tensor, actions: Tensor) -> Tensor:
        """[B, T, 48] raw frames + [B, T, 6] raw actions → [B, K, T] member logits."""
        x = self.features(tactile, actions)
        return torch.stack([m(x) for m in self.members], dim=1)

    def forward(self, tactile: Tensor, actions: Tensor) -> Tensor:
        """[B, T, 48] raw frames + [B, T, 6] raw actions → ``slip_members`` [B, K, T], each
        member's slip probability in (0, 1)."""
        return torch.sigmoid(self.logits(tactile, actions))


class RolloutSlipEnsemble(nn.Module):
    """Export wrapper with the ``actp_rollout_slip_ensemble`` contract: the six state tensors
    (batch 1 or N) + ``actions`` [N, h, 6] → ``tactile_pred`` [N, h, 48], ``slip_members``
    [N, K, h]."""

    def __init__(self, actp: ACTP, ensemble: SlipEnsemble) -> None:
        super().__init__()
        self.rollout = ACTPRollout(actp)
        self.ensemble = ensemble

    def forward(self, *args: Tensor) -> tuple[Tensor, Tensor]:
        pred = self.rollout(*args)
        return pred, self.ensemble(pred, args[-1])


class ACTPSlipEnsemble(nn.Module):
    """Export wrapper with the ``actp_ensemble`` contract: ``tactile_context`` [B, c, 48],
    ``robot_context`` [B, c, 6], ``actions`` [B, h, 6] → ``tactile_pred`` [B, h, 48],
    ``slip_members`` [B, K, h]."""

    def __init__(self, actp: ACTP, ensemble: SlipEnsemble) -> None:
        super().__init__()
        self.actp = actp
        self.ensemble = ensemble

    def forward(
        self, tactile_context: Tensor, robot_context: Tensor, actions: Tensor
    ) -> tuple[Tensor, Tensor]:
        pred = self.actp(tactile_context, robot_context, actions)
        return pred, self.ensemble(pred, actions)


def weights_id(*modules: nn.Module) -> str:
    """A hash of the modules' weights and buffers (16 hex digits)."""
    h = hashlib.sha256()
    for module in modules:
        for name, t in sorted(module.state_dict().items()):
            h.update(name.encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


@torch.no_grad()
def predict_members(
    ensemble: SlipEnsemble,
    frames: npt.NDArray[np.float32],
    actions: npt.NDArray[np.float32],
    batch: int = 2048,
) -> npt.NDArray[np.float32]:
    """[N, K, T] member probabilities of [N, T, 48] raw frames and [N, T, 6] raw actions
    (eval mode, batches of ``batch``)."""
    ensemble.eval()
    if len(frames) == 0:
        return np.zeros((0, ensemble.config.members, frames.shape[1]), dtype=np.float32)
    out = [
        ensemble(torch.from_numpy(frames[i : i + batch]), torch.from_numpy(actions[i : i + batch]))
        .numpy()
        .astype(np.float32)
        for i in range(0, len(frames), batch)
    ]
    return np.concatenate(out)


def bootstrap_index(
    trial_index: npt.NDArray[np.int64], n_trials: int, seed: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Window indices of a bootstrap resample of the trials.

    ``n_trials`` trials are drawn with replacement (seeded by ``seed``); a trial drawn ``m``
    times contributes all its windows ``m`` times.

    Args:
        trial_index: [N] trial of each window (:attr:`.Windows.trial_index`).
        n_trials: number of trials the windows were cut from.
        seed: resample seed.

    Returns:
        ``(window_index [M], counts [n_trials])``: the resample's windows and how often each
        trial was drawn.
    """
    if n_trials < 1:
        raise InputError("cannot resample zero trials")
    rng = np.random.default_rng(seed)
    counts = np.bincount(rng.integers(0, n_trials, n_trials), minlength=n_trials)
    index = np.repeat(np.arange(len(trial_index), dtype=np.int64), counts[trial_index])
    return index, counts.astype(np.int64)


# -- calibration ---------------------------------------------------------------------------


def calibrate(
    members: npt.NDArray[np.float32],
    target: npt.NDArray[np.bool_],
    kappas: Sequence[float] = KAPPA_GRID,
) -> dict[str, dict[str, float | None]]:
    """Recall-0.9 operating threshold (:func:`.train.recall_threshold`) of the bound
    ``mean + κ · std`` for each κ, on [N, K, T] member probabilities and [N, T] labels.

    Returns:
        ``{f"{κ:g}": {"threshold", "precision", "recall", "f1"}}``.
    """
    from .train import RECALL_TARGET, recall_threshold

    return {
        f"{k:g}": recall_threshold(ensemble_bound(members, k), target, RECALL_TARGET)
        for k in kappas
    }


def anywhere_prf(
    score: npt.NDArray[np.floating[Any]], target: npt.NDArray[np.bool_], threshold: float
) -> dict[str, float | int | None]:
    """P/R/F1 of "slip anywhere in the horizon": [N, T] scores ≥ threshold vs [N, T] labels."""
    return prf((np.asarray(score) >= threshold).any(axis=1), np.asarray(target).any(axis=1))


# -- checkpoints ---------------------------------------------------------------------------


def save_ensemble(path: str | Path, ensemble: SlipEnsemble, meta: dict[str, Any]) -> None:
    """Write the ensemble (weights, normalisation, config, meta) to ``path`` atomically."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "kind": "slip_ensemble",
        "config": ensemble.config.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in ensemble.state_dict().items()},
        "meta": dict(meta),
    }
    tmp = p.with_name(p.name + ".partial")
    torch.save(payload, tmp)
    tmp.replace(p)


def load_ensemble(path: str | Path) -> tuple[SlipEnsemble, dict[str, Any]]:
    """The ensemble saved by :func:`save_ensemble` (eval mode) and its meta.

    Raises:
        ModelFileError: missing or unreadable file, not an ensemble, or weights that do not
            fit its config.
    """
    p = Path(path)
    if not p.is_file():
        raise ModelFileError(
            f"ensemble checkpoint {str(p)!r} does not exist; write it with `slipmpc "
            "train-ensemble --run RUN --data DATA.h5`"
        )
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:
        raise ModelFileError(
            f"ensemble checkpoint {str(p)!r} is not a readable torch checkpoint "
            f"({type(e).__name__}: {e})"
        ) from e
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ModelFileError(
            f"ensemble checkpoint {str(p)!r} is not a slipmpc ensemble (expected a dict with "
            f"format={FORMAT!r})"
        )
    try:
        ens = SlipEnsemble(EnsembleConfig(**payload["config"]))
        ens.load_state_dict(payload["state_dict"])
    except Exception as e:
        raise ModelFileError(
            f"ensemble checkpoint {str(p)!r} does not fit its declared architecture "
            f"({type(e).__name__}: {e})"
        ) from e
    return ens.eval(), dict(payload.get("meta", {}))


def graph_metadata(ensemble: SlipEnsemble, meta: dict[str, Any]) -> dict[str, str]:
    """The ensemble's ``metadata_props`` (to add to :func:`.export.model_metadata`'s):
    member count, κ, the bound's calibrated threshold at κ (``slip_threshold_recall90``), the
    mean's, the ensemble's sizes and weights id.

    Raises:
        InputError: ``meta`` (from ``ensemble.pt``) holds no calibrated threshold.
    """
    if THRESHOLD_KEY not in meta:
        raise InputError(
            f"the ensemble's meta has no {THRESHOLD_KEY!r} (not calibrated): train it with "
            "`slipmpc train-ensemble`"
        )
    cfg = ensemble.config
    out = {
        ENSEMBLE_MEMBERS_KEY: str(cfg.members),
        ENSEMBLE_KAPPA_KEY: f"{float(meta.get('kappa', DEFAULT_KAPPA))!r}",
        THRESHOLD_KEY: str(meta[THRESHOLD_KEY]),
        "ensemble_bound": "mean + kappa * std over the members of slip_members [N, K, T], per "
        "step; std is the population std (ddof 0)",
        "ensemble_hidden": str(cfg.hidden),
        "ensemble_fc_hidden": str(cfg.fc_hidden),
        "ensemble_feature_index": json.dumps(list(cfg.feature_index)),
        ENSEMBLE_ID_KEY: weights_id(ensemble),
    }
    for key in (MEAN_THRESHOLD_KEY, ENSEMBLE_THRESHOLDS_KEY, ACTP_ID_KEY):
        if key in meta:
            out[key if key != ACTP_ID_KEY else "ensemble_actp_id"] = str(meta[key])
    return out


# -- training ------------------------------------------------------------------------------


#: Most ensemble members training takes (the shipped ensemble has five).
MAX_MEMBERS = 64


@dataclass
class EnsembleTrainConfig:
    """Hyper-parameters of :func:`train_ensemble`."""

    members: int = 5
    hidden: int = 64
    fc_hidden: int = 40
    dropout: float = 0.5
    epochs: int = 30
    patience: int = 5
    """Stop a member after this many epochs without a lower validation loss."""
    batch_size: int = 128
    lr: float = 1e-3
    pos_weight: float = SLIP_POS_WEIGHT
    seed: int = 0
    threads: int = 1
    stride: int = 1
    """Step between training window starts (validation always uses 1)."""
    kappa: float = DEFAULT_KAPPA

    def __post_init__(self) -> None:
        check_settings(
            self,
            integers=(
                ("members", 1, MAX_MEMBERS),
                ("hidden", 1, MAX_HIDDEN),
                ("fc_hidden", 1, MAX_HIDDEN),
                ("epochs", 1, MAX_EPOCHS),
                ("patience", 1, MAX_EPOCHS),
                ("batch_size", 1, MAX_BATCH),
                ("threads", 1, MAX_THREADS),
                ("stride", 1, MAX_EPOCHS),
                ("seed", 0, MAX_SEED // 1000),  # member k trains with seed * 1000 + k
            ),
            positive=("lr", "pos_weight"),
        )
        if not (isinstance(self.dropout, int | float) and 0.0 <= self.dropout < 1.0):
            raise InputError(f"dropout must be in [0, 1), got {self.dropout!r}")
        if not (isinstance(self.kappa, int | float) and 0.0 <= self.kappa < math.inf):
            raise InputError(f"kappa must be a finite number >= 0, got {self.kappa!r}")

    def member_seed(self, k: int) -> int:
        """Seed of member ``k`` (its bootstrap, initialisation and batch order)."""
        return self.seed * 1000 + k

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _split_from_ids(trials: Sequence[Trial], ids: dict[str, list[str]]) -> tuple[list[Trial], ...]:
    by_id = {t.trial_id: t for t in trials}
    parts = []
    for part in ("train", "val"):
        missing = [i for i in ids.get(part, []) if i not in by_id]
        if missing:
            raise InputError(
                f"{len(missing)} {part} trial(s) of the run's split.json are not in the data "
                f"(first: {missing[0]!r}); pass the data set the run was trained on"
            )
        parts.append([by_id[i] for i in ids.get(part, [])])
    if not parts[0] or not parts[1]:
        raise InputError("the run's split.json lists no training or no validation trials")
    return tuple(parts)


def train_ensemble(
    actp: ACTP,
    train_trials: Sequence[Trial],
    val_trials: Sequence[Trial],
    out_dir: str | Path,
    cfg: EnsembleTrainConfig | None = None,
    resume: bool = False,
    meta: dict[str, Any] | None = None,
) -> tuple[SlipEnsemble, dict[str, Any]]:
    """Train the ensemble on ``actp``'s predicted frames; write ``ensemble.pt`` and
    ``ensemble_metrics.json`` into ``out_dir``.

    Args:
        actp: the trained forward model (its predictions are the members' input).
        train_trials / val_trials: the run's training and validation trials.
        out_dir: the run directory.
        cfg: hyper-parameters.
        resume: continue members from ``ensemble_state/`` (finished ones are not retrained).
        meta: extra provenance stored in ``ensemble.pt``'s meta (data hash, ...).

    Returns:
        The ensemble (eval mode) and the metrics written to ``ensemble_metrics.json``.
    """
    from .train import TrainConfig, _fit, predict_frames

    cfg = cfg or EnsembleTrainConfig()
    out = Path(out_dir)
    refuse_finished_run(out, ENSEMBLE_RUN_FILES, resume, "pass resume=True or another out_dir")
    state_dir = out / ENSEMBLE_STATE_DIR
    state_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    wt = make_windows(train_trials, stride=cfg.stride)
    wv = make_windows(val_trials)
    if len(wt) == 0 or len(wv) == 0:
        raise InputError(
            f"too few windows (train {len(wt)}, val {len(wv)}): trials must be >= 20 steps long"
        )
    tqdm.write(f"[ensemble] predicting frames of {len(wt)} train / {len(wv)} val windows")
    pred_t, pred_v = predict_frames(actp, wt), predict_frames(actp, wv)
    t_pred = time.perf_counter() - t0
    ens_cfg = EnsembleConfig(
        members=cfg.members, hidden=cfg.hidden, fc_hidden=cfg.fc_hidden, dropout=cfg.dropout
    )
    torch.manual_seed(cfg.seed)
    ensemble = SlipEnsemble(ens_cfg)
    norm = fit_member_normalisation(pred_t, wt.actions, ens_cfg.feature_index)
    ensemble.set_normalisation(norm)
    with torch.no_grad():
        x_t = ensemble.features(torch.from_numpy(pred_t), torch.from_numpy(wt.actions))
        x_v = ensemble.features(torch.from_numpy(pred_v), torch.from_numpy(wv.actions))
    y_t, y_v = torch.from_numpy(wt.slip_target), torch.from_numpy(wv.slip_target)

    def loss_fn(model: nn.Module, batch: Sequence[Tensor]) -> Tensor:
        return slip_loss(model(batch[0]), batch[1], cfg.pos_weight)

    rows: list[dict[str, Any]] = []
    for k in range(cfg.members):
        seed = cfg.member_seed(k)
        index, counts = bootstrap_index(wt.trial_index, len(train_trials), seed)
        torch.manual_seed(seed)
        fresh = SlipMember(ens_cfg)
        member = ensemble.member(k)
        member.load_state_dict(fresh.state_dict())  # random init of its own seed
        tqdm.write(
            f"[ensemble] member {k + 1}/{cfg.members}: seed {seed}, "
            f"{int((counts > 0).sum())}/{len(counts)} distinct trials, {len(index)} windows"
        )
        idx = torch.from_numpy(index)
        res = _fit(
            f"member{k}",
            member,
            [x_t[idx], y_t[idx]],
            {"val": [x_v, y_v]},
            loss_fn,
            cfg.epochs,
            cfg.lr,
            TrainConfig(
                seed=seed, batch_size=cfg.batch_size, patience=cfg.patience, threads=cfg.threads
            ),
            state_dir,
            resume,
        )
        rows.append(
            {
                "member": k,
                "seed": seed,
                "distinct_trials": int((counts > 0).sum()),
                "windows": len(index),
                "best_val_loss": res["best_val_loss"],
                "best_epoch": res["best_epoch"],
                "epochs_run": res["epochs_run"],
                "stop_reason": res["stop_reason"],
                "wall_time_s": res["wall_time_s"],
                "history": res["history"],
            }
        )
    ensemble.eval()
    probs_v = predict_members(ensemble, pred_v, wv.actions)
    thresholds = calibrate(probs_v, wv.slip_target)
    if f"{cfg.kappa:g}" not in thresholds:
        thresholds.update(calibrate(probs_v, wv.slip_target, [cfg.kappa]))
    operating = thresholds[f"{cfg.kappa:g}"]
    mean_op = thresholds["0"]
    with torch.no_grad():
        logits_v = ensemble.logits(torch.from_numpy(pred_v), torch.from_numpy(wv.actions))
        member_val_loss = [
            float(slip_loss(logits_v[:, k], y_v, cfg.pos_weight)) for k in range(cfg.members)
        ]
    std_v = probs_v.std(axis=1)
    full_meta: dict[str, Any] = {
        **(meta or {}),
        ACTP_ID_KEY: weights_id(actp),
        "kappa": float(cfg.kappa),
        THRESHOLD_KEY: operating["threshold"],
        MEAN_THRESHOLD_KEY: mean_op["threshold"],
        ENSEMBLE_THRESHOLDS_KEY: json.dumps({k: v["threshold"] for k, v in thresholds.items()}),
        "seed": cfg.seed,
    }
    metrics: dict[str, Any] = {
        "config": cfg.to_dict(),
        "ensemble_config": ens_cfg.to_dict(),
        "normalisation": asdict(norm),
        "data": {
            "train_trials": len(train_trials),
            "val_trials": len(val_trials),
            "train_windows": len(wt),
            "val_windows": len(wv),
            "val_slip_fraction_windows_anywhere": float(wv.slip_target.any(axis=1).mean()),
        },
        "members": rows,
        "val": {
            "member_val_loss": member_val_loss,
            "mean_prob_anywhere_at_threshold": anywhere_prf(
                probs_v.mean(axis=1), wv.slip_target, float(mean_op["threshold"] or 0.01)
            ),
            "bound_anywhere_at_threshold": anywhere_prf(
                ensemble_bound(probs_v, cfg.kappa),
                wv.slip_target,
                float(operating["threshold"] or 0.01),
            ),
            "std_median": float(np.median(std_v)),
            "std_mean": float(std_v.mean()),
        },
        "thresholds_recall90": thresholds,
        "kappa": cfg.kappa,
        "threshold_recall90": operating,
        ACTP_ID_KEY: full_meta[ACTP_ID_KEY],
        "ensemble_id": weights_id(ensemble),
        "predict_frames_wall_time_s": t_pred,
        "train_wall_time_s": float(sum(r["wall_time_s"] for r in rows)),
        "wall_time_s_this_call": time.perf_counter() - t0,
        "torch_threads": cfg.threads,
        "torch_version": torch.__version__,
    }
    save_ensemble(out / ENSEMBLE_FILE, ensemble, full_meta)
    write_json(out / ENSEMBLE_METRICS_FILE, metrics)
    return ensemble, metrics


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slipmpc train-ensemble",
        description="Train an ensemble of slip classifiers on the frames a run's ACTP predicts "
        "and the planned actions (bootstrap over the run's training trials); writes "
        "RUN/ensemble.pt and RUN/ensemble_metrics.json.",
    )
    d = EnsembleTrainConfig()
    p.add_argument(
        "--run", type=arg_path, required=True, help="run directory (actp.pt, split.json)"
    )
    p.add_argument("--data", type=arg_path, nargs="+", required=True, help="the run's HDF5 file(s)")
    p.add_argument("--members", type=int, default=d.members, help=f"ensemble size [{d.members}]")
    p.add_argument("--hidden", type=int, default=d.hidden, help=f"member LSTM size [{d.hidden}]")
    p.add_argument("--epochs", type=int, default=d.epochs, help=f"max epochs [{d.epochs}]")
    p.add_argument("--patience", type=int, default=d.patience, help="early stopping patience")
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--dropout", type=float, default=d.dropout)
    p.add_argument("--pos-weight", type=float, default=d.pos_weight, help="BCE slip weight [3]")
    p.add_argument("--kappa", type=float, default=d.kappa, help="κ of mean + κ·std [1]")
    p.add_argument("--stride", type=int, default=d.stride, help="training window stride [1]")
    p.add_argument("--threads", type=int, default=d.threads, help="torch threads [1]")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--resume", action="store_true", help="continue an interrupted run")
    return p


def train_ensemble_main(argv: Sequence[str] | None = None) -> int:
    """``slipmpc train-ensemble``: parse ``argv``, train, write the checkpoint and metrics."""
    from .checkpoint import load_model
    from .data import file_sha256, load_trials

    a = build_parser().parse_args(argv)
    cfg = EnsembleTrainConfig(
        members=a.members,
        hidden=a.hidden,
        epochs=a.epochs,
        patience=a.patience,
        batch_size=a.batch_size,
        lr=a.lr,
        dropout=a.dropout,
        pos_weight=a.pos_weight,
        kappa=a.kappa,
        stride=a.stride,
        threads=a.threads,
        seed=a.seed,
    )
    run = Path(a.run)
    refuse_finished_run(run, ENSEMBLE_RUN_FILES, a.resume, "--resume it or train another --run")
    split_path = run / "split.json"
    if not split_path.is_file():
        raise ModelFileError(f"{str(split_path)!r} does not exist; give a `slipmpc train` run")
    actp, _ = load_model(run / "actp.pt", "actp")
    assert isinstance(actp, ACTP)
    ids = json.loads(split_path.read_text())
    trials = load_trials(a.data)
    train_trials, val_trials = _split_from_ids(trials, ids)
    info = {
        "data_files": json.dumps([str(p) for p in a.data]),
        "data_sha256": json.dumps([file_sha256(p) for p in a.data]),
    }
    _, metrics = train_ensemble(actp, train_trials, val_trials, run, cfg, a.resume, info)
    print(
        json.dumps(
            {
                "member_best_val_loss": [m["best_val_loss"] for m in metrics["members"]],
                "member_epochs": [m["epochs_run"] for m in metrics["members"]],
                "threshold_recall90": metrics["threshold_recall90"],
                "train_wall_time_s": metrics["train_wall_time_s"],
                "ensemble": str(run / ENSEMBLE_FILE),
            },
            indent=1,
        )
    )
    return 0


# -- ONNX import (for `slipmpc quantize`) --------------------------------------------------

# ONNX LSTM gate blocks are (i, o, f, c); torch's are (i, f, g=c, o).
_ONNX_TO_TORCH_GATES = (0, 2, 3, 1)


def _lstm_weights_ordered(
    graph: Any, inits: dict[str, npt.NDArray[Any]], input_size: int
) -> list[tuple[npt.NDArray[Any], ...]]:
    """(W [4H, in], R [4H, H], B_ih [4H], B_hh [4H]) in torch gate order of every LSTM node
    with input size ``input_size``, in graph order."""
    found: list[tuple[npt.NDArray[Any], ...]] = []
    for node in graph.node:
        if node.op_type != "LSTM" or len(node.input) < 4:
            continue
        if not all(node.input[k] in inits for k in (1, 2, 3)):
            continue
        w, r, b = (inits[node.input[k]][0] for k in (1, 2, 3))
        if w.shape[1] != input_size:
            continue
        h = r.shape[1]

        def reorder(x: npt.NDArray[Any], h: int = h) -> npt.NDArray[Any]:
            return np.concatenate([x[k * h : (k + 1) * h] for k in _ONNX_TO_TORCH_GATES])

        found.append((reorder(w), reorder(r), reorder(b[: 4 * h]), reorder(b[4 * h :])))
    return found


def import_ensemble(path: str | Path, actp: ACTP) -> tuple[SlipEnsemble, dict[str, str]]:
    """Rebuild the :class:`SlipEnsemble` of an ``actp_rollout_slip_ensemble`` graph (written
    by :func:`.export.export_ensemble`) and return it with the graph's metadata.

    The members' LSTMs are the graph's LSTM nodes with the members' input size, in graph
    order; each head is found from its biases (``ensemble.members.{k}.fc*.bias``). The
    rebuilt ensemble, behind ``actp``, must reproduce the graph to
    :data:`.parity.PARITY_TOL` (which also checks that ``actp`` is the graph's forward model).

    Raises:
        ModelFileError: unreadable file, not an ensemble graph, or no parity.
    """
    from .onnx_import import _read
    from .parity import PARITY_TOL, example_inputs

    p = Path(path)
    graph, inits, meta = _read(p)
    try:
        k = int(meta[ENSEMBLE_MEMBERS_KEY])
        hidden = int(meta["ensemble_hidden"])
        fc_hidden = int(meta["ensemble_fc_hidden"])
        index = [int(i) for i in json.loads(meta["ensemble_feature_index"])]
        cfg = EnsembleConfig(members=k, hidden=hidden, fc_hidden=fc_hidden, feature_index=index)
    except (KeyError, ValueError, TypeError) as e:
        raise ModelFileError(
            f"model {p}: not an ensemble graph written by slipmpc export ({e})"
        ) from e
    ens = SlipEnsemble(cfg).eval()
    lstms = _lstm_weights_ordered(graph, inits, cfg.input_dim)
    if len(lstms) != k:
        raise ModelFileError(
            f"model {p}: {len(lstms)} LSTMs with input size {cfg.input_dim}, expected {k}"
        )
    producer = {o: n for n in graph.node for o in n.output}
    state: dict[str, Tensor] = {}
    for name in ("feature_index", "feature_mean", "feature_std", "action_mean", "action_std"):
        key = f"ensemble.{name}"
        if key not in inits:
            raise ModelFileError(f"model {p}: no initializer {key!r}")
        state[name] = torch.from_numpy(np.array(inits[key]))
    for m in range(k):
        w, r, bi, bh = lstms[m]
        for n, v in zip(
            ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0"),
            (w, r, bi, bh),
            strict=True,
        ):
            state[f"members.{m}.lstm.{n}"] = torch.from_numpy(np.array(v))
        for fc in ("fc1", "fc2"):
            bias = f"ensemble.members.{m}.{fc}.bias"
            add = next((n for n in graph.node if n.op_type == "Add" and bias in n.input), None)
            if bias not in inits or add is None:
                raise ModelFileError(f"model {p}: no {bias!r} added in the graph")
            other = next(i for i in add.input if i != bias)
            mm = producer.get(other)
            if mm is None or mm.op_type != "MatMul" or mm.input[1] not in inits:
                raise ModelFileError(f"model {p}: {bias!r} does not follow a weight MatMul")
            state[f"members.{m}.{fc}.weight"] = torch.from_numpy(np.array(inits[mm.input[1]]).T)
            state[f"members.{m}.{fc}.bias"] = torch.from_numpy(np.array(inits[bias]))
    try:
        ens.load_state_dict({k2: v.to(ens.state_dict()[k2].dtype) for k2, v in state.items()})
    except (RuntimeError, KeyError) as e:
        raise ModelFileError(f"model {p}: weights do not fit the ensemble ({e})") from e
    rng = np.random.default_rng(0)
    ex = example_inputs(actp, 3, rng)
    with torch.no_grad():
        st = actp.encode(
            torch.from_numpy(ex["tactile_context"]), torch.from_numpy(ex["robot_context"])
        )
        feeds = {n: s.numpy() for n, s in zip(mf.STATE_NAMES, st, strict=True)}
        feeds["actions"] = ex["actions"]
        want = RolloutSlipEnsemble(actp, ens)(*(torch.from_numpy(v) for v in feeds.values()))
    got = mf.load_session(p, mf.ENSEMBLE_KIND).run(None, feeds)
    err = max(float(np.max(np.abs(g - w.numpy()))) for g, w in zip(got, want, strict=True))
    if err > PARITY_TOL:
        raise ModelFileError(
            f"model {p}: the rebuilt ACTP + ensemble do not reproduce the graph (max abs error "
            f"{err:.3g} > {PARITY_TOL}); are actp.onnx and this graph of one export?"
        )
    return ens, meta
