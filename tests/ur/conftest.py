"""Fixtures for the UR tests: the simulated controller as a subprocess on its own loopback address,
and a hang guard for every test.

ur_rtde's Python constructors hold the GIL while they block, so a hung constructor stops every
Python thread, pytest-timeout's included. The guard therefore uses faulthandler's C watchdog
thread, which needs no GIL: it dumps the stacks and _exits the run if a test overstays.
pytest-timeout (thread method) fires first for ordinary Python-level hangs.
"""
from __future__ import annotations

import faulthandler
import os
import random
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers.clock import MonotonicClock
from drivers.ur import URStage

ROOT = Path(__file__).resolve().parents[2]
TEST_TIMEOUT = 40.0  # s, pytest-timeout (thread method)
HARD_TIMEOUT = 50.0  # s, faulthandler: works even while a constructor holds the GIL


def pytest_collection_modifyitems(items):
    for item in items:
        if item.path.parent == Path(__file__).parent:
            item.add_marker(pytest.mark.timeout(TEST_TIMEOUT, method="thread"))


@pytest.fixture(autouse=True)
def hang_guard():
    faulthandler.dump_traceback_later(HARD_TIMEOUT, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


_used: set[str] = set()


def unused_loopback() -> str:
    """A 127.0.0.x this run has not used yet (sims bind fixed ports, so each needs its own)."""
    free = [f"127.0.0.{i}" for i in range(2, 255) if f"127.0.0.{i}" not in _used]
    host = random.choice(free)
    _used.add(host)
    return host


class Sim:
    """One simulated controller process; `host` is its address."""

    def __init__(self, *flags: str) -> None:
        for _ in range(10):
            self.host = unused_loopback()
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "drivers.simulators.ur_sim", "--host", self.host, *flags],
                cwd=ROOT, stdout=subprocess.PIPE, text=True)
            line = self._ready_line(timeout=15.0)
            if line == f"ur: {self.host}":
                return
            self.stop()  # address taken (another run?): try the next one
        raise RuntimeError("could not start the UR simulator on any loopback address")

    def _ready_line(self, timeout: float) -> str:
        readable, _, _ = select.select([self.proc.stdout], [], [], timeout)
        return self.proc.stdout.readline().strip() if readable else ""

    def kill(self) -> None:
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


@pytest.fixture(scope="module")
def sim():
    """A simulator shared by a test module."""
    s = Sim()
    yield s
    s.stop()


@pytest.fixture
def start_sim():
    """Factory for tests that need their own simulator (fault injection, killing it)."""
    sims: list[Sim] = []

    def _start(*flags: str) -> Sim:
        s = Sim(*flags)
        sims.append(s)
        return s

    yield _start
    for s in sims:
        s.stop()


@pytest.fixture(scope="module")
def clock() -> MonotonicClock:
    return MonotonicClock()


@pytest.fixture
def stage_factory(clock):
    """Factory: a connected URStage on a host, closed after the test."""
    stages: list[URStage] = []

    def _make(host: str, **kw) -> URStage:
        stage = URStage(host, clock, **kw)
        stage.connect()
        stages.append(stage)
        return stage

    yield _make
    for stage in stages:
        stage.close()


def wait_for(predicate, timeout: float, interval: float = 0.01):
    """Poll until predicate() is truthy; returns its value or None after timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    return None


def run_python(code: str, timeout: float) -> subprocess.CompletedProcess:
    """Run code in a fresh interpreter (for ur_rtde calls that could hang), killed after timeout."""
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT)})
