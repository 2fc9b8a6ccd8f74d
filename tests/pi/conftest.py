"""Fixtures: a simulated PI controller subprocess on a pty, and clients talking to it with pyserial."""
from __future__ import annotations

import pytest
import serial

from drivers.clock import MonotonicClock
from drivers.pi_gcs import GCSClient, PIStage
from simulators.pty_link import SimulatorProcess
from tests.helpers.stage_fixtures import connected_stages

SIM = "simulators.pi_gcs_sim"


@pytest.fixture
def start_sim():
    """Factory: start_sim(*args) -> a running SimulatorProcess, stopped after the test."""
    started: list[SimulatorProcess] = []

    def _start(*args: str) -> SimulatorProcess:
        sim = SimulatorProcess(SIM, list(args)).start()
        started.append(sim)
        return sim

    yield _start
    for sim in started:
        sim.stop()


@pytest.fixture
def sim(start_sim) -> SimulatorProcess:
    return start_sim()


@pytest.fixture
def port(sim):
    """A raw pyserial port on the simulator's pty (timeout 1 s), for byte-level tests."""
    p = serial.serial_for_url(sim.pty, baudrate=115200, timeout=1.0)
    yield p
    p.close()


@pytest.fixture
def gcs(sim):
    """A GCSClient on the simulator's pty with servos switched on."""
    p = serial.serial_for_url(sim.pty, baudrate=115200, timeout=0)
    client = GCSClient(p, f"sim on {sim.pty}", timeout=1.0)
    client.set("SVO 1 1 2 1 3 1")
    yield client
    p.close()


@pytest.fixture
def clock() -> MonotonicClock:
    return MonotonicClock()


@pytest.fixture
def stage_factory(clock):
    """Factory: stage_factory(url, **kw) -> a connected PIStage, closed after the test."""
    yield from connected_stages(lambda url, **kw: PIStage(url, clock, **kw))
