"""Command line interface: ``slipmpc <command> …`` (also ``python -m slipmpc.cli``).

Each subcommand is one ``_cmd_*`` function registered in :func:`build_parser`; add new
ones the same way. Errors in the arguments are reported on stderr with exit status 2,
an interrupted run with status 130.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

Handler = Callable[[argparse.Namespace], int]


def _cmd_collect(args: argparse.Namespace) -> int:
    """Run open-loop trials and write them to one HDF5 file."""
    from slipmpc.data.collect import collect
    from slipmpc.sim.objects import resolve_objects

    objects = resolve_objects(args.objects)
    try:
        res = collect(
            trials=args.trials,
            out=args.out,
            objects=objects,
            seed=args.seed,
            workers=args.workers,
            progress=not args.quiet,
        )
    except KeyboardInterrupt:
        print(
            f"\ninterrupted: finished trials are kept in {args.out}.parts; rerun the same "
            "command to resume",
            file=sys.stderr,
        )
        return 130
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
        Path(args.stats_json).write_text(json.dumps(payload, indent=1))
    return 0


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {v}")
    return v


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
    p.add_argument("--trials", type=_positive_int, required=True, help="number of trials")
    p.add_argument("--out", type=Path, required=True, help="output file (.h5)")
    p.add_argument(
        "--objects",
        default="train",
        help="train | test | all | comma-separated object names | a .toml file of user "
        "objects (default: train)",
    )
    p.add_argument("--seed", type=_nonneg_int, default=0, help="collection seed (default 0)")
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=os.cpu_count() or 1,
        help="parallel processes (default: number of cores)",
    )
    p.add_argument("--stats-json", type=Path, default=None, help="also write statistics here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=_cmd_collect)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``slipmpc`` command; returns the exit status."""
    ap = build_parser()
    args = ap.parse_args(argv)
    handler: Handler = args.handler
    try:
        return handler(args)
    except ValueError as exc:  # input errors of the library (they list what is allowed)
        print(f"slipmpc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"slipmpc {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
