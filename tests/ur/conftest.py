"""Fixtures for the UR tests: the simulated controller as a subprocess on its own loopback address,
and a hang guard for every test.

ur_rtde's Python constructors hold the GIL while they block, so a hung constructor stops every
Python thread, pytest-timeout's included. The guard therefore uses faulthandler's C watchdog
thread, which needs no GIL: it dumps the stacks and _exits the run if a test overstays.
pytest-timeout (thread method) fires first for ordinary Python-level hangs.
"""
from __future__ import annotations

import faulthandler
from pathlib import Path

import pytest

from drivers.clock import MonotonicClock
from drivers.isolated import IsolatedStage
from simulators.ur_sim.process import URSimulatorProcess
from drivers.ur import URStage
from tests.helpers.stage_fixtures import connected_stages

TEST_TIMEOUT = 40.0  # s, pytest-timeout (thread method)
HARD_TIMEOUT = 50.0  # s, faulthandler: works even while a constructor holds the GIL


def pytest_collection_modifyitems(items):
    for item in items:
        if item.path.parent == Path(__file__).parent:
            item.add_marker(pytest.mark.timeout(TEST_TIMEOUT, method="thread"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Each phase's report on the item (item.report_call, ...), for fixtures that act on a failure."""
    report = (yield).get_result()
    setattr(item, f"report_{report.when}", report)


@pytest.fixture(autouse=True)
def hang_guard():
    faulthandler.dump_traceback_later(HARD_TIMEOUT, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


Sim = URSimulatorProcess  # one simulated controller process; `host` is its address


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
    yield from connected_stages(lambda host, **kw: URStage(host, clock, **kw))


@pytest.fixture
def isolated_stage_factory(clock):
    """Factory: a connected URStage in its own process, as `open_stage("ur:HOST")` gives the rig.

    Tests that cut the link use it: ur_rtde's reconnect after a lost link can crash its process
    (see drivers/isolated.py), and here that is the driver process, not pytest."""
    yield from connected_stages(
        lambda host, **kw: IsolatedStage(f"ur:{host}", clock, "drivers.ur.stage", "URStage", host, **kw))
