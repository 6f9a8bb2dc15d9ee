"""Videos of trials, rendered offscreen by MuJoCo on the CPU (Mesa's EGL) and read back.

A trial of T control steps gives T + 1 frames (the start and every step) at the control rate;
rendering does not change the trial; bad paths are one-line errors before any work; a
finished video replaces an earlier one only whole, and says so.
"""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slipmpc.cli import main
from slipmpc.control.factory import make_controller
from slipmpc.eval.experiments import ExperimentConfig, run_experiment
from slipmpc.eval.runner import TrialLog, TrialSpec, run_trial
from slipmpc.eval.videos import VIDEO_DIR, video_name
from slipmpc.sim.env import SlipEnv
from slipmpc.sim.render import OverlayText, RenderConfig, SceneRenderer, TactileOverlay
from slipmpc.video import (
    TrialRecorder,
    VideoError,
    check_video_path,
    probe_video,
)

# A short motion (0.12 m): 28 control steps with the hold.
START, GOAL = (0.4, -0.3, 0.3), (0.35, -0.19, 0.3)
SHORT = ["--start", "0.4,-0.3,0.3", "--goal", "0.35,-0.19,0.3"]
SPEC = TrialSpec("Domino", "tm1", "trapezoid", start=START, goal=GOAL)


def partials(path: Path) -> list[Path]:
    """The partial files a video of ``path`` is written to until it is complete."""
    near = path.parent.glob(f"{path.stem}.*.partial{path.suffix}")
    hidden = path.parent.glob(f".slipmpc-*.partial{path.suffix}")  # for names near NAME_MAX
    return sorted([*near, *hidden])


def _trial(video: TrialRecorder | None = None) -> TrialLog:
    return run_trial(SlipEnv(), make_controller("open-loop"), SPEC, on_step=video)


def test_an_mp4_has_one_frame_per_control_step_at_the_control_rate(tmp_path: Path) -> None:
    path = tmp_path / "trial.mp4"
    with TrialRecorder(path, title="open-loop") as rec:
        log = _trial(rec)
    steps = len(log.time)
    assert steps > 10
    info = probe_video(path)
    assert (info.frames, info.width, info.height) == (steps + 1, 640, 480)
    assert info.fps == pytest.approx(20.0)
    assert not partials(path)
    # The renderer only reads the simulation: the trial is the one run without it.
    plain = _trial()
    np.testing.assert_array_equal(plain.rotation_deg, log.rotation_deg)
    np.testing.assert_array_equal(plain.tactile, log.tactile)


def test_a_gif_of_another_size(tmp_path: Path) -> None:
    path = tmp_path / "trial.gif"
    with TrialRecorder(path, RenderConfig(width=320, height=240)) as rec:
        log = _trial(rec)
    info = probe_video(path)
    assert (info.frames, info.width, info.height) == (len(log.time) + 1, 320, 240)
    assert info.fps == pytest.approx(20.0)


def test_the_frame_shows_the_scene_and_the_pads_fields() -> None:
    env = SlipEnv()
    obs = env.reset("Domino", "tm1", "trapezoid", START, GOAL)
    with SceneRenderer(RenderConfig(width=320, height=240)) as renderer:
        frame = renderer.render(env)
        again = renderer.render(env)
    assert frame.shape == (240, 320, 3)
    assert frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, again)  # the same state, the same picture
    assert frame.std() > 10.0  # not a blank buffer
    # The packet (orange) is in the picture, near its middle.
    r, g, b = (frame[60:200, 80:240, i].astype(int) for i in range(3))
    assert ((r > 150) & (g > 80) & (g < 180) & (b < 90)).mean() > 0.05
    drawn = TactileOverlay().draw(frame.copy(), obs.tactile, _text(obs.rotation_deg))
    assert np.any(drawn != frame)
    # A stronger press on one taxel of pad 1 changes only the pad panel (top right).
    pressed = obs.tactile.copy()
    pressed[1, 2] += 5.0
    other = TactileOverlay(normal_scale=1.0).draw(frame.copy(), pressed, _text(obs.rotation_deg))
    base = TactileOverlay(normal_scale=1.0).draw(frame.copy(), obs.tactile, _text(obs.rotation_deg))
    rows, cols = np.nonzero(np.any(other != base, axis=2))
    assert rows.size > 0
    assert cols.min() > 320 // 2
    assert rows.max() < 120


def _text(rotation: float) -> OverlayText:
    return OverlayText(0.0, rotation, 5.0, "test")


def test_an_aborted_recording_keeps_the_earlier_video_and_leaves_no_partial(
    tmp_path: Path,
) -> None:
    path = tmp_path / "trial.mp4"
    path.write_bytes(b"earlier video")
    env = SlipEnv()
    obs = env.reset("Domino", "tm1", "trapezoid", START, GOAL)

    def record_then_fail() -> None:
        with TrialRecorder(path) as rec:
            rec(env, obs, None)
            assert partials(path)
            raise RuntimeError("stopped")

    with pytest.raises(RuntimeError, match="stopped"):
        record_then_fail()
    assert path.read_bytes() == b"earlier video"
    assert not partials(path)


def test_a_user_file_named_like_a_partial_is_never_written_over(tmp_path: Path) -> None:
    path = tmp_path / "trial.gif"
    mine = tmp_path / "trial.partial.gif"  # a name the writer might have taken for its own
    mine.write_bytes(b"the user's")
    env = SlipEnv()
    obs = env.reset("Domino", "tm1", "trapezoid", START, GOAL)
    with TrialRecorder(path, RenderConfig(width=64, height=48)) as rec:
        rec(env, obs, None)
    assert probe_video(path).frames == 1
    assert mine.read_bytes() == b"the user's"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trial.gif", "trial.partial.gif"]


def test_a_target_name_near_name_max_still_gets_a_partial_file(tmp_path: Path) -> None:
    path = tmp_path / ("v" * 250 + ".gif")  # 254 bytes: "<stem>.<random>.partial.gif" would not fit
    env = SlipEnv()
    obs = env.reset("Domino", "tm1", "trapezoid", START, GOAL)
    with TrialRecorder(path, RenderConfig(width=64, height=48)) as rec:
        rec(env, obs, None)
        assert [p.name.startswith(".slipmpc-") for p in partials(path)] == [True]
    assert probe_video(path).frames == 1
    assert not partials(path)


@pytest.mark.parametrize(
    ("name", "needle"),
    [
        ("x.avi", "unknown video format '.avi'"),
        ("noext", "unknown video format '(no extension)'"),
        ("blocker/x.mp4", "is not a directory"),
        ("adir", "is a directory"),
    ],
)
def test_bad_video_paths_are_refused_before_any_work(
    tmp_path: Path, name: str, needle: str
) -> None:
    (tmp_path / "blocker").write_text("a file")
    (tmp_path / "adir").mkdir()
    with pytest.raises(VideoError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        check_video_path(tmp_path / name)


def test_a_path_that_cannot_be_written_is_refused_and_checking_creates_nothing(
    tmp_path: Path,
) -> None:
    with pytest.raises(VideoError, match="not writable"):
        check_video_path("/proc/x.mp4")  # permissions say yes; creating a file says no
    assert check_video_path(tmp_path / "new" / "dirs" / "x.gif").name == "x.gif"
    assert list(tmp_path.iterdir()) == []


def test_cli_run_writes_a_video_and_says_when_it_replaces_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run.mp4"
    js = tmp_path / "run.json"
    argv = ["run", "--controller", "open-loop", "--object", "Domino", *SHORT, "--video", str(out)]
    assert main([*argv, "--json", str(js)]) == 0
    steps = len(json.loads(js.read_text())["series"]["time"])
    assert probe_video(out).frames == steps + 1
    assert "replacing" not in capsys.readouterr().err
    assert main(argv) == 0
    assert "replacing the earlier file" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--controller", "open-loop", "--object", "Domino", "--video", "x.avi"], ".avi"),
        (
            ["run", "--controller", "open-loop", "--object", "Domino", "--video", "/proc/v.mp4"],
            "writ",
        ),
        (["experiment", "table2", "--out", "o", "--videos", "-1"], "integer >= 0"),
    ],
)
def test_cli_video_errors_are_one_line(
    argv: list[str],
    needle: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = int(exc.code or 0)
    assert code == 2
    err = capsys.readouterr().err
    assert needle in err
    assert "Traceback" not in err
    assert len([line for line in err.splitlines() if "error" in line]) == 1
    assert not (tmp_path / "o").exists()


def test_experiment_renders_its_first_n_trials(tmp_path: Path) -> None:
    cfg = ExperimentConfig(
        out=tmp_path, objects=("Domino",), repeats=1, workers=1, progress=False, videos=1
    )
    payload = run_experiment("table2", cfg)
    videos = sorted((tmp_path / VIDEO_DIR).iterdir())
    assert len(payload["trials"]) >= 2  # more trials than videos
    first = payload["trials"][0]
    spec = TrialSpec(first["object"], first["motion"], first["profile"], seed=first["seed"])
    assert [v.name for v in videos] == [video_name(0, first["controller"], spec)]
    info = probe_video(videos[0])
    assert (info.width, info.height) == (640, 480)
    assert info.frames > 20


def test_without_the_gl_library_the_error_is_one_line_naming_the_package(tmp_path: Path) -> None:
    # OSMesa is the backend this machine image lacks (EGL is the default); where libosmesa6 is
    # installed the same command renders through it.
    out = tmp_path / "o.mp4"
    argv = ["run", "--controller", "open-loop", "--object", "Domino", *SHORT, "--video", str(out)]
    r = subprocess.run(
        [sys.executable, "-m", "slipmpc.cli", *argv],
        capture_output=True,
        text=True,
        env={**os.environ, "MUJOCO_GL": "osmesa"},
        timeout=300,
    )
    if ctypes.util.find_library("OSMesa") is None:
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().splitlines() == [
            "slipmpc run: error: offscreen rendering (osmesa) needs libOSMesa, not found: "
            "Debian/Ubuntu: apt-get install libosmesa6"
        ]
        assert not out.exists()
        assert not partials(out)
    else:
        assert r.returncode == 0, r.stderr
        assert probe_video(out).frames > 10


def test_a_tagged_job_is_named_and_titled_with_its_tag() -> None:
    from slipmpc.eval.experiments import ABLATION
    from slipmpc.eval.runner import trial_title

    spec = TrialSpec("Domino", "tm1", "trapezoid", seed=3)
    plain = video_name(4, "proactive", spec)
    ablation = video_name(4, "proactive", spec, tag=ABLATION)
    assert plain == "004_proactive_Domino_TM-1_trapezoid_seed3.mp4"
    assert ablation == "004_proactive_projection-only_Domino_TM-1_trapezoid_seed3.mp4"
    assert trial_title("proactive", spec, ABLATION).startswith("proactive (projection-only): ")
