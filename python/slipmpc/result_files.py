"""Result files (JSON, Markdown, figures) written so that no reader ever sees half of one, and
written to the path the user gave as ``cp`` or ``tee`` would.

Where the bytes go
------------------
* A new path or a regular file: the bytes go to ``<name>.<random>.partial`` beside it, are
  flushed to disk and renamed over it, so Ctrl-C, SIGTERM, a full disk or a crash during the
  write leaves the previous file as it was (a plain ``Path.write_text`` truncates it first). The
  file keeps its permission bits. Parent directories are created.
* A symbolic link: followed. The file it points to is written (atomically, as above, when it is
  a regular file or does not exist yet); the link itself stays.
* A FIFO or a character device (``/dev/null``, ``/dev/stdout``, a terminal, a pipe): written
  directly, as ``tee`` does; never replaced by a regular file. A FIFO blocks until it has a
  reader.
* A regular file with other hard links is rewritten in place, so that every name sees the new
  contents (as ``cp`` does); so is an existing writable file in a directory this process may
  not create files in.
* A directory, a block device or a socket is refused (:class:`OutputPathError`).

:func:`check_output` and :func:`check_output_dir` say before any work whether a path can be
written (a directory given as a file, a missing or unwritable directory, a file in the way, a
figure format matplotlib does not write), so that a long run is not lost at its end.

:func:`check_output`, which the command line runs on its result-file options (``--json``,
``--plot``, ``--stats-json``; ``evaluate-models``' and ``quantize``'s reports) before the work,
also refuses an existing data set, model or object file (:data:`INPUT_SUFFIXES`: ``.h5``,
``.onnx``, ``.toml``, …), so that a report is never written over what it was made from;
:func:`write_bytes` itself writes wherever it is told.

JSON is strict: non-finite floats (a ratio over zero trials, a NaN mean) are written as
``null``, since ``NaN`` is not JSON and other readers (``JSON.parse``, ``jq``) reject it; numpy
scalars and arrays become plain numbers and lists.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import secrets
import shutil
import stat
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FIGURE_FORMATS: tuple[str, ...] = (
    "eps",
    "jpeg",
    "jpg",
    "pdf",
    "pgf",
    "png",
    "ps",
    "raw",
    "rgba",
    "svg",
    "svgz",
    "tif",
    "tiff",
    "webp",
)
"""Figure formats by file suffix (matplotlib's Agg backend); a path without a suffix is PNG."""

ALLOWED = "a regular file, a new file in a writable directory, a FIFO or a character device"


class OutputPathError(ValueError):
    """A path results cannot be written to; the message says why and what is allowed."""


class ResultWriteError(OSError):
    """Writing a result file failed part way (disk full, an I/O error); the message names the
    file and the system's reason. A regular file already there is left as it was."""

    def __str__(self) -> str:  # the message, without OSError's "[Errno 28]" in front
        return str(self.strerror)


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, for messages: "a FIFO", "a directory", ..."""
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISREG, "a regular file"),
    ):
        if test(mode):
            return name
    return "not a regular file"


DIRECTORY_ALLOWED = "a directory (created if missing)"


def _stat(path: Path, what: str, allowed: str = ALLOWED) -> os.stat_result | None:
    """``os.stat`` (links followed); None when nothing is there."""
    try:
        return os.stat(path)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        raise OutputPathError(
            f"{what} {str(path)!r}: a file is in the way of its directory; give {allowed}"
        ) from None
    except OSError as exc:  # a symlink loop, a name too long, a directory we may not search
        raise OutputPathError(f"{what} {str(path)!r}: {exc.strerror}; give {allowed}") from None


def _streamed(st: os.stat_result) -> bool:
    return stat.S_ISFIFO(st.st_mode) or stat.S_ISCHR(st.st_mode)


def _refuse_kind(path: Path, st: os.stat_result, what: str) -> None:
    if not (stat.S_ISREG(st.st_mode) or _streamed(st)):
        hint = "; give the path of a file in it" if stat.S_ISDIR(st.st_mode) else ""
        raise OutputPathError(
            f"{what} {str(path)!r} is {file_kind(st.st_mode)}{hint}; results go to {ALLOWED}"
        )


def _nearest_dir(path: Path, what: str, directory: bool = False) -> Path:
    """The nearest existing ancestor of where ``path`` goes (its parent for a file, itself for
    a ``directory``), which must be a directory we may create files in."""
    allowed = DIRECTORY_ALLOWED if directory else ALLOWED
    wanted = path if directory else path.parent
    p = wanted
    while True:
        st = _stat(p, what, allowed)
        if st is not None:
            break
        if p == p.parent:
            break
        p = p.parent
    if st is None or not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(
            f"{what} {str(path)!r}: {str(p)!r} is in the way of its directory, and is not a "
            f"directory; give {allowed}"
        )
    missing = "" if p == wanted else f" (to create {str(wanted)!r} in)"
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutputPathError(
            f"{what} {str(path)!r}: the directory {str(p)!r} is not writable{missing}; give "
            f"{allowed}"
        )
    # os.access answers yes to root everywhere, also in /sys and /proc: try it.
    try:
        fd, probe = create_partial(p / ".slipmpc-check")
    except OSError as exc:
        raise OutputPathError(
            f"{what} {str(path)!r}: cannot create files in {str(p)!r}{missing}: "
            f"{exc.strerror}; give {allowed}"
        ) from None
    os.close(fd)
    probe.unlink(missing_ok=True)
    return p


def figure_format(path: str | Path) -> str:
    """The figure format of ``path``'s suffix (PNG without one).

    Raises:
        OutputPathError: a suffix that is no figure format (the message lists them).
    """
    suffix = Path(path).suffix.lower().lstrip(".")
    if not suffix:
        return "png"
    if suffix not in FIGURE_FORMATS:
        raise OutputPathError(
            f"figure {str(path)!r}: unknown format {suffix!r}; valid suffixes: "
            f"{', '.join('.' + f for f in FIGURE_FORMATS)} (none: PNG)"
        )
    if suffix == "pgf":  # matplotlib writes PGF through a TeX program: found out now, not after
        import matplotlib as mpl

        tex = str(mpl.rcParams["pgf.texsystem"])
        if shutil.which(tex) is None:
            raise OutputPathError(
                f"figure {str(path)!r}: a .pgf figure is written through {tex} (matplotlib's "
                "pgf.texsystem), which is not installed; install a TeX distribution with it or "
                "use .pdf, .svg or .png"
            )
    return suffix


INPUT_SUFFIXES: tuple[str, ...] = (".h5", ".hdf5", ".onnx", ".toml", ".pt", ".npz", ".npy")
"""Suffixes of the files results are made from (data sets, models, object files, weights):
:func:`check_output` does not let a result be written over an existing one."""


def check_output(path: str | Path, what: str = "output", figure: bool = False) -> Path:
    """Check, before the work, that ``path`` can be written by :func:`write_bytes`.

    Args:
        path: the output path the user gave.
        what: how the message names it (e.g. ``"--json"``).
        figure: also check that its suffix is a figure format.

    Raises:
        OutputPathError: a directory, block device or socket; an existing data, model or
            object file (:data:`INPUT_SUFFIXES`); a file in the way of its directory; a
            directory that does not exist and cannot be created, or is not writable; an
            unknown figure format. The message says what is allowed.
    """
    p = Path(path)
    if figure:
        try:
            figure_format(p)
        except OutputPathError as exc:
            raise OutputPathError(f"{what}: {exc}") from None
    st = _stat(p, what)
    if st is None:
        _nearest_dir(Path(os.path.realpath(p)), what)
        return p
    _refuse_kind(p, st, what)
    if stat.S_ISREG(st.st_mode) and p.suffix.lower() in INPUT_SUFFIXES:
        raise OutputPathError(
            f"{what} {str(p)!r} is an existing {p.suffix} file (data, models, objects or "
            "settings), which a result would replace; give another path"
        )
    if not os.access(p, os.W_OK):
        raise OutputPathError(f"{what} {str(p)!r} is not writable; give {ALLOWED}")
    return p


def _identity(path: Path) -> tuple[object, ...]:
    """What names one file: its device and inode when it exists (hard links, symlinks), else
    its resolved path."""
    try:
        st = os.stat(path)
    except OSError:
        return ("path", os.path.realpath(path))
    return ("inode", st.st_dev, st.st_ino)


def check_distinct(
    outputs: Sequence[tuple[str, str | Path]], inputs: Sequence[tuple[str, str | Path]] = ()
) -> None:
    """Refuse, before the work, outputs that name the same file as each other or as an input:
    the later write would replace the earlier result, or the input being read.

    Args:
        outputs: (option, path) of every file the command writes.
        inputs: (option, path) of every file it reads.

    Raises:
        OutputPathError: names both options and the file.
    """
    seen: dict[tuple[object, ...], str] = {}
    for flag, path in inputs:
        seen.setdefault(_identity(Path(path)), f"the input {flag}")
    for flag, path in outputs:
        key = _identity(Path(path))
        if key in seen:
            raise OutputPathError(
                f"{flag} {str(path)!r} is the same file as {seen[key]}: writing it would "
                "destroy that; give another path"
            )
        seen[key] = flag


def check_output_dir(path: str | Path, what: str = "out") -> Path:
    """Check, before the work, that results can be written into the directory ``path`` (which
    is created if missing).

    Raises:
        OutputPathError: ``path`` exists and is not a directory, or is not writable, or cannot
            be created.
    """
    if str(path) == "":
        raise OutputPathError(f"{what}: an empty path; give a directory ('.' for this one)")
    p = Path(path)
    st = _stat(p, what, DIRECTORY_ALLOWED)
    if st is None:
        _nearest_dir(Path(os.path.realpath(p)), what, directory=True)
        return p
    if not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(
            f"{what} {str(p)!r} exists and is not a directory ({file_kind(st.st_mode)}); give a "
            "directory (created if missing)"
        )
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {str(p)!r} is a directory that is not writable")
    return p


def _write_in_place(path: Path, data: bytes) -> None:
    """Open and write ``path`` as it is (truncating a regular file), as ``tee`` does."""
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        with contextlib.suppress(OSError):  # pipes and terminals cannot be synced
            os.fsync(f.fileno())


def create_partial(target: Path, *, keep_suffix: bool = False) -> tuple[int, Path]:
    """Create a new file beside ``target`` that it is written to until complete:
    ``<name>.<random>.partial``, or ``<stem>.<random>.partial<suffix>`` with ``keep_suffix``
    (for writers that pick a format by the extension). Created exclusively and never through a
    link, so it is never a file of the user's that happens to have the name; returns its open
    descriptor (write-only) and its path."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    stem, suffix = (target.stem, target.suffix) if keep_suffix else (target.name, "")
    for _ in range(100):
        name = f"{stem}.{secrets.token_hex(4)}.partial{suffix}"
        if len(name.encode()) > 255:  # NAME_MAX: keep the partial's name short
            name = f".slipmpc-{secrets.token_hex(8)}.partial{suffix}"
        partial = target.with_name(name)
        try:
            return os.open(partial, flags, 0o666), partial
        except FileExistsError:
            continue
    raise OutputPathError(f"cannot create a temporary file beside {str(target)!r}")


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` (see the module's docstring for where it goes); returns
    ``path``.

    Raises:
        OutputPathError: ``path`` is a directory, block device or socket, or a file is in the
            way of its directory.
        ResultWriteError: the write itself failed (disk full, permission, an I/O error; its
            ``errno`` and ``filename`` are the failure's); a regular file is then left as it was.
    """
    path = Path(path)
    try:
        return _write_bytes(path, data)
    except OutputPathError:
        raise
    except OSError as exc:  # the bare errno text would not say which file
        raise ResultWriteError(
            exc.errno, f"cannot write {str(path)!r}: {exc.strerror or exc}", str(path)
        ) from exc


def _write_bytes(path: Path, data: bytes) -> Path:
    st = _stat(path, "output")
    if st is not None:
        _refuse_kind(path, st, "output")
        if _streamed(st):
            _write_in_place(path, data)
            return path
        if not os.access(path, os.W_OK):  # as cp: a read-only file is not replaced
            raise OutputPathError(f"output {str(path)!r} is not writable; give {ALLOWED}")
    target = Path(os.path.realpath(path))  # through symbolic links
    if st is not None:
        tst = _stat(target, "output")
        if tst is None or not os.path.samestat(st, tst):
            # reached through a link that is not a path (/proc/self/fd/1 of a deleted file)
            _write_in_place(path, data)
            return path
        if st.st_nlink > 1:  # keep the hard links: every name sees the new contents
            _write_in_place(path, data)
            return path
    else:
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise OutputPathError(
                f"output {str(path)!r}: a file is in the way of its directory; give {ALLOWED}"
            ) from None
        except PermissionError as exc:
            raise OutputPathError(
                f"output {str(path)!r}: cannot create its directory {str(target.parent)!r} "
                f"({exc.strerror}); give {ALLOWED}"
            ) from None
    try:
        fd, partial = create_partial(target)
    except OSError as exc:
        if st is not None and isinstance(exc, PermissionError):
            _write_in_place(target, data)  # a writable file in a directory we may not create in
            return path
        raise OutputPathError(
            f"output {str(path)!r}: cannot create a file in {str(target.parent)!r} "
            f"({exc.strerror}); give {ALLOWED}"
        ) from None
    try:
        with open(fd, "wb") as f:
            if st is not None:  # keep the file's permission bits (and its owner, when we may)
                os.fchmod(f.fileno(), stat.S_IMODE(st.st_mode))
                if os.geteuid() == 0 and (st.st_uid, st.st_gid) != (os.geteuid(), os.getegid()):
                    with contextlib.suppress(OSError):
                        os.fchown(f.fileno(), st.st_uid, st.st_gid)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(partial, target)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return path


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` as :func:`write_bytes` does."""
    return write_bytes(path, text.encode("utf-8"))


def save_figure(fig: Figure, path: str | Path, **kwargs: Any) -> Path:
    """Render a matplotlib figure (format from the suffix, :func:`figure_format`) and write it
    to ``path`` as :func:`write_bytes` does."""
    fmt = figure_format(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, **kwargs)
    return write_bytes(path, buf.getvalue())


def plain(value: Any) -> Any:
    """``value`` with numpy types made plain and non-finite floats made ``None``."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def to_json(payload: Any, indent: int = 1) -> str:
    """Strict JSON text of ``payload`` (see :func:`plain`)."""
    return json.dumps(plain(payload), indent=indent, allow_nan=False)


def write_json(path: str | Path, payload: Any, indent: int = 1) -> Path:
    """Write ``payload`` as strict JSON to ``path`` as :func:`write_bytes` does (serialised
    first, so a value JSON cannot hold leaves the old file as it was)."""
    return write_text(path, to_json(payload, indent) + "\n")


__all__ = [
    "FIGURE_FORMATS",
    "INPUT_SUFFIXES",
    "OutputPathError",
    "ResultWriteError",
    "check_distinct",
    "check_output",
    "check_output_dir",
    "create_partial",
    "figure_format",
    "file_kind",
    "plain",
    "save_figure",
    "to_json",
    "write_bytes",
    "write_json",
    "write_text",
]
