"""stop() really stops the PI stage: from a signal handler, in both modes, with nothing moving
afterwards as seen by a second client of the same controller (the simulator's TCP port)."""
from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
import serial

from drivers.pi_gcs import GCSClient
from tests.helpers.pi_trajectories import Circle, Line


@pytest.fixture
def observer(start_sim):
    """(sim, client): a simulated controller and a second GCS client on its TCP port."""
    sim = start_sim("--tcp", "0")
    port = serial.serial_for_url(f"socket://{sim.tcp}", timeout=0)
    yield sim, GCSClient(port, f"observer on {sim.tcp}", timeout=1.0)
    port.close()


def positions(client: GCSClient) -> np.ndarray:
    pos = client.query_floats("POS?", ["1", "2", "3"])
    return np.array([pos[a] for a in ("1", "2", "3")])  # um


@pytest.mark.parametrize("mode", ["wave", "stream"])
def test_stop_from_a_signal_handler_leaves_the_stage_still(observer, stage_factory, clock, mode):
    sim, watch = observer
    stage = stage_factory(sim.pty, mode=mode)
    trajectory = (Circle([50e-6, 50e-6, 50e-6], 10e-6, np.pi, 4.0) if mode == "wave"
                  else Line([10e-6, 10e-6, 10e-6], [20e-6, 0, 0], 3.0))
    stage.move_to(trajectory.position(np.zeros(1))[0])
    stage.start(trajectory, clock.now() + 0.3)
    time.sleep(0.8)
    before = positions(watch)
    time.sleep(0.1)
    assert np.max(np.abs(positions(watch) - before)) > 0.1  # it is moving (um)

    handled = threading.Event()

    def on_signal(signum, frame):  # the main thread, interrupted wherever it was (mid-call below)
        stage.stop()
        handled.set()

    previous = signal.signal(signal.SIGUSR1, on_signal)
    try:
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGUSR1)).start()
        deadline = time.monotonic() + 5.0
        while not handled.is_set() and time.monotonic() < deadline:
            stage.actual()  # holds the client's lock when the signal lands, most of the time
    finally:
        signal.signal(signal.SIGUSR1, previous)
    assert handled.is_set()
    stage.stop()  # idempotent
    time.sleep(0.2)  # #24 goes out on the pty; this observer asks over TCP, which may be served first
    stopped = positions(watch)
    for _ in range(10):  # a second of POS?: nothing moves any more
        time.sleep(0.1)
        np.testing.assert_allclose(positions(watch), stopped, atol=1e-3)  # um
    if mode == "wave":
        assert watch.query("WGO?") == ["1=0", "2=0", "3=0"]
    stage.poll()  # a commanded stop is not a fault
    stage.move_to([50e-6, 50e-6, 50e-6])  # and the stage is usable again
