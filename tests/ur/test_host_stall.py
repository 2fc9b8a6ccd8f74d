"""A stalled host against the UR driver's two modes: the driver process is stopped (SIGSTOP) mid-run.

That is what a busy PC does to the driver, made exact: for the stall the host sends nothing. With
the trajectory on the controller's clock (mode=table) a stall shorter than the lease costs the
profile nothing; a longer one makes the controller stop the arm itself and the driver say why,
naming the cycles it missed. Streaming (mode=stream) keeps the last velocity through the stall.
"""
from __future__ import annotations

import math
import os
import signal
import time

import numpy as np
import pytest
import rtde_receive

from drivers.interfaces import StageError
from drivers.ur import table
from tests.helpers.ur_trajectories import Polyline

START = (0.45, 0.10, 0.40, 0.0)
WORKSPACE = ((0.2, -0.2, 0.2), (0.7, 0.4, 0.6))
CORNER = 1.0  # s: the path turns 90 degrees here (1 cm at 1 cm/s)


def _l_path() -> Polyline:
    x, y, z, yaw = START
    return Polyline([(x, y, z), (x + 0.01, y, z), (x + 0.01, y + 0.01, z)], speed=0.01)


def _run_with_stall(stage, clock, stall_at: float, stall: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Follow the L path, the driver process stopped for `stall` s from `stall_at` s into it."""
    stage.move_to(START)
    trajectory = _l_path()
    stage.poll()
    t0 = clock.now() + 0.3
    stage.start(trajectory, t0)
    pid = stage.driver_pid
    clock.sleep_until(t0 + stall_at)
    os.kill(pid, signal.SIGSTOP)
    time.sleep(stall)
    os.kill(pid, signal.SIGCONT)
    tau, error = _path_error(stage, clock, trajectory, t0)
    return tau, error, trajectory.duration


def _path_error(stage, clock, trajectory, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """The samples until 0.5 s past the trajectory's end: (time into it, distance from its path)
    for those inside it, the trajectory's t = 0 at clock time t0."""
    samples = []
    while clock.now() < t0 + trajectory.duration + 0.5:
        time.sleep(0.02)
        samples += stage.poll()
    t = np.array([s.t for s in samples])
    pose = np.array([s.pose for s in samples])
    during = (t >= t0) & (t <= t0 + trajectory.duration)
    error = np.linalg.norm(pose[during, :3] - trajectory.position(t[during] - t0)[:, :3], axis=1)
    return t[during] - t0, error


@pytest.mark.slow
def test_a_stall_across_a_corner_leaves_a_table_on_its_profile(start_sim, isolated_stage_factory, clock):
    sim = start_sim()
    stage = isolated_stage_factory(sim.host, workspace=WORKSPACE, mode="table")
    _, error, _ = _run_with_stall(stage, clock, CORNER - 0.1, 0.2)
    assert error.max() < 2e-4  # the arm turned at the corner while the host was stopped
    overruns = stage.describe()["overruns"]
    assert overruns["longest_gap_s"] >= 0.19 and overruns["missed"] >= 90  # the driver saw its own stall


@pytest.mark.slow
def test_a_stall_across_a_corner_costs_a_stream_its_last_velocity(start_sim, isolated_stage_factory, clock):
    sim = start_sim()
    stage = isolated_stage_factory(sim.host, workspace=WORKSPACE, mode="stream")
    tau, error, _ = _run_with_stall(stage, clock, CORNER - 0.1, 0.2)
    # 0.1 s on past the corner at 1 cm/s while the path went the other way: ~1.4 mm
    assert error.max() > 1e-3
    assert np.all(error[tau < CORNER - 0.15] < 2e-4)  # before the stall it followed


@pytest.mark.slow
def test_a_stall_longer_than_the_lease_stops_the_arm_on_the_controller(start_sim, isolated_stage_factory, clock):
    sim = start_sim()
    stage = isolated_stage_factory(sim.host, workspace=WORKSPACE, mode="table")
    watcher = rtde_receive.RTDEReceiveInterface(sim.host, 500.0, ["timestamp", "actual_TCP_speed"])
    try:
        stage.move_to(START)
        t0 = clock.now() + 0.3
        stage.start(_l_path(), t0)
        clock.sleep_until(t0 + 0.5)
        assert math.dist(watcher.getActualTCPSpeed()[:3], (0, 0, 0)) == pytest.approx(0.01, rel=0.1)
        os.kill(stage.driver_pid, signal.SIGSTOP)
        stopped_at = watcher.getTimestamp()
        at_rest = None
        try:
            deadline = time.monotonic() + 1.2
            while time.monotonic() < deadline and at_rest is None:
                if not any(watcher.getActualTCPSpeed()):
                    at_rest = watcher.getTimestamp()
                time.sleep(0.005)
        finally:
            os.kill(stage.driver_pid, signal.SIGCONT)
        # the lease the host last renewed ran out: the controller stopped the arm by itself
        assert at_rest is not None and at_rest - stopped_at < table.LEASE + 0.05
        with pytest.raises(StageError, match=r"did not renew the table's 0.5 s lease \(the host missed \d+ of"):
            for _ in range(100):
                stage.poll()
                time.sleep(0.01)
    finally:
        watcher.disconnect()


@pytest.mark.slow
def test_a_table_ready_after_its_t0_starts_later_and_says_when(start_sim, isolated_stage_factory, clock):
    """Loading the table program takes the controller some cycles, more on a busy host: a t0 it
    misses used to fail the run ('the table program was ready ... after the trajectory was due to
    start'); the table starts when it can, and start() returns that time, which the arm follows."""
    sim = start_sim()
    stage = isolated_stage_factory(sim.host, workspace=WORKSPACE, mode="table")
    stage.move_to(START)
    trajectory = _l_path()
    stage.poll()
    asked = clock.now()  # no lead at all: the program cannot be ready by then
    began = stage.start(trajectory, asked)
    assert began > asked
    _, error = _path_error(stage, clock, trajectory, began)
    assert error.size > 100 and error.max() < 2e-4  # on its profile from the time start() gave
