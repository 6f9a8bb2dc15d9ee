"""franky-sim, the libfranka-protocol server on MuJoCo, as a child process.

``franky-sim -s mujoco --hostname HOST`` serves one simulated Panda on ``HOST:1337`` (its
gripper on ``:1338``) until SIGINT. :class:`FrankySimServer` starts it on a free loopback
address (127.0.0.1, 127.0.0.2, … — several runs on one machine do not collide), waits for its
"Connect to the server" line, and on exit stops it: SIGINT, then SIGTERM, then SIGKILL to its
whole process group, each after a timeout; and the kernel kills it if its owner dies without
stopping it (killed, crashed), so no server outlives its owner. The server has no
tactile sensor and holds no object: a run against it takes tactile frames from elsewhere
(a replayed trial).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from types import TracebackType

PORTS = (1337, 1338)
"""The robot's and the gripper's TCP ports (libfranka's)."""
READY = "Connect to the server using"


# Runs the server with the kernel's parent-death signal set (Linux prctl PR_SET_PDEATHSIG,
# kept across exec): a server whose owner is killed (SIGKILL, a crash, the OOM killer) before
# it can stop it is killed too, instead of holding a core and the ports for good. argv: the
# owner's pid (gone already: exit), then the command.
_DIES_WITH_PARENT = (
    sys.executable,
    "-c",
    "import ctypes, os, signal, sys\n"
    "ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)\n"
    "if os.getppid() != int(sys.argv[1]): sys.exit(1)\n"
    "os.execv(sys.argv[2], sys.argv[2:])",
)


class FrankySimError(OSError):
    """franky-sim is not installed, or did not start (its output is in the message)."""


def executable() -> str | None:
    """The ``franky-sim`` command: beside this Python's executable, else on PATH."""
    here = Path(sys.executable).with_name("franky-sim")
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    return shutil.which("franky-sim")


def available() -> bool:
    """franky-sim and franky-control are both installed."""
    import importlib.util

    return (
        executable() is not None
        and importlib.util.find_spec("franky_sim") is not None
        and importlib.util.find_spec("franky") is not None
    )


def _free(host: str) -> bool:
    for port in PORTS:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                return False
    return True


def free_loopback(first: int = 1, last: int = 254) -> str:
    """The first 127.0.0.N whose ports 1337 and 1338 are free."""
    for n in range(first, last + 1):
        host = f"127.0.0.{n}"
        if _free(host):
            return host
    raise FrankySimError(f"no loopback address 127.0.0.{first}..{last} has ports {PORTS} free")


class FrankySimServer:
    """A franky-sim server for the life of a ``with`` block.

    Args:
        host: the address to serve on (default: the first free loopback address).
        simulator: franky-sim's ``-s`` (``mujoco``; its default, ``auto``, tries Genesis first).
        start_timeout: s to wait for the server to be ready.
        stop_timeout: s to wait after each of SIGINT and SIGTERM before the next.

    Attributes:
        host: where it serves; pid: its process id; output: its last lines.

    The kernel ties the server to the thread that started it: start it from one that outlives
    its use (the main thread, as the command line does).
    """

    def __init__(
        self,
        host: str | None = None,
        simulator: str = "mujoco",
        start_timeout: float = 60.0,
        stop_timeout: float = 5.0,
    ) -> None:
        self.host = host
        self.simulator = simulator
        self.start_timeout = start_timeout
        self.stop_timeout = stop_timeout
        self.proc: subprocess.Popen[str] | None = None
        self.output: deque[str] = deque(maxlen=200)
        self._reader: threading.Thread | None = None
        self._ready = threading.Event()

    @property
    def pid(self) -> int | None:
        """The server's process id (None when not running)."""
        return None if self.proc is None else self.proc.pid

    def _read(self) -> None:
        assert self.proc is not None
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line.rstrip())
            if READY in line:
                self._ready.set()

    def start(self) -> str:
        """Start the server and wait until it serves; returns its address. An address chosen
        here that another server takes first is given up for the next free one (3 tries).

        Raises:
            FrankySimError: not installed, exited, or not ready in time (with its output).
        """
        if self.host is not None:
            return self._start(self.host)
        for attempt in range(3):
            try:
                return self._start(free_loopback())
            except FrankySimError:
                self.host = None
                if attempt == 2:
                    raise
        raise AssertionError("unreachable")

    def _start(self, host: str) -> str:
        exe = executable()
        if exe is None:
            raise FrankySimError("franky-sim is not installed: pip install 'slipmpc[franky]'")
        self.host = host
        self._ready.clear()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [*_DIES_WITH_PARENT, str(os.getpid()), exe, "-s", self.simulator, "--hostname", host],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            env=env,
            start_new_session=True,  # its own process group: stopped whole, never orphaned
        )
        self._reader = threading.Thread(target=self._read, name="franky-sim-output", daemon=True)
        self._reader.start()
        end = time.monotonic() + self.start_timeout
        while not self._ready.wait(0.05):
            if self.proc.poll() is not None or time.monotonic() > end:
                why = (
                    f"exited with status {self.proc.returncode}"
                    if self.proc.poll() is not None
                    else f"was not ready within {self.start_timeout:.0f} s"
                )
                self.stop()
                tail = "\n".join(list(self.output)[-15:])
                raise FrankySimError(f"franky-sim on {host} {why}; its output:\n{tail}")
        return host

    def stop(self) -> int | None:
        """Stop the server (SIGINT, SIGTERM, SIGKILL to its process group, each after
        ``stop_timeout``); returns its exit status. Idempotent."""
        p = self.proc
        if p is None:
            return None
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if p.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=self.stop_timeout)
        status = p.wait()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)  # anything it left in its group
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        if p.stdout is not None:
            p.stdout.close()
        self.proc = None
        return status

    def __enter__(self) -> FrankySimServer:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


__all__ = [
    "PORTS",
    "FrankySimError",
    "FrankySimServer",
    "available",
    "executable",
    "free_loopback",
]
