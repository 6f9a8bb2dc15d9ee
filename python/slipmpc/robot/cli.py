"""``slipmpc robot``: one trial through the robot loop, on the MuJoCo world, franky-sim or a
Franka. :func:`register` adds the subcommand to the CLI's parser; :func:`run_command` is its
handler. Argument errors raise ValueError (the CLI prints one line and exits 2); a run that
ends in an error, a refused command or a timeout exits 1, Ctrl-C 130, SIGTERM 143, after the
safe stop and after writing the result file.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

BACKENDS: tuple[str, ...] = ("mujoco", "franky-sim", "franky")
EXIT: dict[str, int] = {
    "completed": 0,
    "done": 3,  # ran to its end without the object at the goal: a script must see it
    "error": 1,
    "limit": 1,
    "timeout": 1,
    "interrupted": 130,
    "terminated": 143,
}


def _trial(text: str) -> str | int:
    return int(text) if text.isdigit() else text


def register(sub: Any) -> None:
    """Add ``robot`` to the CLI's subparsers ``sub``."""
    from slipmpc.arguments import file_path, path, position, unit_interval  # the main CLI's
    from slipmpc.control.factory import CONTROLLERS, EXTRA_CONTROLLERS
    from slipmpc.model_files import DEFAULT_VARIANT, PRECISIONS, VARIANTS

    p = sub.add_parser(
        "robot",
        help="one trial through the robot loop (MuJoCo world, franky-sim or a Franka)",
        description="Run one built-in trial through the 20 Hz robot loop: the MuJoCo world "
        "(the runner's trial, lock-step or --paced), franky-sim (started on a free loopback "
        "address for the run) or a Franka at --host through franky. The franky backends take "
        "their tactile frames from a recorded trial (--tactile-replay). Prints the timing "
        "(period jitter, overruns, controller time, command latency) and how the run stopped; "
        "every run ends in a safe stop. See docs/robot.md.",
    )
    p.add_argument("--backend", choices=BACKENDS, default="mujoco", help=" | ".join(BACKENDS))
    p.add_argument(
        "--controller",
        default="open-loop",
        help=f"one of {', '.join((*CONTROLLERS, *EXTRA_CONTROLLERS))}",
    )
    p.add_argument("--object", default="Domino", help="catalogue object (default Domino)")
    p.add_argument("--motion", default="TM-1", help="TM-1 | TM-2 | TM-3 (default TM-1)")
    p.add_argument("--profile", default="trapezoid", help="trapezoid | cubic | quintic")
    p.add_argument("--start", type=position, default=None, help="TCP start x,y,z in m")
    p.add_argument("--goal", type=position, default=None, help="TCP goal x,y,z in m")
    p.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    p.add_argument("--paced", action="store_true", help="mujoco: run on the wall clock at 20 Hz")
    p.add_argument("--host", default=None, help="franky: the arm's FCI address")
    p.add_argument(
        "--tactile-replay", type=Path, default=None, help="franky backends: a data set file"
    )
    p.add_argument(
        "--tactile-trial",
        type=_trial,
        default=None,
        help="its trial: name or position (default 0)",
    )
    p.add_argument(
        "--dynamics-factor",
        type=unit_interval,
        default=None,
        help="franky's relative dynamics factor (0, 1] (default 0.5)",
    )
    p.add_argument(
        "--require-realtime",
        action="store_true",
        help="franky: refuse to run without a real-time kernel (libfranka's Enforce; for a real "
        "arm on a PREEMPT_RT kernel; default: Ignore, for franky-sim and development PCs)",
    )
    p.add_argument(
        "--no-move-to-start",
        action="store_true",
        help="franky backends: start where the arm is (default: move to the trial's start)",
    )
    p.add_argument(
        "--extra-time",
        type=float,
        default=0.0,
        help="s added to the trial's time limit (franky-sim runs slower than the wall clock on "
        "a loaded machine, so the arm needs longer to reach the goal; default 0)",
    )
    p.add_argument("--json", type=file_path, default=None, help="write the result (JSON) here")
    p.add_argument("--models-dir", type=path, default=None, help="ONNX models (default shipped)")
    p.add_argument("--variant", choices=VARIANTS, default=DEFAULT_VARIANT, help="model size")
    p.add_argument(
        "--precision",
        choices=PRECISIONS,
        default=None,
        help="rollout graph (default: int8 where the models ship it, else fp32, as `run`)",
    )
    p.add_argument(
        "--ensemble",
        action=argparse.BooleanOptionalAction,
        help="proactive: score plans with the slip ensemble's bound (default where the models "
        "ship it) or, with --no-ensemble, the single classifier, as `run`",
    )
    p.set_defaults(handler=run_command)


def _refuse_options_of_other_backends(args: argparse.Namespace) -> None:
    """An option the chosen backend would ignore is an error, not a silent no-op."""
    franky_only = {
        "--tactile-trial": args.tactile_trial is not None,
        "--dynamics-factor": args.dynamics_factor is not None,
        "--require-realtime": args.require_realtime,
        "--no-move-to-start": args.no_move_to_start,
    }
    if args.backend == "mujoco":
        given = [name for name, set_ in franky_only.items() if set_]
        if given:
            raise ValueError(
                f"{', '.join(given)}: for the franky backends (franky, franky-sim), not mujoco"
            )
    elif args.paced:
        raise ValueError(
            f"--paced is for the mujoco backend; {args.backend} runs on the wall clock anyway"
        )


def _replay_notes(replay: Any, object_name: str, steps: int, dt: float) -> list[str]:
    """What a replayed trial does not match in the run it feeds (it is replayed anyway: the
    frames only exercise the loop)."""
    import numpy as np

    from slipmpc.sim.objects import canonical_name

    rec = replay.trial
    notes = []
    if canonical_name(rec.object) != canonical_name(object_name):
        notes.append(f"the replayed trial carried {rec.object}, this run {object_name}")
    if len(replay.frames) < steps:
        notes.append(
            f"the replay holds {len(replay.frames)} frames, fewer than the plan's {steps} "
            "steps: its last frame is held after them"
        )
    period = float(np.median(np.diff(rec.time))) if len(rec.time) > 1 else dt
    if abs(period - dt) > 0.01 * dt:
        notes.append(
            f"the replay was recorded every {period * 1e3:.1f} ms, the run steps every "
            f"{dt * 1e3:.0f} ms"
        )
    return notes


def run_command(args: argparse.Namespace) -> int:
    """The ``robot`` subcommand (see :func:`register`)."""
    from slipmpc.arguments import check_proactive_flags
    from slipmpc.control.baselines import SlipDetector
    from slipmpc.control.factory import ControllerSettings, check_controller, make_controller
    from slipmpc.eval.runner import TrialSpec, motion_label
    from slipmpc.model_files import DEFAULT_VARIANT
    from slipmpc.sim.trajectories import DEFAULT_GOAL, DEFAULT_START

    from .loop import LoopResult, RobotLoop
    from .trials import trial_task

    name = check_controller(args.controller)
    if args.object.strip().lower().endswith(".toml"):
        raise ValueError(
            f"--object takes a catalogue object's name here, not a file ({args.object!r}); "
            "`slipmpc run --object FILE.toml` carries user objects in the simulation"
        )
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")
    spec = TrialSpec(
        args.object,
        args.motion,
        args.profile,
        start=args.start or DEFAULT_START,
        goal=args.goal or DEFAULT_GOAL,
        seed=args.seed,
    )
    spec.object_spec  # noqa: B018  (an unknown object: ValueError listing the valid ones)
    task = trial_task(spec)
    if not (math.isfinite(args.extra_time) and 0.0 <= args.extra_time <= 600.0):
        raise ValueError(f"--extra-time must be 0..600 s, got {args.extra_time}")
    if args.extra_time:
        task = replace(task, max_steps=task.steps + round(args.extra_time / task.dt))
    if args.backend != "mujoco" and args.tactile_replay is None:
        raise ValueError(
            f"the {args.backend} backend needs tactile frames: --tactile-replay FILE (a data set "
            "from `slipmpc collect`); a uSkin needs a driver adapter (docs/robot.md)"
        )
    if args.backend == "franky" and not args.host:
        raise ValueError("--backend franky needs --host (the arm's FCI address)")
    if args.backend == "mujoco" and args.tactile_replay is not None:
        raise ValueError(
            "--tactile-replay is for the franky backends; the mujoco backend reads its own pads"
        )
    if args.backend != "franky" and args.host:
        raise ValueError(f"--host is for --backend franky, not {args.backend}")
    _refuse_options_of_other_backends(args)
    if name == "open-loop" and (
        args.models_dir is not None or args.variant != DEFAULT_VARIANT or args.precision
    ):
        raise ValueError(
            "--models-dir, --variant and --precision choose the learned models, which open-loop "
            "does not use (nor its slip monitor); drop them or pick a controller that uses models"
        )
    check_proactive_flags(args.ensemble, args.precision, name)
    if args.backend != "mujoco" and name.startswith("grip-force"):  # before a server starts
        raise ValueError(
            f"the {name} controller needs the 'mhz2' gripper, which the {args.backend} backend "
            "does not drive (it drives the Franka Hand); pick a trajectory controller"
        )
    tactile = None
    if args.backend != "mujoco":  # the replay file, checked before the models load
        from .tactile import ReplayTactile

        trial = 0 if args.tactile_trial is None else args.tactile_trial
        tactile = ReplayTactile(args.tactile_replay, trial)
        for note in _replay_notes(tactile, spec.object_name, len(task.reference), task.dt):
            print(f"note: {note}", file=sys.stderr)
    models = None if args.models_dir is None else str(args.models_dir)
    settings = ControllerSettings(
        models_dir=models,
        variant=args.variant,
        precision=args.precision,
        ensemble=args.ensemble,
        threads=1,
    )
    controller = make_controller(name, settings)
    monitor = None if name == "open-loop" else SlipDetector(models, 1, args.variant)

    res: LoopResult
    where = args.backend
    print(f"running {name} on {args.backend} (Ctrl-C stops it safely)", file=sys.stderr, flush=True)
    if args.backend == "mujoco":
        from .mujoco_backend import MujocoBackend

        res = RobotLoop(MujocoBackend(spec, paced=args.paced), monitor=monitor).run(
            controller, task
        )
    else:
        from .franky_backend import FrankyBackend, FrankyConfig
        from .franky_sim import FrankySimServer

        assert tactile is not None
        cfg = FrankyConfig(
            dynamics_factor=(
                FrankyConfig.dynamics_factor
                if args.dynamics_factor is None
                else args.dynamics_factor
            ),
            start_position=None if args.no_move_to_start else spec.start,
            ignore_realtime=not args.require_realtime,
        )
        from .franky_backend import FrankyError
        from .franky_sim import FrankySimError

        server = FrankySimServer() if args.backend == "franky-sim" else None
        try:
            host = server.start() if server is not None else str(args.host)
            where = f"{args.backend} at {host}"
            backend = FrankyBackend(host, tactile, cfg)
            try:
                res = RobotLoop(backend, monitor=monitor).run(controller, task)
            finally:
                backend.close()
        except (FrankyError, FrankySimError) as exc:
            # The arm, its connection or the server failed before the trial (a connect, the
            # move to the start): a run-time error, not a bad argument; no trial to report.
            print(f"slipmpc robot: error: {exc}", file=sys.stderr)
            return EXIT["error"]
        finally:
            if server is not None:
                server.stop()
    s = res.summary()
    print(
        f"{name} on {spec.object_name}, {motion_label(spec.motion)} {spec.profile}, {where}: "
        f"{res.stop.reason} after {res.steps} steps"
        + (f", at the goal after {res.completion_s:.2f} s" if res.completed else "")
        + (f", RTS {s['rts']}, MOR {s['mor_deg']:.2f} deg" if s["rts"] is not None else "")
    )
    print(f"timing: {res.timing.line()}")
    stop = res.stop
    print(
        f"safe stop: {len(stop.ramp)} steps to rest within ±{stop.bounds.upper[0]:g} m/s, "
        f"±{stop.bounds.upper[3]:.3g} rad/s per step ({stop.bounds.source} bounds), "
        + ("settled" if stop.completed else "NOT settled")
        + (f"; {stop.message}" if stop.message else "")
    )
    if args.json is not None:
        res.save(args.json)
        print(f"wrote {args.json}", file=sys.stderr)
    return EXIT[stop.reason]


__all__ = ["BACKENDS", "register", "run_command"]
