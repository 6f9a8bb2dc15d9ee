"""Result files (JSON, Markdown) written so that no reader ever sees half of one.

A plain ``Path.write_text`` truncates the old file first: Ctrl-C, SIGTERM, a full disk or a
crash during the write leaves a broken file where the previous good one was. Here the text
goes to ``<name>.partial`` beside the target, is flushed to disk and renamed over it.

JSON is strict: non-finite floats (a ratio over zero trials, a NaN mean) are written as
``null``, since ``NaN`` is not JSON and other readers (``JSON.parse``, ``jq``) reject it; numpy
scalars and arrays become plain numbers and lists.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (parent directories created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    try:
        with open(partial, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(partial, path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return path


def plain(value: Any) -> Any:
    """``value`` with numpy types made plain and non-finite floats made ``None``."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def to_json(payload: Any, indent: int = 1) -> str:
    """Strict JSON text of ``payload`` (see :func:`plain`)."""
    return json.dumps(plain(payload), indent=indent, allow_nan=False)


def write_json(path: str | Path, payload: Any, indent: int = 1) -> Path:
    """Write ``payload`` as strict JSON to ``path`` atomically (serialised first, so a value
    JSON cannot hold leaves the old file as it was)."""
    return write_text(path, to_json(payload, indent) + "\n")


__all__ = ["plain", "to_json", "write_json", "write_text"]
