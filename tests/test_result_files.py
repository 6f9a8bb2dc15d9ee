"""Result files: atomic writes and strict JSON (no NaN), for the files written and shipped."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from slipmpc.result_files import ResultWriteError, plain, write_json, write_text

RESULTS = Path(__file__).resolve().parent.parent / "docs" / "results"


def strict_load(text: str) -> object:
    def reject(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=reject)


def test_non_finite_floats_become_null_and_numpy_becomes_plain(tmp_path: Path) -> None:
    payload = {
        "ratio": float("nan"),
        "inf": np.float32(np.inf),
        "mean": np.float64(0.25),
        "n": np.int64(3),
        "rows": np.array([1.0, np.nan]),
        "nested": [{"x": -np.inf}, (1, 2)],
    }
    path = write_json(tmp_path / "deep" / "r.json", payload)  # parents are created
    assert strict_load(path.read_text()) == {
        "ratio": None,
        "inf": None,
        "mean": 0.25,
        "n": 3,
        "rows": [1.0, None],
        "nested": [{"x": None}, [1, 2]],
    }
    assert plain(np.float32(1.5)) == 1.5


def test_a_failed_write_keeps_the_previous_file(tmp_path: Path, monkeypatch) -> None:
    path = write_json(tmp_path / "r.json", {"good": 1})
    with pytest.raises(TypeError):  # a value JSON cannot hold: nothing is touched
        write_json(path, {"bad": object()})
    assert strict_load(path.read_text()) == {"good": 1}

    def disk_full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", disk_full)
    with pytest.raises(ResultWriteError, match=r"^cannot write '.*r.json': No space left") as e:
        write_text(path, "{half")
    assert (e.value.errno, e.value.filename) == (28, str(path))
    assert strict_load(path.read_text()) == {"good": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]  # no .partial left


def test_shipped_result_files_are_strict_json() -> None:
    # Two shipped files held bare NaN, which JSON.parse and jq reject.
    files = sorted(RESULTS.rglob("*.json"))
    assert files, RESULTS
    for f in files:
        strict_load(f.read_text())


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_device_that_refuses_the_bytes_is_named_in_the_error() -> None:
    # Written in place like any character device; the kernel's ENOSPC alone named no file.
    with pytest.raises(ResultWriteError, match=r"^cannot write '/dev/full': No space left"):
        write_json("/dev/full", {"x": 1})
