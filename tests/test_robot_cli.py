"""``slipmpc robot``: runs, clear errors, and Ctrl-C / SIGTERM as a user would send them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from slipmpc.cli import main
from slipmpc.robot import franky_sim

SHORT = ["--start", "0.4,-0.3,0.3", "--goal", "0.35,-0.19,0.3"]


def test_a_mujoco_run_writes_its_result(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.json"
    assert main(["robot", "--controller", "open-loop", *SHORT, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "open-loop on Domino, TM-1 trapezoid, mujoco: completed" in text
    assert "safe stop:" in text
    data = json.loads(out.read_text())
    assert data["stop_reason"] == "completed"
    assert data["backend"] == "mujoco"
    assert data["timing"]["paced"] is False


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--controller", "nope"], "unknown controller 'nope'; valid controllers"),
        (["--object", "Nope"], "unknown object 'Nope'; valid names"),
        (["--backend", "franky-sim"], "needs tactile frames: --tactile-replay FILE"),
        (["--backend", "franky", "--tactile-replay", "x.h5"], "needs --host"),
        (["--host", "127.0.0.1"], "--host is for --backend franky"),
        (["--extra-time", "-1"], "--extra-time must be 0..600 s"),
        (["--tactile-trial", "3"], "--tactile-trial: for the franky backends"),
        (
            ["--dynamics-factor", "0.3", "--no-move-to-start"],
            "--dynamics-factor, --no-move-to-start: for the franky backends",
        ),
        (["--require-realtime"], "--require-realtime: for the franky backends"),
        (["--controller", "open-loop", "--no-ensemble"], "--no-ensemble is for the proactive"),
        (
            ["--backend", "franky-sim", "--tactile-replay", "x.h5", "--paced"],
            "--paced is for the mujoco backend",
        ),
        (["--controller", "open-loop", "--precision", "fp32"], "--precision choose the learned"),
        (  # before a franky-sim server is started for it
            ["--backend", "franky-sim", "--tactile-replay", "x.h5", "--controller", "grip-force"],
            "the grip-force controller needs the 'mhz2' gripper",
        ),
    ],
)
def test_bad_arguments_are_one_clear_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["robot", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_a_paced_run_safely(tmp_path: Path, sig: int, status: int) -> None:
    out = tmp_path / "run.json"
    # TM-3 takes 3.2 s of motion at 20 Hz
    cmd = [sys.executable, "-m", "slipmpc.cli", "robot", "--paced", "--motion", "TM-3"]
    p = subprocess.Popen(
        [*cmd, "--json", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert p.stderr is not None
        assert "Ctrl-C stops it safely" in p.stderr.readline()  # the models are loaded
        time.sleep(1.5)  # the grasp (< 1 s), then some of the motion
        assert p.poll() is None, p.communicate()
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == status, stderr
    assert "Traceback" not in stderr
    data = json.loads(out.read_text())
    reason = "interrupted" if sig == signal.SIGINT else "terminated"
    assert data["stop_reason"] == reason
    assert data["stop"]["completed"]
    assert data["stop"]["ramp"][-1] == [0.0] * 6
    assert f"{reason} after" in stdout


@pytest.mark.skipif(not franky_sim.available(), reason="franky-sim not installed")
def test_a_franky_sim_run_from_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from slipmpc.data import collect
    from slipmpc.sim.objects import get_object

    rec = tmp_path / "rec.h5"
    collect(trials=1, out=rec, objects=[get_object("Domino")], seed=2, workers=1, progress=False)
    out = tmp_path / "run.json"
    argv = ["robot", "--backend", "franky-sim", "--tactile-replay", str(rec), "--json", str(out)]
    # franky-sim runs at 0.5-0.9 of the wall clock on this 2-core machine, less on a loaded
    # one (0.3 once, when the step limit of 10 s extra ran out): time to catch up. The run
    # ends when the hand arrives, so the allowance costs nothing when the server keeps up.
    assert main([*argv, "--extra-time", "60"]) == 0
    text = capsys.readouterr().out
    assert "franky-sim at 127." in text
    assert "command latency" in text
    data = json.loads(out.read_text())
    assert data["stop_reason"] == "completed"
    assert data["config"]["backend"]["tactile"]["path"] == str(rec)
    # the server is gone with the run
    r = subprocess.run(["pgrep", "-f", "franky-sim -s mujoco"], capture_output=True, text=True)
    mine = [pid for pid in r.stdout.split() if _parent_is_me(int(pid))]
    assert not mine


def _parent_is_me(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().split()
    except OSError:
        return False
    return int(stat[3]) == os.getpid()


def test_a_run_that_ends_without_arriving_exits_3(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from slipmpc.control import factory
    from slipmpc.control.interface import Action

    real = factory.make_controller

    class StandStill:
        """Open loop that never moves: the step limit runs out before the goal."""

        def __init__(self, inner: Any) -> None:
            self.inner = inner

        def __getattr__(self, name: str) -> Any:
            return getattr(self.inner, name)

        def act(self, history: Any) -> Action:
            action = self.inner.act(history)
            return Action(0.0 * action.twist, action.force, action.info)

    monkeypatch.setattr(factory, "make_controller", lambda *a, **k: StandStill(real(*a, **k)))
    out = tmp_path / "run.json"
    assert main(["robot", "--controller", "open-loop", *SHORT, "--json", str(out)]) == 3
    assert "done after" in capsys.readouterr().out
    assert json.loads(out.read_text())["stop_reason"] == "done"


def test_model_options_for_open_loop_and_a_bad_replay_are_refused_before_anything_loads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["robot", "--controller", "open-loop", *SHORT, "--models-dir", str(tmp_path)]
    assert main(argv) == 2
    assert "which open-loop does not use" in capsys.readouterr().err
    missing = tmp_path / "none.h5"
    assert main(["robot", "--backend", "franky-sim", "--tactile-replay", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "none.h5" in err
    assert "running" not in err  # refused before the models load and the arm is started
