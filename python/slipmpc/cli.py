"""Command line interface: ``slipmpc <command> …`` (also ``python -m slipmpc.cli``).

Each subcommand is one ``_cmd_*`` function registered in :func:`build_parser`; add new
ones the same way. Errors in the arguments are reported on stderr with exit status 2, a run
interrupted by Ctrl-C with status 130; SIGTERM (``kill``, a job scheduler) stops a run the
same way, workers included, with status 143.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from slipmpc.arguments import (
    file_path,
    join_negative_positions,
    name_list,
    nonneg_int,
    position,
    positive_int,
)
from slipmpc.arguments import path as arg_path
from slipmpc.contract import SLIP_THRESHOLD_DEG
from slipmpc.model_files import DEFAULT_VARIANT, PRECISIONS, VARIANTS
from slipmpc.result_files import write_json

if TYPE_CHECKING:
    from slipmpc.control.factory import ControllerSettings
    from slipmpc.eval.parallel import Backend
    from slipmpc.sim.objects import ObjectSpec
    from slipmpc.sim.randomise import Randomisation

Handler = Callable[[argparse.Namespace], int]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it stops as on Ctrl-C: queued work
    cancelled, workers stopped, earlier results left as they were (``collect`` also keeps its
    finished trials for a resume; an experiment's trials are lost with it)."""


def _stdout_closed() -> bool:
    """Whether the reader of stdout has gone (a pipe closed by ``head``): the pipe then reports
    an error condition to poll."""
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), 0)  # errors and hang-ups are always reported
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (OSError, ValueError, AttributeError):  # no file descriptor, or no poll()
        return False


def _interrupt_status(exc: KeyboardInterrupt) -> int:
    return 128 + (signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)


@contextmanager
def _sigterm_raises() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread can take signals
        return

    def raise_terminated(signum: int, frame: object) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


_OUTPUT_FILES = (
    ("json", "--json", False),
    ("plot", "--plot", True),
    ("stats_json", "--stats-json", False),
)
"""Output-file options of any subcommand (attribute, flag, is a figure), checked before the work."""


def _check_outputs(args: argparse.Namespace) -> None:
    """Fail at once on an output file that cannot be written, or that is the same file as
    another output or an input, not after the work."""
    from slipmpc.result_files import check_distinct, check_output

    outputs: list[tuple[str, Path]] = []
    checked: list[tuple[str, Path, bool]] = []
    for attr, flag, figure in _OUTPUT_FILES:
        if getattr(args, attr, None) is not None:
            checked.append((flag, Path(getattr(args, attr)), figure))
            outputs.append((flag, Path(getattr(args, attr))))
    if getattr(args, "video", None) is not None:
        outputs.append(("--video", Path(args.video)))
    out = getattr(args, "out", None)
    if out is not None and Path(out).suffix.lower() in (".h5", ".hdf5"):  # collect's data set
        outputs.append(("--out", Path(out)))
    inputs: list[tuple[str, Path]] = []
    if getattr(args, "tactile_replay", None) is not None:
        inputs.append(("--tactile-replay", Path(args.tactile_replay)))
    for attr, flag in (
        ("object", "--object"),
        ("objects", "--objects"),
        ("randomise", "--randomise"),
    ):
        value = getattr(args, attr, None)
        if isinstance(value, str) and value.lower().endswith(".toml"):
            inputs.append((flag, Path(value)))
    check_distinct(outputs, inputs)  # first: "the same file as the input" says the most
    for flag, path, figure in checked:
        check_output(path, flag, figure=figure)


def _cmd_collect(args: argparse.Namespace) -> int:
    """Run open-loop trials and write them to one HDF5 file."""
    from slipmpc.data.collect import collect, parts_dir
    from slipmpc.sim.objects import resolve_objects

    objects = resolve_objects(args.objects)
    randomise, backend = _sweep(args)
    try:
        res = collect(
            trials=args.trials,
            out=args.out,
            objects=objects,
            seed=args.seed,
            workers=args.workers,
            progress=not args.quiet,
            randomise=randomise,
            backend=backend,
        )
    except KeyboardInterrupt as exc:
        parts = parts_dir(args.out)
        if any(parts.glob("trial_*.h5")):
            kept = f"finished trials are kept in {parts}; rerun the same command to resume"
        elif not parts.exists() and Path(args.out).is_file():
            kept = f"{args.out} holds every trial written (nothing is left to merge)"
        else:
            kept = "no trial had finished, nothing was written"
        print(f"\ninterrupted: {kept}", file=sys.stderr)
        return _interrupt_status(exc)
    print(
        f"{res.path}: {res.n_trials} trials ({res.n_new} new) in {res.wall_time:.1f} s",
        file=sys.stderr,
    )
    width = max(len(k) for k in res.stats)
    print(f"{'object':<{width}}  trials  steps  slip-steps  slip-trials  dropped  max|rot|(deg)")
    for name, s in res.stats.items():
        print(
            f"{name:<{width}}  {s['trials']:6.0f}  {s['steps']:5.0f}  {s['slip_step_share']:10.1%}"
            f"  {s['slip_trial_share']:11.1%}  {s['dropped_share']:7.1%}"
            f"  {s['mean_max_rotation_deg']:13.1f}"
        )
    if args.stats_json is not None:
        payload = {"path": str(res.path), "wall_time_s": res.wall_time, "stats": res.stats}
        write_json(args.stats_json, payload)
    return 0


def _add_sweep_options(p: argparse.ArgumentParser) -> None:
    """--randomise, --randomise-seed, --backend, --ray-address (collect, experiment)."""
    p.add_argument(
        "--randomise",
        metavar="RANGES",
        default=None,
        help="domain randomisation of each trial's world: name=low:high,... (size, mass, "
        "friction, safe_force: factors; com_x, com_z: m; gain: factor; drift: N/s; "
        "latency: s), 'default', or a .toml file (docs/simulation.md)",
    )
    p.add_argument("--randomise-seed", type=nonneg_int, default=None, help="its seed (0)")
    p.add_argument(
        "--backend",
        choices=("process", "ray"),
        default="process",
        help="where the workers run: processes here (default) or Ray (slipmpc[ray])",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="Ray cluster to join (host:port, auto); default: start a local one",
    )


def _sweep(args: argparse.Namespace) -> tuple[Randomisation | None, Backend]:
    from slipmpc.eval.parallel import Backend
    from slipmpc.sim.randomise import Randomisation

    if args.randomise is None and args.randomise_seed is not None:
        raise ValueError("--randomise-seed needs --randomise")
    r = None if args.randomise is None else Randomisation.parse(args.randomise, args.randomise_seed)
    return r, Backend(args.backend, args.ray_address)


def _resolve_object(text: str) -> ObjectSpec:
    """A catalogue name or a ``.toml`` file holding one user object."""
    from slipmpc.sim.objects import get_object, load_objects_toml

    if text.lower().endswith(".toml"):
        objs = load_objects_toml(text)
        if len(objs) != 1:
            raise ValueError(
                f"{text} holds {len(objs)} objects ({[o.name for o in objs]}); "
                "--object takes one: put it alone in the file"
            )
        return objs[0]
    if text.strip().lower() in ("train", "test", "all"):
        raise ValueError(
            f"--object takes one object, a catalogue name or a .toml file of one, not the set "
            f"{text!r}"
        )
    try:
        return get_object(text)
    except ValueError as exc:  # --object also takes a file
        raise ValueError(f"{exc} (or a .toml file holding one object)") from None


def _settings(args: argparse.Namespace) -> ControllerSettings:
    from slipmpc.control.factory import ControllerSettings

    models = None if args.models_dir is None else str(args.models_dir)
    return ControllerSettings(
        models_dir=models,
        variant=args.variant,
        precision=args.precision,
        ensemble=args.ensemble,
        threads=1,
    )


def _cmd_run(args: argparse.Namespace) -> int:
    """One closed-loop trial with one controller."""
    from slipmpc.arguments import check_proactive_flags
    from slipmpc.control.baselines import SlipDetector
    from slipmpc.control.factory import check_controller, make_controller
    from slipmpc.eval.runner import TrialSpec, motion_label, run_trial
    from slipmpc.sim.env import SlipEnv
    from slipmpc.sim.trajectories import DEFAULT_GOAL, DEFAULT_START

    name = check_controller(args.controller)
    check_proactive_flags(args.ensemble, args.precision, name)
    if args.tactile and args.json is None:
        raise ValueError("--tactile adds the tactile frames to the --json file; give --json FILE")
    if args.video is not None:  # checked before anything runs
        from slipmpc.video import check_video_path

        check_video_path(args.video)
    obj = _resolve_object(args.object)
    spec = TrialSpec(
        obj,
        args.motion,
        args.profile,
        start=args.start or DEFAULT_START,
        goal=args.goal or DEFAULT_GOAL,
        seed=args.seed,
    )
    settings = _settings(args)
    controller = make_controller(name, settings)
    try:  # the monitor logs slip on the current frames; open loop runs without models too
        monitor: SlipDetector | None = SlipDetector(
            settings.models_dir, settings.threads, settings.variant
        )
    except (ValueError, FileNotFoundError):
        if name != "open-loop" or args.models_dir is not None:  # a directory asked for is used
            raise
        monitor = None
    if args.video is None:
        log = run_trial(SlipEnv(), controller, spec, monitor)
    else:
        from slipmpc.eval.runner import trial_title
        from slipmpc.video import TrialRecorder, written

        replaces = args.video.exists()
        with TrialRecorder(args.video, title=trial_title(name, spec)) as rec:
            log = run_trial(SlipEnv(), controller, spec, monitor, on_step=rec)
        print(written(args.video, rec.frames, replaces), file=sys.stderr)
    m = log.metrics
    print(
        f"{name} on {spec.object_name}, {motion_label(spec.motion)} {spec.profile}: RTS {m.rts}, "
        f"MOR {m.mor_deg:.2f} deg, DRT {m.drt:.3f}, ROV {m.rov:.4f}, ET {m.et_ms:.2f} ms"
        + (", object DROPPED" if m.dropped else "")
        + (", object CRUSHED" if m.crushed else "")
        + (f", motion ABORTED: {m.fault}" if m.fault else "")
    )
    if abs(log.grasp_turn_deg) > SLIP_THRESHOLD_DEG:
        print(
            f"warning: {spec.object_name} turned {log.grasp_turn_deg:+.1f} deg in the hand while "
            f"it was grasped and lifted, past the {SLIP_THRESHOLD_DEG:g} deg that count as slip, "
            "before the motion started; RTS and MOR count from the motion's start (the gentle "
            "grasp is set by the object's weight, not by the torque of a centre of mass off the "
            "pads' centre)",
            file=sys.stderr,
        )
    if args.json is not None:
        write_json(args.json, log.to_json(tactile=args.tactile))
        print(f"wrote {args.json}", file=sys.stderr)
    if args.plot is not None:
        from slipmpc.eval.plots import plot_trial

        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_trial(log, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    """Each controller carries one test object (default: Domino on TM-3 cubic, where it slips in
    open loop)."""
    from slipmpc.eval.demo import metrics_table, run_demo, save_demo_plot
    from slipmpc.eval.runner import TrialSpec, motion_label

    obj = _resolve_object(args.object)
    spec = TrialSpec(obj, args.motion, args.profile, seed=args.seed)
    logs, wall = run_demo(_settings(args), spec)
    what = f"{motion_label(spec.motion)} {spec.profile}"
    print(f"{spec.object_name} carried on {what} by each controller ({wall:.1f} s):\n")
    print(metrics_table(logs))
    if args.json is not None:  # first: a figure that fails to write keeps the numbers
        write_json(args.json, {log.controller: log.to_json() for log in logs})
    path = save_demo_plot(logs, args.plot)
    print(f"\nfigure: {path}")
    if args.json is not None:
        print(f"json: {args.json}")
    return 0


def _cmd_experiment(args: argparse.Namespace) -> int:
    """One of the paper's experiments."""
    from dataclasses import replace

    from slipmpc.eval.experiments import ExperimentConfig, run_experiment

    settings = _settings(args)
    randomise, backend = _sweep(args)
    cfg = ExperimentConfig(
        out=args.out,
        settings=settings,
        workers=args.workers,
        repeats=args.repeats,
        progress=not args.quiet,
        videos=args.videos,
        randomise=randomise,
        backend=backend,
    )
    if args.objects is not None:
        from slipmpc.sim.objects import resolve_objects

        if any(item.strip().lower().endswith(".toml") for item in args.objects.split(",")):
            # The workers build objects from catalogue names; a user object would be unknown.
            raise ValueError(
                "experiment --objects takes catalogue names and sets (train, test, all); "
                "run user objects from a .toml file with `slipmpc run --object FILE`"
            )
        cfg = replace(cfg, objects=tuple(o.name for o in resolve_objects(args.objects)))
    if args.motions is not None or args.profiles is not None:
        from slipmpc.eval.runner import normalise_motion, normalise_profile

        def names(
            text: str | None, flag: str, check: Callable[[str], str]
        ) -> tuple[str, ...] | None:
            if text is None:
                return None
            chosen = tuple(check(t) for t in name_list(text, flag))
            twice = sorted({c for c in chosen if chosen.count(c) > 1})
            if twice:  # a table would list its rows twice and count its trials double
                raise ValueError(f"{flag} names {', '.join(twice)} more than once in {text!r}")
            return chosen

        cfg = replace(
            cfg,
            motions=names(args.motions, "--motions", normalise_motion),
            profiles=names(args.profiles, "--profiles", normalise_profile),
        )
    if args.controllers is not None:
        from slipmpc.control.factory import check_controller

        if args.name != "tune":
            raise ValueError(
                "--controllers chooses the grids of `experiment tune`; the tables run "
                "every controller"
            )
        chosen = tuple(check_controller(c) for c in name_list(args.controllers, "--controllers"))
        cfg = replace(cfg, controllers=chosen)
    if args.videos:
        from slipmpc.eval.videos import VIDEO_DIR

        if any((args.out / VIDEO_DIR).glob("*.mp4")):  # never replaced without a word
            print(
                f"earlier videos in {args.out / VIDEO_DIR} of the trials this run renders are "
                "replaced; the others are kept",
                file=sys.stderr,
            )
    stem = args.name.replace("-", "_")
    earlier = [
        f"{stem}{ext}" for ext in (".json", ".md", ".png") if (args.out / f"{stem}{ext}").exists()
    ]
    if earlier:  # replaced only when the run completes, but never without a word
        print(
            f"{', '.join(earlier)} in {args.out} will be replaced by this run's results",
            file=sys.stderr,
        )
    payload = run_experiment(args.name, cfg)
    md = args.out / f"{stem}.md"
    if md.is_file():
        print(md.read_text())
    print(f"results in {args.out} ({payload.get('wall_time_s', 0):.0f} s)", file=sys.stderr)
    return 0


def _cmd_sim_check(args: argparse.Namespace) -> int:
    """Validate the simulated world: incipient slip, tracking, gripper, speed."""
    import json

    from slipmpc.result_files import check_output_dir
    from slipmpc.sim.check import run
    from slipmpc.sim.objects import resolve_objects

    check_output_dir(args.out, "--out")
    res = run(args.out, resolve_objects(args.objects), progress=not args.quiet)
    print(json.dumps(res["summary"], indent=1))
    print(f"results in {args.out}", file=sys.stderr)
    return 0


DELEGATED: dict[str, str] = {
    "train": "train_main",
    "export": "export_main",
    "evaluate-models": "evaluate_main",
    "quantize": "quantize_main",
    "train-ensemble": "train_ensemble_main",
}
"""Subcommands handed to :mod:`slipmpc.models` entry points with the rest of argv."""


def _delegate(entry: str) -> Handler:
    def handler(args: argparse.Namespace) -> int:
        import slipmpc.models as models

        try:  # the entry points import torch when they run
            return int(getattr(models, entry)(list(args.rest)) or 0)
        except ModuleNotFoundError as exc:
            if exc.name not in ("torch", "onnx"):
                raise
            # A ValueError: reported as one line, exit 2, like other bad set-ups.
            raise ValueError(
                f"this command needs {exc.name}, which the runtime package leaves out: "
                "pip install 'slipmpc[train]'"
            ) from exc

    return handler


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    ap = argparse.ArgumentParser(
        prog="slipmpc",
        description="Proactive slip control by trajectory modulation: simulation, data, "
        "models and controllers.",
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "collect",
        help="collect open-loop trials into an HDF5 data set",
        description="Run randomised open-loop trials (trapezoid and smooth random motions) in "
        "the MuJoCo world and write one HDF5 file, one group per trial. Interrupted runs "
        "resume when the same command is run again.",
    )
    p.add_argument("--trials", type=positive_int, required=True, help="number of trials")
    p.add_argument("--out", type=arg_path, required=True, help="output file (.h5)")
    p.add_argument(
        "--objects",
        default="train",
        help="train | test | all | comma-separated object names | a .toml file of user "
        "objects (default: train)",
    )
    p.add_argument("--seed", type=nonneg_int, default=0, help="collection seed (default 0)")
    p.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="parallel processes (default: number of cores)",
    )
    p.add_argument("--stats-json", type=file_path, default=None, help="also write statistics here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_sweep_options(p)
    p.set_defaults(handler=_cmd_collect)

    from slipmpc.control.factory import CONTROLLERS, EXTRA_CONTROLLERS
    from slipmpc.eval.experiments import EXPERIMENTS

    models_help = "directory of the ONNX models (default: the shipped ones)"
    variant_help = "model size: paper (hidden 200, default) or small (hidden 64, *_small.onnx)"
    video_help = (
        "render the trial into this .mp4 (needs slipmpc[video]) or .gif: 640x480, one frame "
        "per control step (20 fps), the pads' fields and predicted slip drawn over it"
    )
    precision_help = (
        "proactive rollout graph: int8 (actp_rollout_slip*_int8.onnx, 1.3-2x faster) or fp32; "
        "default int8 where the variant ships it (paper), else fp32"
    )
    ensemble_help = (
        "proactive: score plans with the slip ensemble's bound mean + k*std "
        "(actp_rollout_slip_ensemble*.onnx; the default where the models ship it, the "
        "paper-size ones) or, with --no-ensemble, the single classifier"
    )

    p = sub.add_parser(
        "demo",
        help="carry a test object with each controller (default: one that slips in open loop)",
        description="Carry one test object with each of the four controllers "
        f"({', '.join(CONTROLLERS)}), print the metrics and save a figure. The default, Domino "
        "on TM-3 with the cubic profile, slips in open loop.",
    )
    p.add_argument("--object", default="Domino", help="object name or .toml (default Domino)")
    p.add_argument("--motion", default="TM-3", help="TM-1 | TM-2 | TM-3 (default TM-3)")
    p.add_argument("--profile", default="cubic", help="velocity profile (default cubic)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="sensor-noise seed (default 0)")
    p.add_argument("--plot", type=file_path, default=Path("slipmpc_demo.png"), help="figure path")
    p.add_argument("--json", type=file_path, default=None, help="also write all logs as JSON here")
    p.add_argument("--models-dir", type=arg_path, default=None, help=models_help)
    p.add_argument("--variant", choices=VARIANTS, default=DEFAULT_VARIANT, help=variant_help)
    p.add_argument("--precision", choices=PRECISIONS, default=None, help=precision_help)
    p.add_argument("--ensemble", action=argparse.BooleanOptionalAction, help=ensemble_help)
    p.set_defaults(handler=_cmd_demo)

    p = sub.add_parser(
        "run",
        help="one closed-loop trial with one controller",
        description="Carry one object along one reference motion with one controller; print "
        "RTS, MOR, DRT, ROV and ET, optionally write the time series (JSON) and a figure.",
    )
    p.add_argument(
        "--controller",
        required=True,
        help=f"one of {', '.join((*CONTROLLERS, *EXTRA_CONTROLLERS))}",
    )
    p.add_argument("--object", required=True, help="catalogue name or a .toml file (one object)")
    p.add_argument("--motion", default="TM-1", help="TM-1 | TM-2 | TM-3 (or tm1...; default TM-1)")
    p.add_argument(
        "--profile", default="trapezoid", help="trapezoid | cubic | quintic (default trapezoid)"
    )
    p.add_argument("--start", type=position, default=None, help="TCP start x,y,z in m")
    p.add_argument("--goal", type=position, default=None, help="TCP goal x,y,z in m")
    p.add_argument("--seed", type=nonneg_int, default=0, help="sensor-noise seed (default 0)")
    p.add_argument("--json", type=file_path, default=None, help="write metrics + series here")
    p.add_argument("--tactile", action="store_true", help="include the tactile frames in JSON")
    p.add_argument("--plot", type=file_path, default=None, help="save a figure of the trial here")
    p.add_argument("--video", type=file_path, default=None, help=video_help)
    p.add_argument("--models-dir", type=arg_path, default=None, help=models_help)
    p.add_argument("--variant", choices=VARIANTS, default=DEFAULT_VARIANT, help=variant_help)
    p.add_argument("--precision", choices=PRECISIONS, default=None, help=precision_help)
    p.add_argument("--ensemble", action=argparse.BooleanOptionalAction, help=ensemble_help)
    p.set_defaults(handler=_cmd_run)

    p = sub.add_parser(
        "experiment",
        help="run one of the paper's experiments in simulation",
        description="Run an experiment in parallel over the cores; writes JSON, a markdown "
        "table and PNG figures into --out. table1: 5 controllers (and the projection-only "
        "ablation) x TM-1/2/3 x 3 profiles on the test objects; table2: proactive per object "
        "(TM-1 trapezoid); table3: novel start and goal; reactive-vs-proactive: TM-1 Domino, "
        "ten trials; fig3: acceleration and rotation with and without control; tune: baseline "
        "and optimiser grids on training objects; robustness: 200 drawn objects, poses and "
        "motions x 5 controllers.",
    )
    p.add_argument("name", metavar="NAME", choices=EXPERIMENTS, help=" | ".join(EXPERIMENTS))
    p.add_argument("--out", type=arg_path, required=True, help="output directory")
    p.add_argument(
        "--repeats",
        type=positive_int,
        default=None,
        help="repeats per condition (robustness: the number of draws)",
    )
    p.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1, help="processes")
    p.add_argument("--objects", default=None, help="override the objects (names, train, test)")
    p.add_argument("--motions", default=None, help="override the motions, e.g. TM-2,TM-3")
    p.add_argument("--profiles", default=None, help="override the profiles, e.g. quintic")
    p.add_argument(
        "--controllers",
        default=None,
        help="tune only: the controllers whose grids run, e.g. reactive-traj (default: all)",
    )
    p.add_argument("--models-dir", type=arg_path, default=None, help=models_help)
    p.add_argument("--variant", choices=VARIANTS, default=DEFAULT_VARIANT, help=variant_help)
    p.add_argument("--precision", choices=PRECISIONS, default=None, help=precision_help)
    p.add_argument("--ensemble", action=argparse.BooleanOptionalAction, help=ensemble_help)
    p.add_argument(
        "--videos",
        type=nonneg_int,
        default=0,
        metavar="N",
        help="render the first N trials into OUT/videos/ (MP4, 640x480, 20 fps; default 0)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_sweep_options(p)
    p.set_defaults(handler=_cmd_experiment)

    p = sub.add_parser(
        "sim-check",
        help="validate the simulated world (incipient slip, tracking, gripper, speed)",
        description="Run the world's validation checks and write sim_check.json and figures: "
        "incipient slip of a held box under growing torque, lead times in the built-in "
        "motions, Cartesian tracking of every built-in motion, the gripper's step response, "
        "simulation speed.",
    )
    p.add_argument("--out", type=arg_path, required=True, help="output directory")
    p.add_argument("--objects", default="all", help="objects of the lead-time runs (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(handler=_cmd_sim_check)

    from slipmpc.robot.cli import register as register_robot

    register_robot(sub)  # `slipmpc robot`: the robot loop (docs/robot.md)

    for name, entry, text in (
        ("train", "train_main", "train ACTP and the slip classifier (needs torch)"),
        ("export", "export_main", "export trained models to ONNX (needs torch)"),
        ("evaluate-models", "evaluate_main", "evaluate exported models per object"),
        ("quantize", "quantize_main", "add the int8 rollout graph to exported models (torch)"),
        (
            "train-ensemble",
            "train_ensemble_main",
            "train a slip-classifier ensemble on a run's ACTP predictions (needs torch)",
        ),
    ):
        p = sub.add_parser(name, help=text, add_help=False, description=text)
        p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        p.set_defaults(handler=_delegate(entry))
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``slipmpc`` command; returns the exit status."""
    try:
        ap = build_parser()  # imports MuJoCo and ONNX Runtime: a second or so
    except (KeyboardInterrupt, ImportError) as exc:
        # MuJoCo turns an interrupt during its import into an ImportError
        if not isinstance(exc, KeyboardInterrupt) and not isinstance(
            exc.__cause__, KeyboardInterrupt
        ):
            raise
        print("\nslipmpc: interrupted", file=sys.stderr)
        return 130
    argv = join_negative_positions(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATED:  # their own argparse parses the rest (incl. --help)
        command = argv[0]
        handler: Handler = _delegate(DELEGATED[command])
        args = argparse.Namespace(rest=argv[1:])
    else:
        args = ap.parse_args(argv)
        command, handler = args.command, args.handler
    try:
        with _sigterm_raises():
            _check_outputs(args)
            return handler(args)
    except BrokenPipeError:
        if not _stdout_closed():
            print(f"slipmpc {command}: error: broken pipe", file=sys.stderr)
            return 2
        # the reader of stdout went away (`| head`): stop quietly, as other tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except (ValueError, OSError) as exc:  # input errors (they list what is allowed), bad paths
        print(f"slipmpc {command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # the workers are stopped; say so instead of a traceback
        what = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(f"\nslipmpc {command}: {what}", file=sys.stderr)
        return _interrupt_status(exc)


if __name__ == "__main__":
    raise SystemExit(main())
