"""CLI smoke tests: run (JSON keys), demo, experiment, delegation; bad arguments exit non-zero
with messages listing the valid choices."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from slipmpc.cli import main

SHORT = ["--start", "0.4,-0.3,0.3", "--goal", "0.35,-0.19,0.3"]


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from slipmpc.models import export_random

    out = tmp_path_factory.mktemp("tiny_models_cli")
    export_random(out, hidden=16, seed=5)
    return out


@pytest.mark.parametrize("controller", ["open-loop", "grip-force", "reactive-traj", "proactive"])
def test_run_writes_metrics_and_series(controller: str, models: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    png = tmp_path / "run.png"
    argv = ["run", "--controller", controller, "--object", "Cup-a-Soup", "--motion", "tm1"]
    argv += [*SHORT, "--seed", "2", "--json", str(out), "--plot", str(png)]
    assert main([*argv, "--models-dir", str(models)]) == 0
    d = json.loads(out.read_text())
    assert {"rts", "mor_deg", "drt", "rov", "et_ms"} <= set(d)
    assert d["controller"] == controller
    assert d["trial"]["motion"] == "TM-1"
    assert d["trial"]["object"] == "CupASoup"
    n = len(d["series"]["rotation_deg"])
    assert n > 5
    assert len(d["series"]["command"]) == n
    assert len(d["series"]["reference"][0]) == 6
    assert png.stat().st_size > 1000


def test_run_accepts_a_toml_object(models: Path, tmp_path: Path) -> None:
    toml = tmp_path / "tea.toml"
    toml.write_text('name = "Tea"\nsize = [0.08, 0.05, 0.15]\nmass = 0.25\n')
    out = tmp_path / "tea.json"
    argv = ["run", "--controller", "open-loop", "--object", str(toml), "--motion", "TM-1"]
    assert main([*argv, "--profile", "Quintic", *SHORT, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["trial"]["object"] == "Tea"


def test_demo_prints_a_table_and_saves_a_figure(
    models: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "demo.png"
    assert main(["demo", "--models-dir", str(models), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    for name in ("open-loop", "grip-force", "reactive-traj", "proactive"):
        assert name in text
    assert "RTS" in text
    assert png.stat().st_size > 1000


def test_experiment_reactive_vs_proactive_writes_json_md_png(models: Path, tmp_path: Path) -> None:
    argv = ["experiment", "reactive-vs-proactive", "--out", str(tmp_path), "--repeats", "1"]
    argv += ["--motions", "TM-2", "--profiles", "Quintic"]
    assert main([*argv, "--workers", "1", "--quiet", "--models-dir", str(models)]) == 0
    d = json.loads((tmp_path / "reactive_vs_proactive.json").read_text())
    assert set(d["aggregate"]) == {"open-loop", "reactive-traj", "proactive"}
    assert len(d["trials"]) == 3
    assert {(t["motion"], t["profile"]) for t in d["trials"]} == {("TM-2", "quintic")}
    assert "| Control |" in (tmp_path / "reactive_vs_proactive.md").read_text()
    assert (tmp_path / "reactive_vs_proactive.png").is_file()


def test_experiment_robustness_pairs_every_controller_on_the_same_draws(
    models: Path, tmp_path: Path
) -> None:
    argv = ["experiment", "robustness", "--out", str(tmp_path), "--repeats", "2"]
    assert main([*argv, "--workers", "1", "--quiet", "--models-dir", str(models)]) == 0
    d = json.loads((tmp_path / "robustness.json").read_text())
    assert d["draws"] == 2
    controllers = set(d["aggregate"])
    assert {"open-loop", "grip-force", "proactive"} <= controllers
    draws: dict[str, set[int]] = {}
    for t in d["trials"]:
        draws.setdefault(t["controller"], set()).add(t["seed"])
    assert all(v == {0, 1} for v in draws.values())  # every controller on every draw
    # The drawn objects are the same for every controller of a draw, and not catalogue objects.
    specs = {(t["seed"], json.dumps(t["object_spec"], sort_keys=True)) for t in d["trials"]}
    assert len(specs) == 2
    assert set(d["targets"]) == {"no_draw_worse_than_open_loop", "rts_at_most_half_of_open_loop"}
    assert "Paired differences" in (tmp_path / "robustness.md").read_text()
    assert (tmp_path / "robustness.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--controller", "pid", "--object", "Domino"], "valid controllers"),
        (["run", "--controller", "proactive", "--object", "Brick"], "valid names"),
        (
            ["run", "--controller", "open-loop", "--object", "Domino", "--motion", "TM-7"],
            "valid motions: TM-1, TM-2, TM-3",
        ),
        (
            ["run", "--controller", "open-loop", "--object", "Domino", "--profile", "sine"],
            "valid profiles",
        ),
        (
            ["run", "--controller", "open-loop", "--object", "Domino", "--start", "0.4,-0.3"],
            "x,y,z",
        ),
        (["run", "--controller", "open-loop", "--object", "Domino", "--goal", "a,b,c"], "x,y,z"),
        (["experiment", "table9", "--out", "/tmp/x"], "invalid choice"),
        (
            ["experiment", "tune", "--out", "/tmp/x", "--controllers", " , "],
            "--controllers names nothing",
        ),
        (
            ["experiment", "table1", "--out", "/tmp/x", "--motions", "TM-1,TM-9"],
            "valid motions: TM-1, TM-2, TM-3",
        ),
        (["experiment", "table1", "--out", "/tmp/x", "--profiles", "sine"], "valid profiles"),
        # Options an experiment has no use for were silently ignored.
        (
            ["experiment", "table2", "--out", "/tmp/x", "--motions", "TM-2"],
            "table2 takes no --motions: it runs TM-1 trapezoid",
        ),
        (
            ["experiment", "fig3", "--out", "/tmp/x", "--profiles", "quintic"],
            "fig3 takes no --profiles",
        ),
        (
            ["experiment", "fig3", "--out", "/tmp/x", "--objects", "Domino,Rice"],
            "fig3 shows one object, got --objects Domino,Rice",
        ),
        (
            ["experiment", "table2", "--out", "/tmp/x", "--objects", "mine.toml"],
            "experiment --objects takes catalogue names",
        ),
    ],
)
def test_bad_arguments_exit_nonzero_with_clear_messages(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse errors
        code = int(exc.code or 0)
    assert code != 0
    assert needle in capsys.readouterr().err


def test_a_file_in_the_way_of_an_output_is_a_clear_error_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "results"
    blocker.write_text("not a directory")
    # experiment found it after the whole run, and lost the results with a traceback.
    assert main(["experiment", "fig3", "--out", str(blocker)]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err
    # collect raised FileExistsError with a traceback.
    assert main(["collect", "--trials", "1", "--out", str(blocker / "x.h5"), "--quiet"]) == 2
    assert "slipmpc collect: error: cannot write" in (err := capsys.readouterr().err)
    assert "a file is in the way of its directory" in err


def test_missing_models_directory_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "--controller", "proactive", "--object", "Domino"]
    assert main([*argv, "--models-dir", str(tmp_path / "nope")]) != 0
    assert "does not exist" in capsys.readouterr().err


def test_experiment_with_missing_models_fails_fast_in_parallel(tmp_path: Path) -> None:
    # The workers fail while setting up; the command must say why and stop (a process pool
    # that restarts failing workers used to hang here forever). A subprocess with a timeout,
    # so that a regression fails instead of hanging the suite.
    argv = ["experiment", "table2", "--out", str(tmp_path / "out"), "--workers", "2"]
    r = subprocess.run(
        [sys.executable, "-m", "slipmpc.cli", *argv, "--models-dir", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("slipmpc experiment: error:")
    assert "does not exist" in last


@pytest.mark.slow
def test_ctrl_c_stops_a_parallel_experiment_at_once(tmp_path: Path) -> None:
    # Ctrl-C reaches the whole process group; the queued trials must not run before exit
    # (they did: an executor shut down without waiting ran every queued task at exit).
    argv = ["experiment", "table2", "--out", str(tmp_path / "out"), "--workers", "2"]

    def own_group_with_default_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # background shells ignore it
        os.setpgrp()

    p = subprocess.Popen(
        [sys.executable, "-m", "slipmpc.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=own_group_with_default_sigint,
    )
    time.sleep(5)  # trials are running (table2 takes ~60 s)
    os.killpg(p.pid, signal.SIGINT)
    t0 = time.monotonic()
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130
    assert err.strip().splitlines()[-1] == "slipmpc experiment: interrupted"
    # A behaviour check with a wide margin, not a speed target: the remaining ~100 trials
    # would take ~30 s; the two running ones take ~1 s.
    assert time.monotonic() - t0 < 15
    assert not (tmp_path / "out" / "table2.json").exists()


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().split(")")[-1].split()
        except OSError:
            continue  # ended while we looked
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.slow
def test_sigterm_stops_a_parallel_experiment_and_its_workers(tmp_path: Path) -> None:
    # `kill <pid>` (a job scheduler, a supervisor) reaches the parent only; without a handler
    # it died at once and left its workers running the queued trials, orphaned.
    argv = ["experiment", "table2", "--out", str(tmp_path / "out"), "--workers", "2"]
    p = subprocess.Popen(
        [sys.executable, "-m", "slipmpc.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(5)  # trials are running (table2 takes ~60 s)
    children = _children(p.pid)
    assert len(children) >= 2, "the workers did not start"
    try:
        p.terminate()
        t0 = time.monotonic()
        _, err = p.communicate(timeout=60)
        assert p.returncode == 143
        assert err.strip().splitlines()[-1] == "slipmpc experiment: terminated"
        # Behaviour, with a margin for a loaded machine: the queue would take ~55 s more.
        assert time.monotonic() - t0 < 30
        deadline = time.monotonic() + 10
        while any(Path(f"/proc/{c}").exists() for c in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [c for c in children if Path(f"/proc/{c}").exists()], "orphaned workers"
        assert not (tmp_path / "out" / "table2.json").exists()
    finally:  # a regression must not leave orphans running on the test machine
        for c in children:
            with contextlib.suppress(ProcessLookupError):
                os.kill(c, signal.SIGKILL)
        p.kill()


@pytest.mark.slow
def test_small_variant_runs_and_its_absence_is_a_clear_error(
    models: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from slipmpc.models import export_random

    argv = ["run", "--controller", "proactive", "--object", "Domino", *SHORT]
    assert main([*argv, "--models-dir", str(models), "--variant", "small"]) != 0
    assert "actp_encode_small.onnx" in capsys.readouterr().err
    both = tmp_path / "both"
    export_random(both, hidden=16, seed=5)
    export_random(both, hidden=8, seed=6, variant="small")
    out = tmp_path / "small.json"
    argv += ["--json", str(out), "--models-dir", str(both), "--variant", "small"]
    assert main(argv) == 0
    assert json.loads(out.read_text())["rts"] >= 0


def test_int8_precision_runs_on_shipped_models_and_its_absence_is_a_clear_error(
    models: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "--controller", "proactive", "--object", "Domino", *SHORT]
    assert main([*argv, "--models-dir", str(models), "--precision", "int8"]) != 0
    assert "slipmpc quantize" in capsys.readouterr().err
    out = tmp_path / "int8.json"
    assert main([*argv, "--precision", "int8", "--json", str(out)]) == 0  # shipped models
    data = json.loads(out.read_text())
    assert data["rts"] >= 0
    # The shipped models' default scores plans with the slip ensemble's int8 graph.
    assert data["config"]["models"][-1].endswith("actp_rollout_slip_ensemble_int8.onnx")
    assert main([*argv, "--precision", "int8", "--no-ensemble", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["config"]["models"][-1].endswith("actp_rollout_slip_int8.onnx")
    assert (
        main(["run", "--controller", "grip-force", "--object", "Domino", "--no-ensemble", *SHORT])
        != 0
    )
    assert "--no-ensemble is for the proactive controller" in capsys.readouterr().err


def test_delegated_commands_report_bad_input_without_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["quantize", "--models", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("slipmpc quantize: error:")
    assert "actp.onnx' does not exist" in err
    assert main(["export", "--run", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "slipmpc export: error:" in capsys.readouterr().err


@pytest.mark.slow
def test_console_help_and_delegated_help() -> None:
    for sub in ("demo", "run", "experiment", "train", "export", "evaluate-models", "quantize"):
        r = subprocess.run(
            [sys.executable, "-m", "slipmpc.cli", sub, "--help"],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode == 0, (sub, r.stderr)
        assert "usage: slipmpc" in r.stdout


def test_training_commands_without_torch_say_which_extra_to_install(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # The runtime wheel has no torch: a raw ImportError traceback before.
    import builtins

    real_import = builtins.__import__

    def no_torch(name: str, *args: object, **kwargs: object) -> object:
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError("No module named 'torch'", name="torch")
        return real_import(name, *args, **kwargs)

    for mod in [m for m in sys.modules if m == "slipmpc.models" or m.startswith("slipmpc.models.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setattr(builtins, "__import__", no_torch)
    assert main(["export", "--help"]) == 2
    err = capsys.readouterr().err
    assert "slipmpc export: error: this command needs torch" in err
    assert "pip install 'slipmpc[train]'" in err
