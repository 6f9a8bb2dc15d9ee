"""Findings of an adversarial review of the inputs and outputs (issue 16), each pinned by a test
that failed before its fix: result writers that replaced symlinks, FIFOs and devices with
regular files; output paths found unwritable only after the work; unreachable and absurd poses;
objects the grasp cannot hold; two collections writing one file; object files that block."""

from __future__ import annotations

import importlib
import json
import os
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cli_checks import one_line_error
from slipmpc import result_files as rf
from slipmpc.cli import main
from slipmpc.result_files import OutputPathError, check_output, check_output_dir, write_json

ROOT = os.geteuid() == 0
SHORT = ["--start", "0.4,-0.3,0.3", "--goal", "0.35,-0.19,0.3"]
RUN = ["run", "--controller", "open-loop", "--object", "Domino", *SHORT]


def forbid(monkeypatch: pytest.MonkeyPatch, target: object, name: str, why: str) -> None:
    """Make ``target.name`` fail the test if it is called: ``why`` says what came too early."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError(why)

    monkeypatch.setattr(target, name, refuse)


class FifoReader(threading.Thread):
    """Reads a FIFO to its end in a thread (a writer blocks until a reader opens it)."""

    def __init__(self, path: Path) -> None:
        super().__init__(daemon=True)
        self.path = path
        self.data = b""

    def run(self) -> None:
        with open(self.path, "rb") as f:
            self.data = f.read()


# ---------------------------------------------------------------- 1. writers and special files
def test_a_symlink_is_written_through_to_its_target(tmp_path: Path) -> None:
    target = tmp_path / "target.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target.name)
    write_json(link, {"a": 1})
    # Before: the link was replaced by a regular file and its target left as it was.
    assert link.is_symlink()
    assert json.loads(target.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "target.json"]


def test_a_dangling_symlink_creates_its_target(tmp_path: Path) -> None:
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "sub" / "new.json")
    write_json(link, [1])
    assert link.is_symlink()
    assert json.loads((tmp_path / "sub" / "new.json").read_text()) == [1]


def test_a_fifo_is_written_directly_and_stays_a_fifo(tmp_path: Path) -> None:
    fifo = tmp_path / "out.json"
    os.mkfifo(fifo)
    reader = FifoReader(fifo)
    reader.start()
    write_json(fifo, {"b": 2})
    reader.join(10)
    assert json.loads(reader.data) == {"b": 2}
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]  # no .partial left


@pytest.mark.skipif(not ROOT, reason="mknod of a character device needs root")
def test_a_character_device_is_written_directly_and_stays_a_device(tmp_path: Path) -> None:
    dev = tmp_path / "null"
    os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a null device, made in tmp_path
    write_json(dev, {"c": 3})
    assert stat.S_ISCHR(os.lstat(dev).st_mode)
    assert os.lstat(dev).st_rdev == os.makedev(1, 3)


@pytest.mark.skipif(not ROOT, reason="mknod of a character device needs root")
def test_a_full_device_is_a_clear_error_and_stays_a_device(tmp_path: Path) -> None:
    dev = tmp_path / "full"
    os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 7))  # like /dev/full, made in tmp_path
    # The case: run as root, --json /dev/full exited 0 and replaced the device.
    with pytest.raises(OSError, match="No space left"):
        write_json(dev, {"c": 3})
    assert stat.S_ISCHR(os.lstat(dev).st_mode)


def test_a_directory_or_a_socket_is_refused(tmp_path: Path) -> None:
    with pytest.raises(OutputPathError, match="is a directory; give the path of a file in it"):
        write_json(tmp_path, {})
    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(tmp_path / "s.json"))
        with pytest.raises(OutputPathError, match="is a socket; results go to a regular file"):
            write_json(tmp_path / "s.json", {})
        assert stat.S_ISSOCK(os.lstat(tmp_path / "s.json").st_mode)
    finally:
        sock.close()


def test_hard_links_and_permission_bits_are_kept(tmp_path: Path) -> None:
    a = tmp_path / "a.json"
    a.write_text("old")
    os.link(a, tmp_path / "b.json")
    write_json(a, 5)
    assert json.loads((tmp_path / "b.json").read_text()) == 5  # cp writes into the file
    c = tmp_path / "c.json"
    c.write_text("old")
    c.chmod(0o640)
    write_json(c, 6)
    assert stat.S_IMODE(c.stat().st_mode) == 0o640
    assert json.loads(c.read_text()) == 6


def test_figures_follow_the_same_rules(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = tmp_path / "t.svg"
    target.write_text("old")
    (tmp_path / "l.svg").symlink_to(target)
    fig = plt.figure()
    try:
        rf.save_figure(fig, tmp_path / "l.svg")
        with pytest.raises(OutputPathError, match="unknown format 'foo'"):
            rf.save_figure(fig, tmp_path / "x.foo")
    finally:
        plt.close(fig)
    assert (tmp_path / "l.svg").is_symlink()
    assert target.read_text().lstrip().startswith("<?xml")


# ---------------------------------------------------------------- 2. outputs checked first
def test_check_output_says_what_is_wrong(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "file").write_text("x")
    assert check_output(tmp_path / "new" / "deeper" / "r.json") == tmp_path / "new/deeper/r.json"
    with pytest.raises(OutputPathError, match=r"--json .* is a directory"):
        check_output(tmp_path, "--json")
    with pytest.raises(OutputPathError, match="a file is in the way of its directory"):
        check_output(tmp_path / "file" / "r.json", "--json")
    with pytest.raises(OutputPathError, match=r"--plot: figure .*unknown format 'jsn'"):
        check_output(tmp_path / "r.jsn", "--plot", figure=True)
    with pytest.raises(OutputPathError, match="exists and is not a directory"):
        check_output_dir(tmp_path / "file")
    real_access = os.access
    locked = tmp_path / "locked"
    locked.mkdir()

    def access(path: object, mode: int, **kw: object) -> bool:  # as a user who may not write
        if Path(str(path)) == locked:
            return False
        return real_access(path, mode, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(os, "access", access)
    with pytest.raises(OutputPathError, match=r"the directory .*locked' is not writable"):
        check_output(locked / "r.json", "--json")
    with pytest.raises(OutputPathError, match=r"not writable .*to create"):
        check_output(locked / "sub" / "r.json", "--json")
    with pytest.raises(OutputPathError, match="is a directory that is not writable"):
        check_output_dir(locked)


@pytest.mark.parametrize(
    ("flag", "value", "needle"),
    [
        ("--json", "outdir", "is a directory"),  # ("." and "outdir/" are refused by argparse)
        ("--plot", "outdir", "is a directory"),
        ("--json", "blocker/r.json", "a file is in the way of its directory"),
        ("--plot", "r.pdfx", "unknown format 'pdfx'"),
    ],
)
def test_run_checks_its_outputs_before_the_trial(
    flag: str,
    value: str,
    needle: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import slipmpc.eval.runner as runner

    forbid(monkeypatch, runner, "run_trial", "the trial ran before the output was checked")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "blocker").write_text("x")
    (tmp_path / "outdir").mkdir()
    assert main([*RUN, flag, value]) == 2
    assert needle in one_line_error(capsys.readouterr().err, "run")


def test_collect_and_demo_check_their_outputs_before_the_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import slipmpc.eval.demo as demo

    collect_mod = importlib.import_module("slipmpc.data.collect")

    forbid(monkeypatch, collect_mod, "run_trial", "the work ran before the output was checked")
    forbid(monkeypatch, demo, "run_trial", "the work ran before the output was checked")
    out = ["--out", str(tmp_path / "d.h5"), "--quiet", "--workers", "1"]
    assert main(["collect", "--trials", "1", *out, "--stats-json", str(tmp_path)]) == 2
    assert "--stats-json" in one_line_error(capsys.readouterr().err, "collect")
    assert main(["demo", "--plot", str(tmp_path)]) == 2
    assert "--plot" in one_line_error(capsys.readouterr().err, "demo")
    (tmp_path / "x.json").write_text("a file in the way")
    assert main(["demo", "--json", str(tmp_path / "x.json" / "y.json"), "--plot", "a.png"]) == 2
    assert "--json" in one_line_error(capsys.readouterr().err, "demo")


def test_run_writes_through_links_and_into_fifos(tmp_path: Path) -> None:
    target = tmp_path / "target.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    fifo = tmp_path / "fig.png"
    os.mkfifo(fifo)
    reader = FifoReader(fifo)
    reader.start()
    assert main([*RUN, "--json", str(link), "--plot", str(fifo)]) == 0
    reader.join(30)
    assert link.is_symlink()
    assert json.loads(target.read_text())["controller"] == "open-loop"
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert reader.data.startswith(b"\x89PNG")


# ---------------------------------------------------------------- 5. one writer per data set
def _collect_cmd(out: Path, trials: int) -> list[str]:
    cli = [sys.executable, "-m", "slipmpc.cli", "collect", "--trials", str(trials)]
    return [*cli, "--out", str(out), "--objects", "Kleenex", "--workers", "1", "--quiet"]


def _wait_for(path: Path, proc: subprocess.Popen[str], timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.05)


def test_a_second_collection_on_the_same_file_fails_at_once_and_harms_nothing(
    tmp_path: Path,
) -> None:
    from slipmpc.data import load

    out = tmp_path / "cc.h5"
    first = subprocess.Popen(
        _collect_cmd(out, 8), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        _wait_for(tmp_path / "cc.h5.parts" / "trial_00000.h5", first)  # it is writing trials
        t0 = time.monotonic()
        second = subprocess.run(_collect_cmd(out, 8), capture_output=True, text=True, timeout=120)
        assert time.monotonic() - t0 < 30  # at once: it runs no trial (behaviour, wide margin)
        assert second.returncode == 2
        line = one_line_error(second.stderr, "collect")
        assert "is being written by another collection (pid" in line
        assert f"pid {first.pid}" in line
        assert first.poll() is None  # the first one runs on
        _, err = first.communicate(timeout=300)
    finally:
        first.kill()
    assert first.returncode == 0, err
    assert [t.attrs["index"] for t in load(out)] == list(range(8))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cc.h5"]  # no lock, parts or tmp left


def test_a_killed_holder_leaves_no_lock_behind(tmp_path: Path) -> None:
    from slipmpc.data import load

    out = tmp_path / "k.h5"
    first = subprocess.Popen(_collect_cmd(out, 6), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_for(tmp_path / "k.h5.parts" / "trial_00000.h5", first)  # type: ignore[arg-type]
    finally:
        first.kill()  # kill -9: the kernel drops the lock; the lock file stays
        first.wait()
    assert (tmp_path / "k.h5.lock").exists()
    rerun = subprocess.run(_collect_cmd(out, 6), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert len(load(out)) == 6


def test_collect_refuses_outputs_hdf5_cannot_use_before_any_trial(tmp_path: Path) -> None:
    fifo = tmp_path / "f.h5"
    os.mkfifo(fifo)
    (tmp_path / "d.h5").mkdir()
    # Before: a FIFO blocked forever (the check for an old data set opened it); a subprocess
    # with a timeout, so that a regression fails instead of hanging the suite.
    for path, kind in ((fifo, "a FIFO"), (tmp_path / "d.h5", "a directory")):
        r = subprocess.run(_collect_cmd(path, 1), capture_output=True, text=True, timeout=60)
        assert r.returncode == 2
        line = one_line_error(r.stderr, "collect")
        assert f"is {kind}; a data set is an HDF5 file, which needs a regular file" in line
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5", "f.h5"]


def test_collect_through_a_symlink_writes_its_target(tmp_path: Path) -> None:
    from slipmpc.data import load

    (tmp_path / "disk").mkdir()
    target = tmp_path / "disk" / "data.h5"
    link = tmp_path / "link.h5"
    link.symlink_to(target)
    argv = ["collect", "--trials", "1", "--quiet", "--workers", "1", "--objects", "Kleenex"]
    assert main([*argv, "--out", str(link)]) == 0
    # Before: the merge renamed the data set over the link, and left the target as it was.
    assert link.is_symlink()
    assert len(load(target)) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["disk", "link.h5"]
    assert [p.name for p in (tmp_path / "disk").iterdir()] == ["data.h5"]


# ---------------------------------------------------------------- 3. poses within reach
@pytest.mark.parametrize(
    ("poses", "needle"),
    [
        (["--start", "5,5,5"], "start (5, 5, 5) m is beyond the arm's reach"),
        (["--start", "0.4,0,-0.5"], "at heights 0.0 to 0.9 m (here -0.5 m)"),
        (["--goal", "1e308,0,0"], "goal (1e+308, 0, 0) m is beyond the arm's reach"),
        (["--goal", "1e15,0,0.3"], "at most 0.85 m from the base axis (here 1e+15 m)"),
        (["--goal", "1e6,0,0.3"], "beyond the arm's reach"),
        (["--goal", "5,5,5"], "beyond the arm's reach"),
    ],
)
def test_poses_beyond_reach_are_refused_before_anything_is_built(
    poses: list[str],
    needle: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import slipmpc.control.factory as factory

    forbid(
        monkeypatch, factory, "make_controller", "a controller was built for a pose beyond reach"
    )
    # Before: RuntimeError and OverflowError tracebacks, a 170 PiB allocation, 2.7 GB and a
    # "result" for a goal a thousand km away.
    assert main(["run", "--controller", "open-loop", "--object", "Domino", *poses]) == 2
    assert needle in one_line_error(capsys.readouterr().err, "run")


@pytest.mark.parametrize(
    ("poses", "needle"),
    [
        (["--start", "0,0,0"], "start height 0 m is too low for 'Domino'"),
        (["--start", "0.5,0,0.1", "--goal", "0.5,0.2,0.3"], "at least 0.21 m high"),
        (["--start", "0.5,0,0.3", "--goal", "0.5,0.2,0.05"], "goal height 0.05 m is too low"),
        (["--start", "0.05,0,0.3"], "is not reachable with the hand pointing down"),
        (["--start", "0.84,0,0.3"], "a top grasp reaches about 0.3-0.75 m from the base axis"),
        (["--start", "0,0,0.85"], "the arm cannot make the grasp at its start pose"),
    ],
)
def test_unreachable_or_too_low_poses_are_clear_errors(
    poses: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # Before: tracebacks (RuntimeError: pose ... is not reachable), an object placed inside
    # the floor and reported DROPPED at step 0, a grasp that faulted reported as RTS 0.
    assert main(["run", "--controller", "open-loop", "--object", "Domino", *poses]) == 2
    assert needle in one_line_error(capsys.readouterr().err, "run")


def test_the_api_checks_poses_too() -> None:
    from slipmpc.eval.runner import TrialSpec
    from slipmpc.sim.env import EnvError, SlipEnv
    from slipmpc.sim.trajectories import TrajectoryError, reference_twists

    for bad in ((1e15, 0.0, 0.3), (10**400, 0, 0)):
        with pytest.raises(TrajectoryError, match="goal"):
            TrialSpec("Domino", goal=bad)  # type: ignore[arg-type]
        with pytest.raises(TrajectoryError, match="goal"):
            reference_twists("tm1", "trapezoid", goal=bad)
    env = SlipEnv()
    with pytest.raises(EnvError, match="is not reachable with the hand pointing down"):
        env.reset("Domino", start=(0.05, 0.0, 0.3), reference=[[0.0] * 6])
    with pytest.raises(EnvError, match=r"the last reset\(\) failed \(the start pose .*again"):
        env.step([0.0] * 6)  # not on the half set-up world the failed reset left


# ---------------------------------------------------------------- 4. objects the grasp holds
HEAVY = 'name = "Heavy"\nsize = [0.1, 0.05, 0.15]\nmass = 2.0\nfriction = 0.3\nsafe_force = 20.0\n'


def test_objects_the_grasp_cannot_hold_are_refused_by_run_and_collect(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from slipmpc.sim.env import SlipEnv

    forbid(monkeypatch, SlipEnv, "reset", "the grasp was tried")
    toml = tmp_path / "heavy.toml"
    toml.write_text(HEAVY)
    why = "the grasp cannot hold it: its weight 19.6 N (2 kg) exceeds the friction of two pads"
    assert main(["run", "--controller", "grip-force", "--object", str(toml)]) == 2
    line = one_line_error(capsys.readouterr().err, "run")
    assert why in line
    assert "2 x mu 0.3 x 20 N (its safe force 20 N) = 12 N" in line
    assert "mass <= 1.22 kg" in line
    out = tmp_path / "h.h5"
    argv = ["collect", "--trials", "2", "--out", str(out), "--objects", f"Domino,{toml}"]
    assert main([*argv, "--quiet", "--workers", "1"]) == 2
    assert why in one_line_error(capsys.readouterr().err, "collect")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["heavy.toml"]  # nothing written
    # sim-check ran it and reported "0 trials past 6°" for an object that dropped every time.
    assert main(["sim-check", "--out", str(tmp_path / "c"), "--objects", str(toml)]) == 2
    assert why in one_line_error(capsys.readouterr().err, "sim-check")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["heavy.toml"]  # no folder "c" either


TOWER = 'name = "Tower"\nsize = [0.06, 0.05, 0.39]\nmass = 0.3\n'


def test_an_object_too_tall_for_the_poses_is_refused_before_any_trial(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # collect failed at its first trial after 40 draws; sim-check after its first checks (~24 s).
    from slipmpc.sim.env import SlipEnv

    forbid(monkeypatch, SlipEnv, "reset", "a trial was started")
    toml = tmp_path / "tower.toml"
    toml.write_text(TOWER)
    why = "hangs 0.37 m below the pads"
    out = tmp_path / "t.h5"
    argv = ["collect", "--trials", "2", "--out", str(out), "--objects", str(toml), "--quiet"]
    assert main(argv) == 2
    line = one_line_error(capsys.readouterr().err, "collect")
    assert "Tower cannot be collected: the trials start at heights up to 0.4 m" in line
    assert why in line
    assert "at least 0.42 m high" in line
    assert main(["sim-check", "--out", str(tmp_path / "c"), "--objects", str(toml)]) == 2
    line = one_line_error(capsys.readouterr().err, "sim-check")
    assert "Tower does not fit the lead times' default poses" in line
    assert why in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tower.toml"]  # nothing written


def test_what_the_catalogue_and_the_random_objects_hold() -> None:
    from slipmpc.contract import MHZ2_MAX_FORCE
    from slipmpc.sim.objects import ALL_OBJECTS, ObjectSpec, hold_error
    from slipmpc.sim.randomise import ObjectRanges

    assert not [o.name for o in ALL_OBJECTS.values() if hold_error(o)]
    r = ObjectRanges()  # its worst corner still holds (the robustness draws are unchanged)
    worst = ObjectSpec("W", (0.1, 0.05, 0.2), r.mass[1], friction=r.friction[0], safe_force=8.0)
    assert hold_error(worst) == ""
    # the gripper's limit binds above it, and the message says so
    big = ObjectSpec("B", (0.1, 0.05, 0.2), 2.0, friction=0.2, safe_force=60.0)
    assert f"the gripper's limit {MHZ2_MAX_FORCE:g} N (below its safe force)" in hold_error(big)
    assert "safe force >=" not in hold_error(big)  # no safe force would help: past the gripper


def test_collect_keeps_a_heavy_objects_grasp_within_the_gripper() -> None:
    collect_mod = importlib.import_module("slipmpc.data.collect")
    from slipmpc.sim.env import SlipEnv
    from slipmpc.sim.objects import ObjectSpec

    # Holdable (2 x 0.3 x 47.6 N > 19.6 N), but its gentle grasp is 45.8 N, and a trial's
    # grip of 0.8-2 x that beyond the gripper's 70 N was a GripperError.
    obj = ObjectSpec("Dense", (0.1, 0.05, 0.15), 2.0, friction=0.3, safe_force=60.0)
    plans = collect_mod.plan_trials(40, [obj], 0)

    def scale(seed: int) -> float:
        rng = np.random.default_rng(seed)
        rng.uniform(size=4)  # the start pose and the yaw are drawn first
        return float(rng.uniform(*collect_mod.GRIP_SCALE_RANGE))

    plan = next(p for p in plans if scale(p.seed) * obj.gentle_grip_force > 70.0)
    _, attrs = collect_mod.run_trial(SlipEnv(), plan)
    assert attrs["grip_force"] <= 70.0


# ---------------------------------------------------------------- 6. object files and names
def test_an_object_file_that_is_a_fifo_is_refused_not_waited_on(tmp_path: Path) -> None:
    fifo = tmp_path / "obj.toml"
    os.mkfifo(fifo)
    # Before: blocked forever. A subprocess with a timeout, so that a regression fails.
    argv = [sys.executable, "-m", "slipmpc.cli", "run", "--controller", "open-loop"]
    r = subprocess.run([*argv, "--object", str(fifo)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "is a FIFO; an object file is a regular TOML file" in one_line_error(r.stderr, "run")


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        # an escape sequence recoloured the terminal when the name was echoed
        ('name = "Tea\\u001b[31mRED"', "must be printable text (no control characters"),
        ('name = "Tea\\nParty"', "must be printable text"),
        (f'name = "{"T" * 101}"', "of at most 100 characters"),
        # an integer beyond the float range: OverflowError with a traceback
        ("mass = 1" + "0" * 400, "mass must be a finite number in [0.01, 2.0] kg, got inf"),
        (b"name = '\xff'", "not UTF-8 text"),
        ("a = " + "[" * 2000 + "]" * 2000, "not valid TOML"),
        ("name = 'x'\n" + "# pad\n" * 200_000, "larger than 1048576 bytes"),
    ],
)
def test_bad_object_files_are_one_line_errors(
    content: str | bytes, needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "obj.toml"
    rest = b"size = [0.08, 0.05, 0.15]\nmass = 0.25\n"
    body = content if isinstance(content, bytes) else content.encode()
    if b"name" not in body:
        body = b'name = "Tea"\n' + body
    spec.write_bytes(body + b"\n" + (rest if b"mass" not in body else rest.split(b"\n")[0]))
    assert main(["run", "--controller", "open-loop", "--object", str(spec)]) == 2
    line = one_line_error(capsys.readouterr().err, "run")
    assert needle in line
    assert "\x1b" not in line


def test_an_object_file_that_is_a_directory_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "dir.toml").mkdir()
    argv = ["collect", "--trials", "1", "--out", str(tmp_path / "x.h5")]
    assert main([*argv, "--objects", str(tmp_path / "dir.toml")]) == 2
    assert "is a directory; an object file" in one_line_error(capsys.readouterr().err, "collect")


# ---------------------------------------------------------------- a second adversarial pass
def test_a_randomisation_file_that_is_a_fifo_or_empty_is_refused(tmp_path: Path) -> None:
    fifo = tmp_path / "ranges.toml"
    os.mkfifo(fifo)
    argv = [sys.executable, "-m", "slipmpc.cli", "collect", "--trials", "1", "--quiet"]
    argv += ["--out", str(tmp_path / "d.h5"), "--objects", "Domino", "--workers", "1"]
    # Before: blocked forever reading the FIFO.
    r = subprocess.run(
        [*argv, "--randomise", str(fifo)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2
    assert "is a FIFO; a randomisation file is a regular TOML file" in one_line_error(
        r.stderr, "collect"
    )
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    # Before: accepted as identity ranges, every trial marked randomised.
    r = subprocess.run([*argv, "--randomise", str(empty)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "names no range" in one_line_error(r.stderr, "collect")
    assert not (tmp_path / "d.h5").exists()


def test_an_output_that_is_an_input_or_another_output_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    obj = tmp_path / "tiny.toml"
    obj.write_text('name = "Tiny"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\n')
    before = obj.read_bytes()
    link = tmp_path / "link.json"
    link.symlink_to(obj)
    cases = [
        # the object file was replaced by the result JSON
        (["run", "--controller", "open-loop", "--object", str(obj), "--json", str(obj)], "run"),
        (["run", "--controller", "open-loop", "--object", str(obj), "--json", str(link)], "run"),
        # the JSON was lost under the figure
        ([*RUN, "--json", str(tmp_path / "a.png"), "--plot", str(tmp_path / "a.png")], "run"),
        # the new data set was replaced by its statistics
        (
            [
                *("collect", "--trials", "1", "--out", str(tmp_path / "c.h5")),
                *("--objects", "Domino", "--stats-json", str(tmp_path / "c.h5"), "--quiet"),
            ],
            "collect",
        ),
    ]
    for argv, command in cases:
        assert main(argv) == 2, argv
        assert "is the same file as" in one_line_error(capsys.readouterr().err, command)
    assert obj.read_bytes() == before
    assert not (tmp_path / "a.png").exists()
    assert not (tmp_path / "c.h5").exists()


def test_a_video_is_written_through_a_symlink_and_never_replaces_a_fifo(tmp_path: Path) -> None:
    from slipmpc.video import VideoError, check_video_path

    target = tmp_path / "target.gif"
    target.write_bytes(b"old")
    link = tmp_path / "link.gif"
    link.symlink_to(target)
    assert check_video_path(link) == target  # the writer renames onto the target, not the link
    fifo = tmp_path / "pipe.mp4"
    os.mkfifo(fifo)
    with pytest.raises(VideoError, match="is a FIFO; a video is written whole"):
        check_video_path(fifo)  # before: renamed over, the FIFO gone
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_gym_reset_options_are_typed() -> None:
    gym = pytest.importorskip("gymnasium")
    import slipmpc.gym  # noqa: F401  (registers the environments)

    env = gym.make("slipmpc/Carry-v0")
    # Before: True became 1 N and "5" 5 N; a list became the object "Domino" through str().
    for bad in (True, "5", [1, 2], float("nan"), -1.0):
        with pytest.raises(ValueError, match="grip_force must be a positive number"):
            env.reset(seed=0, options={"object": "Domino", "grip_force": bad})
    with pytest.raises(ValueError, match="catalogue name or an ObjectSpec"):
        env.reset(seed=0, options={"object": ["Domino"]})
    env.close()


def test_a_replay_beyond_the_sensor_range_is_refused_before_the_motion(tmp_path: Path) -> None:
    import h5py

    from slipmpc.data import collect
    from slipmpc.data.dataset import DatasetError
    from slipmpc.robot.tactile import ReplayTactile
    from slipmpc.sim.objects import get_object

    out = tmp_path / "one.h5"
    collect(trials=1, out=out, objects=[get_object("Domino")], seed=5, workers=1, progress=False)
    with h5py.File(out, "r+") as f:
        name = next(k for k in f if k.startswith("trial"))
        f[name]["tactile"][0, 0] = 1e30
    # Before: found by the controller seconds into a motion on the arm.
    with pytest.raises(DatasetError, match="beyond the ±1000 N a controller accepts"):
        ReplayTactile(out)
    with pytest.raises(DatasetError, match="is not a regular file"):
        ReplayTactile(tmp_path)
