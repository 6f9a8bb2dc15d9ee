"""Video benchmark: what rendering a closed-loop trial offscreen costs (medians, JSON).

    python benches/bench_video.py [--repeats 3] [--controller proactive] [--object Domino]
        [--motion TM-1] [--profile trapezoid] [--width 640] [--height 480] [--format mp4]
        [--json FILE]

For each repeat, one trial runs without a video and the same trial with a
:class:`~slipmpc.video.TrialRecorder` (a fresh GL context, every frame rendered, drawn over
and encoded, the file finished): ``trial_s`` and ``video_trial_s`` are their wall times,
``render_s`` the recorder's own share (render + overlay + encode), ``frame_ms`` that per
frame. ``per_2s_trial_s`` scales the whole video trial to 2 s of simulated motion (the
target: ≤ 30 s on 2 cores at 640×480); ``render_fps`` is frames rendered per second of wall
time. Also records which GL backend rendered and the ffmpeg used.

Not a timed test: the figures depend on the machine and its load (``nice`` it on a shared
machine, and read the median).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from slipmpc.control.baselines import SlipDetector
from slipmpc.control.factory import ControllerSettings, make_controller
from slipmpc.eval.runner import TrialSpec, run_trial, trial_title
from slipmpc.sim.env import SlipEnv
from slipmpc.sim.render import RenderConfig
from slipmpc.video import TrialRecorder, probe_video


def bench(args: argparse.Namespace) -> dict[str, Any]:
    spec = TrialSpec(args.object, args.motion, args.profile, seed=0)
    controller = make_controller(args.controller, ControllerSettings(threads=1))
    monitor = SlipDetector(None, 1, "paper")
    env = SlipEnv()
    config = RenderConfig(width=args.width, height=args.height)
    rows: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"trial.{args.format}"
        for _ in range(args.repeats):
            t = time.perf_counter()
            log = run_trial(env, controller, spec, monitor)
            plain = time.perf_counter() - t
            t = time.perf_counter()
            with TrialRecorder(path, config, title=trial_title(args.controller, spec)) as rec:
                log = run_trial(env, controller, spec, monitor, on_step=rec)
            video = time.perf_counter() - t
            info = probe_video(path)
            if info.frames != len(log.time) + 1:
                raise SystemExit(f"{info.frames} frames for {len(log.time)} steps")
            sim_s = len(log.time) * env.config.control_period
            rows.append(
                {
                    "trial_s": plain,
                    "video_trial_s": video,
                    "render_s": rec.render_seconds,
                    "frames": info.frames,
                    "simulated_s": sim_s,
                    "frame_ms": 1e3 * rec.render_seconds / info.frames,
                    "render_fps": info.frames / rec.render_seconds,
                    "per_2s_trial_s": video * 2.0 / sim_s,
                    "file_bytes": path.stat().st_size,
                }
            )

    def med(key: str) -> float:
        return statistics.median(r[key] for r in rows)

    keys = rows[0].keys()
    import imageio_ffmpeg

    return {
        "trial": spec.to_dict(),
        "controller": args.controller,
        "size": [args.width, args.height],
        "format": args.format,
        "fps": 1.0 / env.config.control_period,
        "repeats": args.repeats,
        "median": {k: med(k) for k in keys},
        "runs": rows,
        "target_per_2s_trial_s": 30.0,
        "gl_backend": config.resolved_backend(),
        "ffmpeg": imageio_ffmpeg.get_ffmpeg_version(),
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_1min_at_end": os.getloadavg()[0],  # other work on a shared machine
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--controller", default="proactive")
    ap.add_argument("--object", default="Domino")
    ap.add_argument("--motion", default="TM-1")
    ap.add_argument("--profile", default="trapezoid")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--format", choices=("mp4", "gif"), default="mp4")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    res = bench(args)
    m = res["median"]
    print(
        f"{res['controller']} on {res['trial']['object']} {res['trial']['motion']} "
        f"{res['trial']['profile']}, {args.width}x{args.height} {args.format}, "
        f"{res['gl_backend']}: {m['frames']:.0f} frames for {m['simulated_s']:.2f} s of trial; "
        f"trial {m['trial_s']:.2f} s, with video {m['video_trial_s']:.2f} s "
        f"(render {m['render_s']:.2f} s, {m['frame_ms']:.1f} ms/frame, "
        f"{m['render_fps']:.1f} fps); per 2 s of trial {m['per_2s_trial_s']:.2f} s "
        f"(target <= 30 s)"
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
