"""Saving and loading trained models (torch checkpoints) with clear errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from slipmpc.model_files import ModelFileError

from .actp import ACTP, ACTPConfig
from .classifier import ClassifierConfig, SlipClassifier

FORMAT = "slipmpc-model"
VERSION = 1


def model_payload(
    model: ACTP | SlipClassifier, meta: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The dict :func:`save_model` writes: kind, config, state_dict, free-form meta."""
    kind = "actp" if isinstance(model, ACTP) else "slip_classifier"
    return {
        "format": FORMAT,
        "version": VERSION,
        "kind": kind,
        "config": model.config.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "meta": dict(meta or {}),
    }


def save_model(
    path: str | Path, model: ACTP | SlipClassifier, meta: dict[str, Any] | None = None
) -> None:
    """Write ``model`` (weights, normalisation buffers and config) to ``path`` atomically."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    torch.save(model_payload(model, meta), tmp)
    tmp.replace(p)


def read_payload(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint dict, raising :class:`ModelFileError` if missing or malformed."""
    p = Path(path)
    if not p.is_file():
        raise ModelFileError(
            f"model checkpoint {str(p)!r} does not exist; expected a .pt file written by "
            "`slipmpc train`"
        )
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:
        # torch's own message is long and, for a file not written by `slipmpc train`, advises
        # weights_only=False: unsafe for a file nobody vouches for. Its first sentence only.
        first = str(e).strip().split("\n")[0].split(". ")[0][:200]
        raise ModelFileError(
            f"model checkpoint {str(p)!r} is not a checkpoint written by `slipmpc train` "
            f"({type(e).__name__}: {first})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ModelFileError(
            f"model checkpoint {str(p)!r} is not a slipmpc model (expected a dict with "
            f"format={FORMAT!r})"
        )
    return payload


def load_model(
    path: str | Path, kind: str | None = None
) -> tuple[ACTP | SlipClassifier, dict[str, Any]]:
    """Load a model saved by :func:`save_model` (in eval mode) and its meta dict.

    Args:
        path: the checkpoint file.
        kind: ``"actp"`` or ``"slip_classifier"`` to insist on one kind; None accepts both.

    Raises:
        ModelFileError: missing/malformed file, wrong kind, or weights that do not fit.
    """
    payload = read_payload(path)
    got = payload.get("kind")
    if kind is not None and got != kind:
        raise ModelFileError(f"model checkpoint {str(path)!r} holds a {got!r}, expected {kind!r}")
    try:
        if got == "actp":
            model: ACTP | SlipClassifier = ACTP(ACTPConfig(**payload["config"]))
        elif got == "slip_classifier":
            model = SlipClassifier(ClassifierConfig(**payload["config"]))
        else:
            raise ModelFileError(f"model checkpoint {str(path)!r} has unknown kind {got!r}")
        model.load_state_dict(payload["state_dict"])
    except ModelFileError:
        raise
    except Exception as e:
        raise ModelFileError(
            f"model checkpoint {str(path)!r} does not fit its declared {got!r} architecture "
            f"({type(e).__name__}: {e})"
        ) from e
    model.eval()
    return model, dict(payload.get("meta", {}))
