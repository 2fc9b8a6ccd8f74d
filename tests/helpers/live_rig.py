"""Helpers of the live tests: a short protocol, and `rig` as a child process whose live URL is read
from its stderr."""
from __future__ import annotations

import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from tests.helpers import ROOT

PROTOCOL = '''
from rig.profiles import constant, dwell, ramp
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um, um_s

V = um_s(6, 0, 0)
PROTOCOL = Protocol(
    name="live_test",
    start=um(20, 50, 50),
    profile=(dwell(0.5) + ramp((0, 0, 0), V, accel=1e-3) + constant(V, {cruise}) + ramp(V, (0, 0, 0), accel=1e-3)
             + dwell(0.5)),
    capture=Capture(width={width}, height={height}, fps=30.0, scale=2.0e6, look_at=um(32, 50)),
    estimator=EstimatorSpec("smo", model="translation", settings={{"tau_p": 0.1}}),
)
'''


def write_protocol(folder: Path, *, width: int = 320, height: int = 240, cruise: float = 2.0) -> Path:
    path = folder / f"live_{width}x{height}.py"
    path.write_text(PROTOCOL.format(width=width, height=height, cruise=cruise))
    return path


class Rig:
    """`python -m rig.cli ARGS...` with stdout and stderr collected by threads."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "rig.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.out: list[str] = []
        self.err: list[str] = []
        self.err_times: list[float] = []  # wall time (time.time()) each stderr line was read
        self._readers = [threading.Thread(target=self._read, args=(s, lines, times), daemon=True)
                         for s, lines, times in ((self.proc.stdout, self.out, []),
                                                 (self.proc.stderr, self.err, self.err_times))]
        for reader in self._readers:
            reader.start()

    @staticmethod
    def _read(stream, lines: list[str], times: list[float]) -> None:
        for line in stream:
            times.append(time.time())
            lines.append(line)

    def said_at(self, prefix: str) -> float:
        """Wall time at which a stderr line starting with prefix was read."""
        return next(t for t, line in zip(self.err_times, self.err) if line.startswith(prefix))

    def url(self, timeout: float = 60.0) -> str:
        """The ws:// URL the process serves, once it says so."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.err:
                found = re.match(r"live: (ws://\S+)", line)
                if found:
                    return found.group(1)
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no live URL from rig: {''.join(self.err)}")

    def running(self) -> bool:
        return self.proc.poll() is None

    def finish(self, timeout: float = 120.0) -> int:
        code = self.proc.wait(timeout)
        for reader in self._readers:
            reader.join(5)
        return code

    def finished_in_time(self, timeout: float = 120.0) -> bool:
        """Whether a real-time run exited 0, or 3 with its stalls put down to the host, measured
        (rig.core.host): on a busy machine that verdict is the right one, and the live view's
        part in the run is what these tests check."""
        code = self.finish(timeout)
        return code == 0 or (code == 3 and "other programs were using the CPU" in "".join(self.err))

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
