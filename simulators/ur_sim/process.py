"""Run the simulated UR controller as a child process on its own loopback address.

The controller binds fixed ports (30004, 29999, 30003), so parallel simulators need distinct
127.0.0.x addresses; ur_rtde's constructors hold the GIL while they block, so the simulator must
be another process, never a thread. Used by the tests and handy in scripts.
"""
from __future__ import annotations

import random
import select
import signal
import subprocess
import sys
from pathlib import Path
from typing import IO

_REPO_ROOT = Path(__file__).resolve().parents[2]  # the checkout whose simulators package -m runs
_used: set[str] = set()


def unused_loopback() -> str:
    """A 127.0.0.x this process has not handed out yet."""
    free = [f"127.0.0.{i}" for i in range(2, 255) if f"127.0.0.{i}" not in _used]
    host = random.choice(free)
    _used.add(host)
    return host


class URSimulatorProcess:
    """`python -m simulators.ur_sim --host H FLAGS...`; `host` is its address once started.
    `stderr` (a file) receives the simulator's log, for tests that read it; inherited otherwise."""

    def __init__(self, *flags: str, attempts: int = 10, startup_timeout: float = 15.0,
                 stderr: IO[str] | None = None) -> None:
        for _ in range(attempts):
            self.host = unused_loopback()
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "simulators.ur_sim", "--host", self.host, *flags],
                cwd=_REPO_ROOT, stdout=subprocess.PIPE, stderr=stderr, text=True)
            if self._ready_line(startup_timeout) == f"ur: {self.host}":
                return
            self.stop()  # address taken (another run?): try the next one
        raise RuntimeError("could not start the UR simulator on any loopback address")

    def _ready_line(self, timeout: float) -> str:
        readable, _, _ = select.select([self.proc.stdout], [], [], timeout)
        return self.proc.stdout.readline().strip() if readable else ""

    def kill(self) -> None:
        """SIGKILL: the controller vanishes mid-conversation."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(5)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.kill()
        self.proc.stdout.close()
        return self.proc.returncode

    def __enter__(self) -> "URSimulatorProcess":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
