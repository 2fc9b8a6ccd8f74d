"""Pseudo-terminal plumbing for wire-level simulators: open a raw pty, run a simulator process.

`open_raw_pty()` gives a simulator its end of a pty pair; `SimulatorProcess` starts a simulator
module as a child process and reads the `pty: /dev/pts/N` (and `tcp: HOST:PORT`) lines it prints
first. Run as `python -m simulators.pty_link` it is a raw echo server on a pty (every byte
read is written back), the no-parsing baseline for benchmarks.
"""
from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
import tty
from pathlib import Path

_REPO_ROOT = Path(__file__).resolve().parents[2]


def open_raw_pty() -> tuple[int, int, str]:
    """A pty pair in raw mode: (master fd, slave fd, slave device path).

    The caller keeps the slave fd open so the master never sees EIO when a client closes the
    device; clients open the slave path with pyserial like any serial port.
    """
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    return master, slave, os.ttyname(slave)


def write_all(fd: int, data: bytes) -> None:
    """os.write until every byte is out (a pty accepts at most its buffer size per call)."""
    view = memoryview(data)
    while view:
        try:
            n = os.write(fd, view)
        except BlockingIOError:
            select.select([], [fd], [], 0.1)
            continue
        view = view[n:]


class StopSignals:
    """SIGTERM/SIGINT end a simulator's serve loop cleanly: it runs while `running` is True.
    Install it before announcing the device, since whoever reads that line may signal at once."""

    def __init__(self) -> None:
        self.running = True
        signal.signal(signal.SIGTERM, self._stop)
        signal.signal(signal.SIGINT, self._stop)

    def _stop(self, signum: int, frame: object) -> None:
        self.running = False


class SimulatorProcess:
    """A simulator module (`python -m MODULE ARGS`) running as a child process.

    Attributes after start: `pty` (slave device path), `tcp` ("HOST:PORT" or None). Use as a
    context manager; `kill()` simulates a controller that dies (SIGKILL, no goodbye).
    """

    def __init__(self, module: str, args: list[str] | None = None, *, startup_timeout: float = 10.0):
        self.module = module
        self.args = list(args or [])
        self.startup_timeout = startup_timeout
        self.proc: subprocess.Popen[bytes] | None = None
        self.pty: str | None = None
        self.tcp: str | None = None

    def start(self) -> "SimulatorProcess":
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(_REPO_ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        self.proc = subprocess.Popen([sys.executable, "-m", self.module, *self.args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=env, cwd=_REPO_ROOT)
        self.pty = self._read_field("pty")
        if "--tcp" in self.args:
            self.tcp = self._read_field("tcp")
        return self

    def _read_field(self, key: str) -> str:
        assert self.proc is not None and self.proc.stdout is not None
        deadline = time.monotonic() + self.startup_timeout
        line = b""
        while not line.endswith(b"\n"):
            remaining = deadline - time.monotonic()
            ready, _, _ = select.select([self.proc.stdout], [], [], max(0.0, remaining))
            if not ready:
                self.stop()
                raise RuntimeError(f"{self.module}: no '{key}:' line within {self.startup_timeout} s")
            chunk = os.read(self.proc.stdout.fileno(), 1)
            if not chunk:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                self.stop()
                raise RuntimeError(f"{self.module} exited before printing '{key}:': {err.strip()}")
            line += chunk
        text = line.decode().strip()
        if not text.startswith(f"{key}: "):
            self.stop()
            raise RuntimeError(f"{self.module}: expected '{key}: ...', got {text!r}")
        return text[len(key) + 2:]

    def kill(self) -> None:
        """SIGKILL: the controller vanishes mid-conversation."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM and wait; returns the exit code (SIGKILL if it does not exit in time)."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()
        return self.proc.returncode

    def __enter__(self) -> "SimulatorProcess":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def echo_main() -> int:
    """Echo every byte back on a fresh pty until SIGTERM/SIGINT (benchmark baseline)."""
    master, slave, path = open_raw_pty()
    stop = StopSignals()
    print(f"pty: {path}", flush=True)
    while stop.running:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            write_all(master, os.read(master, 65536))
    os.close(master)
    os.close(slave)
    return 0


if __name__ == "__main__":
    sys.exit(echo_main())
