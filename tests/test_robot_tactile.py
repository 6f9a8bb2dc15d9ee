"""Tactile sources of the robot loop: the HDF5 replay and the uSkin mapping."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from slipmpc.data.dataset import DatasetError, load
from slipmpc.robot.loop import LoopTimeoutError
from slipmpc.robot.tactile import (
    ReplayTactile,
    TactileSource,
    UskinCalibration,
    UskinStream,
    UskinTactileSource,
    uskin_to_frame,
)
from slipmpc.sim.tactile import split_frame


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One open-loop trial collected in the MuJoCo world (slipmpc.data's format)."""
    from slipmpc.data import collect
    from slipmpc.sim.objects import get_object

    out = tmp_path_factory.mktemp("replay") / "one.h5"
    collect(trials=2, out=out, objects=[get_object("Domino")], seed=5, workers=1, progress=False)
    return out


# ------------------------------------------------------------------ replay
def test_replay_plays_the_recorded_frames_in_order(recording: Path) -> None:
    trial = load(recording)[1]
    src = ReplayTactile(recording, trial=1)
    assert isinstance(src, TactileSource)
    src.start()
    got = [src.read() for _ in range(len(trial) + 3)]
    frames = np.stack([g.frames for g in got[: len(trial)]])
    assert frames.shape == (len(trial), 2, 48)
    assert frames.dtype == np.float64
    np.testing.assert_array_equal(frames, trial.tactile.astype(np.float64))
    # past the end it holds the last frame
    np.testing.assert_array_equal(got[-1].frames, trial.tactile[-1])
    assert [g.index for g in got[-3:]] == [len(trial) - 1] * 3
    src.start()  # rewinds
    np.testing.assert_array_equal(src.read().frames, trial.tactile[0])
    assert ReplayTactile(recording, trial=trial.name).trial.name == trial.name
    assert src.describe()["trial"] == trial.name


def test_replay_can_stop_at_its_end(recording: Path) -> None:
    src = ReplayTactile(recording, 0, at_end="stop")
    n = len(src.frames)
    for _ in range(n):
        src.read()
    with pytest.raises(LoopTimeoutError, match=f"run out after {n} frames"):
        src.read()


def test_replay_errors_say_what_is_there(recording: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"no trial 'trial_00009'; it holds 2 trials"):
        ReplayTactile(recording, "trial_00009")
    with pytest.raises(DatasetError, match="no trial 7"):
        ReplayTactile(recording, 7)
    with pytest.raises(DatasetError, match="does not exist"):
        ReplayTactile(tmp_path / "missing.h5")
    (tmp_path / "junk.h5").write_text("not hdf5")
    with pytest.raises(DatasetError, match="not a readable HDF5 file"):
        ReplayTactile(tmp_path / "junk.h5")
    with pytest.raises(ValueError, match="'hold' or 'stop'"):
        ReplayTactile(recording, 0, at_end="loop")
    import shutil

    import h5py

    for version, says in (([2, 3], r"\[2, 3\], not a format number"), ("two", "'two', not a")):
        odd = tmp_path / "odd.h5"
        shutil.copy(recording, odd)
        with h5py.File(odd, "r+") as f:
            f.attrs["format_version"] = version
        with pytest.raises(DatasetError, match=f"format_version attribute is .*{says}"):
            ReplayTactile(odd)


# ------------------------------------------------------------------ uSkin mapping
def _reading() -> np.ndarray:
    """[16, 3]: taxel i reads (100 + i, 200 + i, 300 + i)."""
    i = np.arange(16, dtype=np.float64)
    return np.stack([100 + i, 200 + i, 300 + i], axis=1)


def test_the_identity_mapping_is_the_projects_order() -> None:
    v = _reading()
    out = uskin_to_frame(v.reshape(48))
    assert out.shape == (48,)
    np.testing.assert_array_equal(out, v.reshape(48))
    np.testing.assert_array_equal(uskin_to_frame(v), out)  # [16, 3] accepted too
    shear, normal = split_frame(out)
    np.testing.assert_array_equal(normal, 300 + np.arange(16))  # z is the normal
    np.testing.assert_array_equal(shear[:, 0], 100 + np.arange(16))


def test_order_axes_baseline_and_sensitivity() -> None:
    v = _reading()
    # the stream numbers the taxels column by column; the project row by row
    order = tuple(c * 4 + r for r in range(4) for c in range(4))
    base = np.full((16, 3), 50.0)
    cal = UskinCalibration(
        order=order,
        swap_xy=True,
        sign=(-1.0, 1.0, 1.0),
        baseline=base,
        sensitivity=(0.001, 0.002, 0.004),
    )
    out = uskin_to_frame(v, cal).reshape(16, 3)
    for k in range(16):
        src = order[k]
        x, y, z = v[src] - 50.0
        np.testing.assert_allclose(out[k], [-0.001 * y, 0.002 * x, 0.004 * z])
    # a press gives a positive normal: with sign z = -1 a stream whose z falls when pressed
    pressed = np.zeros((16, 3))
    pressed[5, 2] = -40.0
    flipped = UskinCalibration(sign=(1.0, 1.0, -1.0), sensitivity=0.01)
    _, normal = split_frame(uskin_to_frame(pressed, flipped))
    assert normal[5] == pytest.approx(0.4)
    assert np.count_nonzero(normal) == 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"order": (*range(15), 0)}, "permutation of 0..15"),
        ({"sign": (1.0, 0.5, 1.0)}, r"three of \+1/-1"),
        ({"sensitivity": -1.0}, "sensitivity"),
        ({"baseline": np.zeros((16, 2))}, r"16 × 3"),
    ],
)
def test_bad_calibrations_are_refused(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        UskinCalibration(**kwargs)  # type: ignore[arg-type]


def test_bad_readings_are_refused() -> None:
    with pytest.raises(ValueError, match=r"48 numbers .* got shape \(47,\)"):
        uskin_to_frame(np.zeros(47))
    bad = np.zeros(48)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        uskin_to_frame(bad)
    with pytest.raises(ValueError, match="48 numbers"):
        uskin_to_frame(["a"] * 48)  # type: ignore[list-item]


class Stream:
    """A stand-in for a driver (not hardware): hands out readings it is given, as a driver
    keeping the latest message would."""

    def __init__(self) -> None:
        self.value: tuple[np.ndarray, np.ndarray, float] | None = None
        self.opened = self.closed = False

    def open(self) -> None:
        self.opened = True
        self.value = (_reading(), _reading() * 2, time.monotonic())

    def latest(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        return self.value

    def close(self) -> None:
        self.closed = True


def test_the_uskin_source_maps_both_pads_and_refuses_stale_readings() -> None:
    stream = Stream()
    assert isinstance(stream, UskinStream)
    src = UskinTactileSource(stream, max_age=0.05)
    assert isinstance(src, TactileSource)
    src.start()
    f = src.read()
    assert f.frames.shape == (2, 48)
    np.testing.assert_array_equal(f.frames[1], 2 * f.frames[0])
    assert stream.value is not None
    stream.value = (stream.value[0], stream.value[1], time.monotonic() - 0.2)
    # 200 ms and the time to get here: 201 ms on a loaded host.
    stale = r"reading is 2\d\d ms old \(more than 50 ms\): the stream has stopped"
    with pytest.raises(LoopTimeoutError, match=stale):
        src.read()
    src.close()
    assert stream.closed


def test_a_stream_that_never_delivers_times_out() -> None:
    class Silent(Stream):
        def open(self) -> None:
            self.opened = True

    with pytest.raises(LoopTimeoutError, match="no uSkin reading within"):
        UskinTactileSource(Silent(), first_timeout=0.05).start()


def test_a_replay_that_does_not_match_the_run_is_noted(recording: Path) -> None:
    from slipmpc.robot.cli import _replay_notes

    replay = ReplayTactile(recording)
    assert _replay_notes(replay, replay.trial.object, 1, 0.05) == []
    assert _replay_notes(replay, replay.trial.object, len(replay.frames), 0.05) == []
    notes = _replay_notes(replay, "Rice", len(replay.frames) + 1, 0.02)
    assert notes[0] == f"the replayed trial carried {replay.trial.object}, this run Rice"
    assert notes[1].startswith(f"the replay holds {len(replay.frames)} frames, fewer than")
    assert notes[2] == "the replay was recorded every 50.0 ms, the run steps every 20 ms"
