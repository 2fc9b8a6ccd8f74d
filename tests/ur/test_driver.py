"""URStage against the simulated controller: identity, timestamps, move_to, following, stop."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
import rtde_receive

from drivers.interfaces import LimitError, Stage, StageError
from simulators.ur_sim import kinematics
from drivers.ur import URStage
from drivers.ur.arm_limits import YAW_FOLLOW_TOLERANCE
from drivers.ur.stage import POSITION_GAIN
from tests.helpers.ur_trajectories import Polyline, square

WORKSPACE = ((0.2, -0.2, 0.2), (0.7, 0.4, 0.6))
START = (0.45, 0.10, 0.40, 0.0)
STALL = 0.05  # s between consecutive samples' controller stamps: the host did not run the driver cycle
RECOVERY = 3.0 / POSITION_GAIN  # s for the correction to take a stall's error back


@pytest.fixture(scope="module")
def stage(sim, clock):
    """One connected stage for the module (connect + close cost ~2 s)."""
    s = URStage(sim.host, clock, workspace=WORKSPACE)
    s.connect()
    yield s
    s.close()


@pytest.fixture(autouse=True)
def a_failure_leaves_the_next_test_a_fresh_stage(request):
    """The module shares one stage; a test that fails (on a starved host the controller's RTDE
    watchdog stops the control script) must fail alone, not every test after it: the shared stage
    is connected anew after a failed test (connect uploads the control script again)."""
    yield
    report = getattr(request.node, "report_call", None)
    if report is not None and report.failed and "stage" in request.fixturenames:
        stage = request.getfixturevalue("stage")
        stage.close()
        stage.connect()


def collect(stage, until: float, clock) -> list:
    samples = []
    while clock.now() < until:
        time.sleep(0.02)
        samples += stage.poll()
    return samples


def test_is_a_stage_with_identity_and_limits(stage, sim):
    assert isinstance(stage, Stage) and stage.name == f"ur:{sim.host}"
    info = stage.describe()
    assert info["driver"] == "ur" and info["controller_version"] == "5.11.1.108318"
    assert info["serial_number"] == "20215300001" and info["robot_model"] == "UR5"
    limits = stage.limits()
    assert limits.travel_min == WORKSPACE[0] and limits.travel_max == WORKSPACE[1]
    assert limits.max_velocity == (0.25,) * 3 and limits.max_yaw_rate == 1.0


def test_samples_are_on_the_host_clock_at_the_controller_rate(stage, clock):
    stage.poll()
    time.sleep(0.3)
    now = clock.now()
    samples = stage.poll()
    t = np.array([s.t for s in samples])
    device = np.array([s.device_t for s in samples])
    assert len(samples) > 0.3 * 500 * 0.5  # a loaded host skips some (RTDE keeps only the newest packet)
    # the controller's clock in whole 2 ms cycles, each sample a later one (a loaded host skips some:
    # at a load of 6 the median step was two cycles, so the rate shows in the steps, not their median)
    cycles = np.diff(device) / 0.002
    assert np.allclose(cycles, np.round(cycles), atol=1e-6) and np.round(cycles).min() == 1
    # host time = controller time + the tracked offset (it moves only as a new least-delayed packet
    # shows up); the newest sample is only a few ms old
    offsets = t - device
    assert np.ptp(offsets) < 1e-3
    assert now - 0.05 < t[-1] <= now
    assert stage.actual().device_t >= device[-1]


def test_move_to_arrives_and_reports_the_requested_yaw(stage):
    stage.move_to((0.40, 0.05, 0.35, 0.2))
    pose = stage.actual().pose
    assert pose == pytest.approx((0.40, 0.05, 0.35, 0.2), abs=2e-4)
    stage.move_to(START)
    assert stage.actual().pose == pytest.approx(START, abs=2e-4)


def test_follows_a_translation_and_yaw_square(stage, clock):
    """2 cm square at 1 cm/s with 0.2 rad/s yaw. Bounds: position error max 1 mm, RMS 0.1 mm; yaw
    within the driver's own following tolerance (YAW_FOLLOW_TOLERANCE, what check() lets the
    acceleration limit cost). Unloaded the errors are far below (the arm ramps through each corner
    step at 1 m/s^2 and the correction takes it back); the position margin is for a busy host.

    Yaw is judged where the driver kept its cycle. A host stall (the driver thread, or the
    simulated controller, descheduled) shows as a gap in the samples' controller stamps; meanwhile
    the arm keeps the last commanded velocity, which at a yaw ramp costs yaw_rate x stall, an
    error of the host, not the driver. So: samples from a stall until the correction has taken it
    back are judged against the tolerance plus that share, every other sample against the
    tolerance alone, and most of the run must be of the second kind."""
    stage.move_to(START)
    trajectory = square(START, side=0.02, speed=0.01, yaw_rate=0.2)
    stage.check(trajectory)
    stage.poll()
    t0 = clock.now() + 0.3  # the driver thread is in its steady cycle before the trajectory begins
    stage.start(trajectory, t0)
    samples = collect(stage, t0 + trajectory.duration + 0.3, clock)
    t = np.array([s.t for s in samples])
    device_t = np.array([s.device_t for s in samples])
    actual = np.array([s.pose for s in samples])
    during = (t >= t0) & (t <= t0 + trajectory.duration)
    error = actual[during] - trajectory.position(t[during] - t0)
    position_error = np.linalg.norm(error[:, :3], axis=1)
    assert position_error.max() < 1e-3 and np.sqrt(np.mean(position_error ** 2)) < 1e-4

    gaps = np.diff(device_t)
    stalled = np.zeros(t.size, dtype=bool)
    for k in np.flatnonzero(gaps > STALL):
        stalled |= (device_t >= device_t[k]) & (device_t <= device_t[k + 1] + RECOVERY)
    yaw_error = np.abs(error[:, 3])
    steady = ~stalled[during]
    assert steady.mean() > 0.5, f"the host stalled the driver for most of the run (gaps up to {gaps.max():.3f} s)"
    assert yaw_error[steady].max() < YAW_FOLLOW_TOLERANCE
    host_share = 0.2 * max(gaps.max(), 0.0)  # yaw_rate x the longest stall
    assert yaw_error.max() < YAW_FOLLOW_TOLERANCE + host_share
    end = trajectory.position(trajectory.duration)[0]
    # the last row plays on the controller's cycle (mode=table): a simulator the host starved of CPU
    # plays it late (it says so in its log), so the end is waited for, not assumed after 0.3 s
    deadline = clock.now() + 5.0
    while clock.now() < deadline and math.dist(stage.actual().pose[:3], end[:3]) > 2e-4:
        time.sleep(0.02)
    last = stage.actual().pose
    assert last[:3] == pytest.approx(end[:3], abs=2e-4)  # back at the start corner
    # turned 1.55 rad; a stall in the last ramp leaves its yaw_rate x stall uncorrected when streaming
    # ends (3.4 mrad once beside the shared lane), the host's share as above: mode=table has none
    assert last[3] == pytest.approx(end[3], abs=1e-3 + host_share) and end[3] == pytest.approx(1.55)


def here(stage) -> tuple[float, float, float, float]:
    """The current pose (tests continue from where the last one ended: moveL rotates slowly)."""
    return stage.actual().pose


def test_stop_from_another_thread_halts_a_run(stage, clock):
    x, y, z, yaw = here(stage)
    line = Polyline([(x, y, z), (x + 0.15, y, z)], speed=0.05, yaw0=yaw)
    t0 = clock.now() + 0.2  # the table program is loaded before t0
    stage.start(line, t0)
    # stopped 0.5 s into the line on the clock the line runs on, however long start() took to return
    # (table mode loads its program before t0, streaming returns at once)
    threading.Timer(max(0.0, t0 + 0.5 - clock.now()), stage.stop).start()
    samples = collect(stage, t0 + 1.0, clock)
    stage.stop()  # idempotent, also when already stopped
    stage.stop()
    xs = np.array([s.pose[0] for s in samples])
    t = np.array([s.t for s in samples])
    halted = xs[t > t0 + 0.7]
    assert np.ptp(halted) < 1e-6  # at rest (speedStop at 10 m/s^2 takes 5 ms)
    assert x + 0.05 * 0.4 < halted[0] < x + 0.05 * 0.7
    assert isinstance(stage.poll(), list)  # a stop is not a fault
    stage.move_to((x, y, z, yaw))  # usable again, also right after a stop()


def test_a_table_starts_on_a_controller_cycle_which_start_returns(start_sim, isolated_stage_factory, clock):
    """mode=table: the table's t = 0 is a controller cycle, so start() returns that cycle's clock
    time, the last one at or before the t0 asked for (here 0.55 of a cycle after one). The sample
    of that cycle still shows the arm at rest and the next ones have moved: the setpoints a run logs
    from the returned time are the ones the controller plays, not up to a cycle off them."""
    # a simulator and a driver process of its own: the module's stage holds `sim`, and a second stage in
    # this process would starve its driver thread (ur_rtde's constructors hold the GIL) past the watchdog
    stage = isolated_stage_factory(start_sim().host, workspace=WORKSPACE, mode="table")
    stage.move_to(START)
    time.sleep(0.2)  # move_to ends within its tolerance of the target: the arm at rest after its last ms
    stage.poll()
    x, y, z, yaw = here(stage)
    line = Polyline([(x, y, z), (x + 0.005, y, z)], speed=0.01, yaw0=yaw)
    period = 1.0 / stage.describe()["frequency"]
    asked = stage.actual().t + 0.3 + 0.55 * period  # a sample's time is a controller cycle's
    t0 = stage.start(line, asked)
    assert t0 == pytest.approx(asked - 0.55 * period, abs=0.25 * period)
    samples = collect(stage, t0 + line.duration + 0.1, clock)
    t = np.array([s.t for s in samples])
    moved = np.abs(np.array([s.pose[0] for s in samples]) - x) > 1e-9
    # the driver reads the newest packet each cycle, so a loaded host may skip the first moved one
    assert not moved[t <= t0 + 0.5 * period].any() and moved[t >= t0 + 0.75 * period].all()


def test_stop_interrupts_move_to(stage):
    x, y, z, yaw = here(stage)
    threading.Timer(0.2, stage.stop).start()
    started = time.monotonic()
    with pytest.raises(StageError, match="interrupted by stop"):
        stage.move_to((0.25, -0.15, 0.25, yaw))
    assert time.monotonic() - started < 0.5
    moved = math.dist(here(stage)[:3], (x, y, z))
    assert 0.01 < moved < 0.2  # it had started and stopped short
    stage.move_to((x, y, z, yaw))


def test_start_refuses_when_not_at_the_start(stage, clock):
    x, y, z, yaw = here(stage)
    elsewhere = square((x + 0.01, y, z, yaw), 0.01, 0.01, 0.0, yaw_ramp=0.0)
    with pytest.raises(StageError, match="move_to it first"):
        stage.start(elsewhere, clock.now())


def test_move_to_outside_the_workspace_is_a_limit_error(stage):
    with pytest.raises(LimitError, match="z = 0.1000 m is outside the workspace"):
        stage.move_to((0.4, 0.1, 0.1, 0.0))


def test_virtual_clock_is_refused(sim):
    from drivers.clock import VirtualClock
    with pytest.raises(StageError, match="real clock"):
        URStage(sim.host, VirtualClock()).connect()


def test_base_pose_sets_origin_and_yaw_reference(start_sim, clock):
    own = start_sim()
    home = kinematics.forward(kinematics.HOME_Q)[1]
    reference = kinematics.rotvec_to_matrix([0, 0, -0.1]) @ home  # tool down, turned 0.1 rad from home
    base = (0.40, 0.10, 0.40, *kinematics.matrix_to_rotvec(reference))
    stage = URStage(own.host, clock, base_pose=base)
    stage.connect()
    try:
        assert stage.actual().pose[3] == pytest.approx(0.1)  # yaw is measured from base_pose's rotation
        stage.move_to((0.01, 0.02, -0.03, 0.2))
        r = rtde_receive.RTDEReceiveInterface(own.host, 500.0, ["timestamp", "actual_TCP_pose"])
        tcp = r.getActualTCPPose()
        r.disconnect()
        assert tcp[:3] == pytest.approx([0.41, 0.12, 0.37], abs=2e-4)
        expected = kinematics.rotvec_to_matrix([0, 0, 0.2]) @ reference
        assert kinematics.rotvec_to_matrix(tcp[3:]) == pytest.approx(expected, abs=2e-3)
    finally:
        stage.close()
