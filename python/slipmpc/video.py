"""Videos of trials: one frame per control step, the grasp seen from a camera on it.

:class:`TrialRecorder` is the ``on_step`` callback of :func:`slipmpc.eval.runner.run_trial`:
after the reset and after every control step it renders the scene
(:class:`~slipmpc.sim.render.SceneRenderer`), draws the pads' shear/normal fields, the in-hand
rotation and the controller's predicted slip over it
(:class:`~slipmpc.sim.render.TactileOverlay`) and hands the frame to a :class:`VideoWriter`.
So a trial of ``T`` steps gives ``T + 1`` frames at the control rate (20 Hz).

Formats, by the file's extension: ``.mp4`` (H.264, yuv420p, through the ffmpeg binary that
``imageio-ffmpeg`` bundles: ``pip install 'slipmpc[video]'``) and ``.gif`` (Pillow, no ffmpeg).
A video is written beside its target as ``<stem>.<random>.partial<ext>`` and renamed over it when
complete, so a failed or interrupted trial never leaves half a video, nor destroys the
previous one.
"""

from __future__ import annotations

import math
import os
import stat
import tempfile
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from slipmpc import result_files
from slipmpc.contract import Observation
from slipmpc.control.interface import StepInfo
from slipmpc.result_files import file_kind
from slipmpc.sim.env import SlipEnv
from slipmpc.sim.render import OverlayText, RenderConfig, SceneRenderer, TactileOverlay
from slipmpc.values import is_real

VIDEO_FORMATS: tuple[str, ...] = (".mp4", ".gif")
"""The extensions a video may have."""


class VideoError(ValueError):
    """A video path or setting that cannot be used (a ValueError: the command line reports it
    as one line)."""


def check_video_path(path: str | Path) -> Path:
    """``path`` as a Path, checked before anything is rendered: a known extension, not a
    directory, in a directory that exists or can be made and is writable, and the encoder the
    format needs installed.

    Raises:
        VideoError: what is wrong, in one line.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if p.is_dir():
        raise VideoError(f"video path {str(p)!r} is a directory")
    if p.is_symlink():  # written through to its target, as the other results are
        p = Path(os.path.realpath(p))
    try:
        st = os.stat(p)
    except OSError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise VideoError(
            f"video path {str(path)!r} is {file_kind(st.st_mode)}; a video is written whole "
            "and renamed into place, so give a regular file or a new path"
        )
    if ext not in VIDEO_FORMATS:
        raise VideoError(
            f"unknown video format {p.suffix or '(no extension)'!r} of {str(p)!r}; "
            f"use one of {', '.join(VIDEO_FORMATS)}"
        )
    parent = p.parent
    while not parent.exists():  # the nearest existing ancestor decides whether we may write
        parent = parent.parent
    if not parent.is_dir():
        raise VideoError(f"cannot write {str(p)!r}: {str(parent)!r} is not a directory")
    try:  # permissions alone do not tell (a read-only mount, /proc): try it
        with tempfile.TemporaryFile(dir=parent, prefix=".slipmpc-probe-"):
            pass
    except OSError as exc:
        raise VideoError(
            f"cannot write {str(p)!r}: {str(parent)!r} is not writable ({exc.strerror})"
        ) from None
    if ext == ".mp4":
        ffmpeg_exe()
    return p


def check_video_folder(folder: str | Path, ext: str = ".mp4") -> Path:
    """``folder`` as a Path, checked as :func:`check_video_path` checks a video's path: a
    directory or none yet, writable, the encoder installed."""
    p = Path(folder)
    if p.exists() and not p.is_dir():
        raise VideoError(f"video folder {str(p)!r} exists and is not a directory")
    check_video_path(p / f"video{ext}")
    return p


def ffmpeg_exe() -> str:
    """The ffmpeg binary bundled with ``imageio-ffmpeg``; VideoError when it is missing."""
    try:
        import imageio_ffmpeg
    except ModuleNotFoundError:
        raise VideoError(
            "MP4 videos need imageio-ffmpeg, which the runtime package leaves out: "
            "pip install 'slipmpc[video]' (or write a .gif)"
        ) from None
    exe: str = imageio_ffmpeg.get_ffmpeg_exe()
    return exe


def create_partial(path: Path) -> Path:
    """Create the new, empty file a video is written to until it is complete:
    ``<stem>.<random>.partial<ext>`` beside ``path`` (the encoder picks its format by the
    extension; see :func:`slipmpc.result_files.create_partial`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, partial = result_files.create_partial(path, keep_suffix=True)
    os.close(fd)
    return partial


def written(path: Path, frames: int, replaced: bool) -> str:
    """The line that reports a finished video (and says when it replaced an earlier file)."""
    return f"wrote {path} ({frames} frames" + (", replacing the earlier file)" if replaced else ")")


class _Finishes:
    """A context manager whose block finishes it (:meth:`close`) when it ends normally and
    drops it (:meth:`abort`) when it raises."""

    def close(self) -> Path:
        """Finish; returns the file."""
        raise NotImplementedError

    def abort(self) -> None:
        """Drop what was started."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


MAX_SIDE = 8192
"""Largest width or height of a video, pixels (H.264's level 6.2 limit)."""


def _gif_rate(fps: float) -> bool:
    """Whether a GIF can play at ``fps``: a delay of a whole number of hundredths of a second."""
    n = 100.0 / fps
    return n >= 1.0 - 1e-9 and abs(n - round(n)) < 1e-6 * max(n, 1.0)


class VideoWriter(_Finishes):
    """Frames in, a video file out (written atomically on :meth:`close`).

    Args:
        path: ``.mp4`` or ``.gif`` (checked by :func:`check_video_path`).
        fps: frames per second (for a trial, the control rate: a frame per step).
        size: (width, height) in pixels of every frame; even numbers for MP4.
        quality: MP4 quality in [1, 10] (ffmpeg's scale through imageio-ffmpeg; 10 is best).

    Raises:
        VideoError: a bad path, frame rate (a GIF plays at 100/n fps only), size or quality.
    """

    def __init__(
        self, path: str | Path, fps: float, size: tuple[int, int], quality: float = 7.0
    ) -> None:
        self.path = check_video_path(path)
        gif = self.path.suffix.lower() == ".gif"
        if not (is_real(fps) and math.isfinite(fps) and 0.0 < fps <= 1000.0):
            raise VideoError(f"fps must be a number in (0, 1000], got {fps!r}")
        if gif and not _gif_rate(float(fps)):
            raise VideoError(
                "a GIF's frame delay is a whole number of hundredths of a second, so it plays at "
                f"100/n fps (50, 33.3, 25, 20, 10, …); got {fps!r}: give one of those, or an MP4"
            )
        if (
            not isinstance(size, tuple | list)
            or len(size) != 2
            or not all(
                isinstance(v, int | np.integer) and not isinstance(v, bool) and 2 <= v <= MAX_SIDE
                for v in size
            )
        ):
            raise VideoError(
                f"size must be (width, height), integers 2..{MAX_SIDE} pixels, got {size!r}"
            )
        w, h = size
        if not gif and (w % 2 or h % 2):
            raise VideoError(f"an MP4 needs an even width and height, got {w}×{h}")
        if not (is_real(quality) and math.isfinite(quality) and 1.0 <= quality <= 10.0):
            raise VideoError(f"quality must be a number in [1, 10], got {quality!r}")
        self.fps = float(fps)
        self.size = (int(w), int(h))
        self.frames = 0
        self._tmp = create_partial(self.path)  # now, not in ffmpeg: a bad path fails here
        self._gif: list[Any] = []
        self._mp4: Generator[None, bytes | None, None] | None = None
        if self.path.suffix.lower() == ".mp4":
            import imageio_ffmpeg

            self._mp4 = imageio_ffmpeg.write_frames(
                str(self._tmp),
                self.size,
                fps=self.fps,
                codec="libx264",
                quality=quality,
                macro_block_size=1,
                ffmpeg_log_level="error",
                output_params=["-f", "mp4"],
            )
            try:
                self._mp4.send(None)  # starts ffmpeg
            except BaseException as exc:
                self._tmp.unlink(missing_ok=True)
                if isinstance(exc, OSError | RuntimeError):
                    raise self._ffmpeg_error(exc) from None
                raise
        self._open = True

    def write(self, frame: NDArray[np.uint8]) -> None:
        """Append one frame, [height, width, 3] uint8 RGB."""
        if not self._open:
            raise VideoError(f"the video {str(self.path)!r} is closed")
        a = np.ascontiguousarray(frame)
        w, h = self.size
        if a.shape != (h, w, 3) or a.dtype != np.uint8:
            raise VideoError(
                f"a frame must be uint8 of shape ({h}, {w}, 3), got {a.dtype} {a.shape}"
            )
        if self._mp4 is not None:
            try:
                self._mp4.send(a.tobytes())
            except (OSError, RuntimeError) as exc:  # ffmpeg died: a full disk, a bad path
                raise self._ffmpeg_error(exc) from None
        else:
            from PIL import Image

            # An adaptive palette per frame: the overlay's colours survive the 256 colours.
            self._gif.append(
                Image.fromarray(a).quantize(colors=255, method=Image.Quantize.FASTOCTREE)
            )
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and move it over ``path`` (replacing an earlier one); returns it.

        Raises:
            VideoError: no frame was written, or ffmpeg wrote nothing; an earlier file at
                ``path`` then stays as it was.
        """
        if not self._open:
            return self.path
        self._open = False
        try:
            if self._mp4 is not None:
                try:
                    self._mp4.close()  # waits for ffmpeg to finish the file (or to exit)
                except (OSError, RuntimeError) as exc:
                    if self.frames:
                        raise self._ffmpeg_error(exc) from None
            if self.frames == 0:
                raise VideoError(f"no frame was written to {str(self.path)!r}")
            if self._mp4 is not None:
                if self._tmp.stat().st_size == 0:  # ffmpeg failed without saying so
                    raise VideoError(f"ffmpeg wrote nothing to {str(self._tmp)!r}")
            else:
                first, *rest = self._gif
                first.save(
                    self._tmp,
                    format="GIF",
                    save_all=True,
                    append_images=rest,
                    duration=round(1000.0 / self.fps),
                    loop=0,
                )
                self._gif = []
            os.replace(self._tmp, self.path)
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        return self.path

    def _ffmpeg_error(self, exc: BaseException) -> VideoError:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return VideoError(f"ffmpeg could not write {str(self._tmp)!r}: {first}")

    def abort(self) -> None:
        """Drop the unfinished video (the target, if it existed, stays as it was)."""
        if not self._open:
            return
        self._open = False
        self._gif = []
        try:
            if self._mp4 is not None:
                self._mp4.close()
        except (OSError, RuntimeError):
            pass  # ffmpeg's own failure: what the caller is already handling
        finally:
            self._tmp.unlink(missing_ok=True)


@dataclass(frozen=True)
class VideoInfo:
    """What a video file holds: ``frames`` decoded, ``width`` × ``height`` pixels, ``fps``."""

    frames: int
    width: int
    height: int
    fps: float


def probe_video(path: str | Path) -> VideoInfo:
    """Decode ``path`` (``.mp4`` through ffmpeg, ``.gif`` through Pillow) and count its frames.

    Raises:
        VideoError: an unknown format, a missing file or one that does not decode as one.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in VIDEO_FORMATS:
        raise VideoError(f"unknown video format {p.suffix!r}; use one of {VIDEO_FORMATS}")
    if not p.is_file():
        raise VideoError(f"no video at {str(p)!r}")
    try:
        if ext == ".gif":
            from PIL import Image, ImageSequence

            with Image.open(p) as im:
                n = sum(1 for _ in ImageSequence.Iterator(im))
                duration = float(im.info.get("duration", 0.0))
                return VideoInfo(n, im.width, im.height, 1000.0 / duration if duration else 0.0)
        ffmpeg_exe()
        import imageio_ffmpeg

        reader = imageio_ffmpeg.read_frames(str(p))
        meta: dict[str, Any] = next(reader)
        n = sum(1 for _ in reader)
        w, h = meta["size"]
        return VideoInfo(n, int(w), int(h), float(meta["fps"]))
    except (OSError, RuntimeError, StopIteration, KeyError, ValueError) as exc:
        if isinstance(exc, VideoError):
            raise
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise VideoError(f"{str(p)!r} does not decode as a {ext} video: {first}") from None


class TrialRecorder(_Finishes):
    """Renders a trial into a video: the ``on_step`` callback of
    :func:`~slipmpc.eval.runner.run_trial` (also usable by hand: call it after the reset with
    ``info=None`` and after every step).

    Args:
        path: the video file (``.mp4`` or ``.gif``), checked at once, as is the offscreen
            renderer (:class:`~slipmpc.sim.render.RenderError` when there is none).
        config: picture size and camera (default 640 × 480).
        title: the overlay's first line (e.g. controller, object and motion).

    Use it as a context manager, or call :meth:`close` (:meth:`abort` on failure)::

        with TrialRecorder("trial.mp4", title="proactive on Domino") as rec:
            log = run_trial(env, controller, spec, monitor, on_step=rec)
    """

    def __init__(
        self,
        path: str | Path,
        config: RenderConfig | None = None,
        title: str = "",
    ) -> None:
        self.path = check_video_path(path)
        self.config = config or RenderConfig()
        self.title = title
        self._renderer: SceneRenderer | None = SceneRenderer(self.config)  # fails here, early
        self._writer: VideoWriter | None = None
        self._overlay = TactileOverlay()
        self.render_seconds = 0.0
        """Wall time spent rendering, drawing and encoding, s."""

    @property
    def frames(self) -> int:
        """Frames written so far."""
        return 0 if self._writer is None else self._writer.frames

    def __call__(self, env: SlipEnv, obs: Observation, info: StepInfo | None) -> None:
        """Add the frame of ``env`` now; ``info``: the step just executed (None at the start)."""
        import time

        t0 = time.perf_counter()
        if self._renderer is None:
            raise VideoError(f"the recording of {str(self.path)!r} is closed")
        if self._writer is None:
            fps = 1.0 / env.config.control_period  # a frame a step: the video runs in real time
            self._writer = VideoWriter(self.path, fps, (self.config.width, self.config.height))
        frame = self._renderer.render(env)
        status = "DROPPED" if obs.dropped else (f"fault: {obs.fault}"[:80] if obs.fault else "")
        text = OverlayText(obs.time, obs.rotation_deg, obs.grip_force, self.title, status)
        slip_pred = None if info is None else info.slip_pred
        slip_now = float("nan") if info is None else info.slip_now
        self._overlay.draw(frame, obs.tactile, text, slip_pred, slip_now)
        self._writer.write(frame)
        self.render_seconds += time.perf_counter() - t0

    def close(self) -> Path:
        """Finish the video (atomically over ``path``) and release the renderer."""
        try:
            if self._writer is None:
                raise VideoError(f"no frame was recorded for {str(self.path)!r}")
            return self._writer.close()
        finally:
            self._release()

    def abort(self) -> None:
        """Drop the unfinished video and release the renderer."""
        try:
            if self._writer is not None:
                self._writer.abort()
        finally:
            self._release()

    def _release(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


__all__ = [
    "VIDEO_FORMATS",
    "TrialRecorder",
    "VideoError",
    "VideoInfo",
    "VideoWriter",
    "check_video_folder",
    "check_video_path",
    "create_partial",
    "ffmpeg_exe",
    "probe_video",
    "written",
]
