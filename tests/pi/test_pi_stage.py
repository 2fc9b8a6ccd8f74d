"""PIStage against the simulated controller: setup, checks, streaming, wave mode, stop, faults."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import serial

from drivers.clock import VirtualClock
from drivers.interfaces import LimitError, Stage, StageError
from drivers.pi_gcs import GCSLimitError, GCSProtocolError, GCSTimeout, PIStage
from tests.helpers.pi_trajectories import Circle, Line, Yaw

LAG = 1e-3  # s, the simulator's default closed-loop time constant


def collect(stage: PIStage, until: float, clock) -> list:
    samples = []
    while clock.now() < until:
        time.sleep(0.02)
        samples += stage.poll()
    return samples + stage.poll()


def run(stage: PIStage, trajectory, clock, lead: float = 0.3, tail: float = 0.2) -> tuple[float, list]:
    stage.move_to(trajectory.position(np.zeros(1))[0])
    t0 = clock.now() + lead
    stage.start(trajectory, t0)
    return t0, collect(stage, t0 + trajectory.duration + tail, clock)


def test_connect_reads_identity_axes_and_limits(sim, stage_factory):
    stage = stage_factory(sim.pty)
    assert isinstance(stage, Stage)
    lim = stage.limits()
    assert lim.travel_min == (0.0, 0.0, 0.0) and lim.travel_max == (100e-6, 100e-6, 100e-6)
    assert lim.max_velocity == (1e-3, 1e-3, 1e-3)  # the controller's VEL? (1000 um/s)
    assert lim.max_acceleration == (0.5, 0.5, 0.5) and lim.max_yaw_rate == 0
    info = stage.describe()
    assert info["driver"] == "pi_gcs" and info["port"] == sim.pty and "E-727" in info["idn"]
    assert info["axes"] == ["1", "2", "3"] and info["mode"] == "stream"


def test_velocity_setting_is_written_to_the_controller(sim, stage_factory):
    stage = stage_factory(sim.pty, max_velocity=5e-6, axes=["3", "1", "2"])
    assert stage.limits().max_velocity == (5e-6, 5e-6, 5e-6)
    stage.move_to([1e-6, 2e-6, 3e-6])
    (x, y, z, _) = stage.actual().pose
    assert (x, y, z) == pytest.approx((1e-6, 2e-6, 3e-6), abs=1e-8)  # x is controller axis 3
    with pytest.raises(LimitError, match="x velocity 6.000 um/s .* exceeds the limit 5.000 um/s"):
        stage.check(Line([10e-6, 10e-6, 10e-6], [6e-6, 0, 0], 1.0))


def test_controller_refusing_a_velocity_is_a_clear_error(sim, stage_factory):
    with pytest.raises(GCSLimitError, match="PI error 8 \\(velocity out of limits\\) after 'VEL 1 20000.000000"):
        stage_factory(sim.pty, max_velocity=20e-3)


@pytest.mark.parametrize("trajectory, message", [
    (Line([90e-6, 50e-6, 50e-6], [6e-6, 0, 0], 2.0), "x reaches 100.002 um at t=1.667 s, outside the travel"),
    (Line([50e-6, 1e-6, 50e-6], [0, -1e-6, 0], 2.0), "y reaches -0.001 um at t=1.001 s"),
    (Line([10e-6, 10e-6, 10e-6], [0, 0, 6e-3], 0.01),
     "z velocity 6000.000 um/s .* exceeds the limit 5000.000 um/s"),
    (Circle([50e-6, 50e-6, 50e-6], 10e-6, 250.0, 0.1),
     "x acceleration 0.62[0-9] m/s\\^2 at t=.* exceeds the limit 0.5 m/s\\^2"),
    (Yaw([50e-6, 50e-6, 50e-6], [0, 0, 0], 1.0), "no yaw axis"),
])
def test_check_refuses_before_any_motion(sim, stage_factory, trajectory, message):
    stage = stage_factory(sim.pty, max_velocity=5e-3)
    stage.move_to([20e-6, 20e-6, 20e-6])
    with pytest.raises(LimitError, match=message):
        stage.check(trajectory)
    with pytest.raises(LimitError, match=message):
        stage.start(trajectory, stage.clock.now() + 0.1)
    time.sleep(0.05)
    assert stage.actual().pose[:3] == pytest.approx((20e-6, 20e-6, 20e-6), abs=1e-9)


def test_move_outside_travel_surfaces_error_7(sim, stage_factory):
    stage = stage_factory(sim.pty)
    with pytest.raises(GCSLimitError) as info:
        stage.move_to([150e-6, 0, 0])
    assert info.value.code == 7 and isinstance(info.value, LimitError) and isinstance(info.value, StageError)
    assert "PI error 7 (position out of limits) after 'MOV 1 150.000000 2 0.000000 3 0.000000'" in str(info.value)
    assert sim.pty in str(info.value)
    assert stage.actual().pose == (0.0, 0.0, 0.0, 0.0)
    with pytest.raises(LimitError, match="no yaw axis"):
        stage.move_to([1e-6, 0, 0, 0.1])


def test_stream_constant_velocity_follows_within_0_2_um(sim, stage_factory, clock):
    stage = stage_factory(sim.pty, mode="stream", rate_hz=100.0)
    trajectory = Line([20e-6, 30e-6, 40e-6], [6e-6, 0, 0], 2.0)
    t0, samples = run(stage, trajectory, clock)
    assert 180 <= len(samples) <= 202
    t = np.array([s.t for s in samples])
    pose = np.array([s.pose for s in samples])
    assert np.all(np.diff(t) > 0) and all(s.device_t is None for s in samples)
    assert t[0] == pytest.approx(t0, abs=0.02) and t[-1] == pytest.approx(t0 + 2.0, abs=0.03)
    expected = trajectory.position(np.clip(t - t0 - LAG, 0, 2.0))
    error = np.max(np.abs(pose - expected), axis=1)
    # within 0.2 um whenever the host keeps the 100 Hz schedule; a stall of the shared test machine
    # (a gap of 25 ms or more between samples) delays the MOVs for real, so the 50 ms after one are
    # held to 1 um only, and may be no more than a few of them
    gap_ends = t[1:][np.diff(t) > 0.025]
    after_stall = np.array([np.any((t_k >= gap_ends) & (t_k < gap_ends + 0.05)) for t_k in t])
    assert after_stall.mean() < 0.1, f"{after_stall.sum()} of {len(t)} samples just after host stalls"
    assert np.max(error[~after_stall]) < 0.2e-6
    assert np.max(error) < 1e-6
    assert pose[-1][0] == pytest.approx(32e-6, abs=0.1e-6)


def test_wave_mode_follows_a_circle_from_the_recorder(sim, stage_factory, clock):
    stage = stage_factory(sim.pty, mode="wave", rate_hz=100.0)
    circle = Circle([50e-6, 50e-6, 50e-6], 10e-6, np.pi, 2.0)
    t0, samples = run(stage, circle, clock)
    assert len(samples) == 201  # every 10 ms, 0..2 s inclusive
    device_t = np.array([s.device_t for s in samples])
    np.testing.assert_allclose(device_t, np.arange(201) * 0.01, atol=1e-12)
    t = np.array([s.t for s in samples])
    assert t[0] == pytest.approx(t0, abs=0.01)
    np.testing.assert_allclose(t - t[0], device_t, atol=1e-9)
    pose = np.array([s.pose for s in samples])
    expected = circle.position(np.clip(device_t - LAG, 0, 2.0))
    assert np.max(np.abs(pose - expected)) < 0.05e-6
    radius = np.hypot(pose[:, 0] - 50e-6, pose[:, 1] - 50e-6)
    assert np.max(np.abs(radius - 10e-6)) < 0.05e-6
    info = stage.describe()
    assert info["servo_time_s"] == 5e-5
    assert info["last_wave"] == {"wtr": 200, "points": 201, "rtr": 200, "records": 201, "dt": pytest.approx(0.01)}
    stage.move_to([50e-6, 50e-6, 50e-6])  # the generators were released: MOV works again


def test_a_wave_whose_upload_outlasts_the_lead_starts_later_and_says_when(sim, stage_factory, clock):
    """On a busy host the wave's upload can take longer than the caller's lead (it failed the run:
    'wave upload finished 0.077 s after the wave was due to start'); the wave starts when it can,
    and start() returns that time, which the samples confirm."""
    stage = stage_factory(sim.pty, mode="wave", rate_hz=100.0)
    circle = Circle([50e-6, 50e-6, 50e-6], 10e-6, np.pi, 1.0)
    stage.move_to(circle.position(np.zeros(1))[0])
    asked = clock.now()  # no lead at all: the upload must outlast it
    began = stage.start(circle, asked)
    assert began > asked + 0.04  # at least the start margin after the upload
    samples = collect(stage, began + circle.duration + 0.2, clock)
    t = np.array([s.t for s in samples])
    assert t[0] == pytest.approx(began, abs=0.01)  # the recorder's first sample is the wave's start
    pose = np.array([s.pose for s in samples])
    expected = circle.position(np.clip(t - began - LAG, 0, 1.0))
    assert np.max(np.abs(pose - expected)) < 0.1e-6


def test_a_playing_wave_says_where_the_controller_has_the_stage(sim, stage_factory, clock):
    """planned_pose(t) is the wave on the controller's clock: the data recorder's samples, read
    later, are where it said (within the servo's lag); before the wave and after stop(), None."""
    stage = stage_factory(sim.pty, mode="wave", rate_hz=100.0)
    circle = Circle([50e-6, 50e-6, 50e-6], 10e-6, np.pi, 1.0)
    stage.move_to(circle.position(np.zeros(1))[0])
    assert stage.planned_pose(clock.now()) is None
    t0 = stage.start(circle, clock.now() + 0.3)
    asked, samples = [], []
    while clock.now() < t0 + 0.9:
        time.sleep(0.02)
        samples += stage.poll()
        now = clock.now()
        if now > t0 and (plan := stage.planned_pose(now)) is not None:
            asked.append((now, plan))
    stage.stop()
    assert stage.planned_pose(clock.now()) is None
    samples += stage.poll()
    t = np.array([s.t for s in samples])
    pose = np.array([s.pose for s in samples])
    asked = [(when, plan) for when, plan in asked if when + LAG <= t[-1]]  # the recorder read so far
    assert len(asked) > 20
    for when, plan in asked:
        there = [np.interp(when + LAG, t, pose[:, j]) for j in range(3)]
        assert np.max(np.abs(np.asarray(plan[:3]) - there)) < 0.1e-6


def test_a_wave_uploaded_within_the_lead_starts_at_t0(sim, stage_factory, clock):
    stage = stage_factory(sim.pty, mode="wave", rate_hz=100.0)
    line = Line([10e-6, 10e-6, 10e-6], [6e-6, 0, 0], 0.5)
    stage.move_to(line.position(np.zeros(1))[0])
    t0 = clock.now() + 1.0
    assert stage.start(line, t0) == t0
    collect(stage, t0 + 0.7, clock)


@pytest.mark.parametrize("mode", ["stream", "wave"])
def test_actual_while_running_is_the_drivers_newest_sample_not_another_query(sim, stage_factory, clock, mode):
    """A simulated camera asks actual() every frame; queued on the serial link behind a wave's
    recorder reads, its frames stalled on a busy host. While a trajectory runs, actual() is the
    newest sample the driver read itself (poll() then hands out the same sample); at rest, and
    after stop(), it asks the controller."""
    stage = stage_factory(sim.pty, mode=mode, rate_hz=100.0)
    line = Line([10e-6, 10e-6, 10e-6], [6e-6, 0, 0], 1.0)
    stage.move_to(line.position(np.zeros(1))[0])
    t0 = stage.start(line, clock.now() + 0.3)
    clock.sleep_until(t0 + 0.5)
    seen = [stage.actual() for _ in range(5)]
    delivered = {s.t for s in stage.poll()}
    assert all(s.t in delivered for s in seen)
    clock.sleep_until(t0 + line.duration + 0.2)
    stage.poll()
    at_rest = stage.actual()
    assert at_rest.t not in {s.t for s in seen} and at_rest.t > t0 + line.duration


def test_socket_transport_streams(start_sim, stage_factory, clock):
    sim = start_sim("--tcp", "0")
    stage = stage_factory(f"socket://{sim.tcp}", rate_hz=50.0)
    trajectory = Line([10e-6, 10e-6, 10e-6], [0, 6e-6, 0], 0.5)
    t0, samples = run(stage, trajectory, clock)
    pose = np.array([s.pose for s in samples])
    expected = trajectory.position(np.clip(np.array([s.t for s in samples]) - t0 - LAG, 0, 0.5))
    assert len(samples) >= 20
    assert np.max(np.abs(pose - expected)) < 0.2e-6


@pytest.mark.parametrize("mode", ["stream", "wave"])
def test_stop_from_another_thread_freezes_motion(sim, stage_factory, clock, mode):
    stage = stage_factory(sim.pty, mode=mode)
    trajectory = Line([10e-6, 10e-6, 10e-6], [20e-6, 0, 0], 3.0)
    stage.move_to(trajectory.position(np.zeros(1))[0])
    stage.start(trajectory, clock.now() + 0.2)
    time.sleep(0.6)
    stopper = threading.Thread(target=stage.stop)
    stopper.start()
    stopper.join(2)
    stage.stop()  # idempotent
    x1 = stage.actual().pose[0]
    time.sleep(0.1)
    assert stage.actual().pose[0] == pytest.approx(x1, abs=1e-9)
    assert 11e-6 < x1 < 20e-6
    stage.poll()  # a commanded stop is not a fault
    stage.move_to([5e-6, 5e-6, 5e-6])  # error 10 from our own stop is not reported as a failure
    assert stage.actual().pose[:3] == pytest.approx((5e-6, 5e-6, 5e-6), abs=1e-8)


def test_start_refuses_when_not_at_the_start(sim, stage_factory, clock):
    stage = stage_factory(sim.pty)
    with pytest.raises(StageError, match="20.000 um from the trajectory's start .* move_to it first"):
        stage.start(Line([20e-6, 0, 0], [1e-6, 0, 0], 1.0), clock.now() + 0.1)


def test_start_while_running_and_move_while_running_are_refused(sim, stage_factory, clock):
    stage = stage_factory(sim.pty)
    trajectory = Line([10e-6, 10e-6, 10e-6], [1e-6, 0, 0], 1.0)
    stage.move_to(trajectory.position(np.zeros(1))[0])
    stage.start(trajectory, clock.now() + 0.1)
    with pytest.raises(StageError, match="already running"):
        stage.start(trajectory, clock.now() + 0.1)
    with pytest.raises(StageError, match="while a trajectory is running"):
        stage.move_to([1e-6, 1e-6, 1e-6])


def test_controller_killed_mid_run_raises_within_the_timeout(sim, stage_factory, clock):
    stage = stage_factory(sim.pty, timeout=0.5)
    trajectory = Line([10e-6, 10e-6, 10e-6], [6e-6, 0, 0], 3.0)
    stage.move_to(trajectory.position(np.zeros(1))[0])
    stage.start(trajectory, clock.now() + 0.1)
    time.sleep(0.4)
    assert stage.poll()
    sim.kill()
    killed = time.monotonic()
    with pytest.raises(StageError, match=f"PI controller on {sim.pty}: connection lost") as info:
        while True:
            stage.poll()
            assert time.monotonic() - killed < 0.5 + 0.2, "no StageError within the timeout"
            time.sleep(0.01)
    assert isinstance(info.value, StageError)
    stage.stop()  # safe on a dead link
    stage.close()
    stage.close()


def test_controller_killed_during_wave_raises(sim, stage_factory, clock):
    stage = stage_factory(sim.pty, mode="wave", timeout=0.5)
    circle = Circle([50e-6, 50e-6, 50e-6], 10e-6, np.pi, 3.0)
    stage.move_to(circle.position(np.zeros(1))[0])
    stage.start(circle, clock.now() + 0.2)
    time.sleep(0.5)
    sim.kill()
    killed = time.monotonic()
    with pytest.raises(StageError, match="connection lost"):
        while time.monotonic() - killed < 0.7:
            stage.poll()
            time.sleep(0.01)


def test_garbage_controller_is_a_clear_error(start_sim, clock):
    sim = start_sim("--garbage")
    stage = PIStage(sim.pty, clock, timeout=0.5)
    t = time.monotonic()
    with pytest.raises(GCSProtocolError, match=f"PI controller on {sim.pty}: garbage in reply to '\\*IDN\\?'"):
        stage.connect()
    assert time.monotonic() - t < 0.5
    with pytest.raises(StageError, match="not connected"):
        stage.limits()


def test_silent_controller_times_out_clearly(start_sim, clock):
    sim = start_sim("--silent")
    stage = PIStage(sim.pty, clock, timeout=0.3)
    t = time.monotonic()
    with pytest.raises(GCSTimeout, match=f"PI controller on {sim.pty}: no complete reply to '\\*IDN\\?' within 0.3 s"):
        stage.connect()
    assert 0.3 <= time.monotonic() - t < 0.6


@pytest.mark.parametrize("url, message", [
    ("/dev/does-not-exist-pi", "cannot open the port: .*No such file or directory"),
    ("socket://127.0.0.1:1", "cannot open the port: .*[Cc]onnection refused"),
])
def test_wrong_port_is_a_clear_error_without_hanging(url, message, clock):
    stage = PIStage(url, clock, timeout=0.5)
    t = time.monotonic()
    with pytest.raises(StageError, match=f"PI controller on {url}: {message}"):
        stage.connect()
    assert time.monotonic() - t < 0.5


def test_settings_are_validated_and_virtual_clock_refused(sim):
    with pytest.raises(ValueError, match="mode must be 'stream' or 'wave'"):
        PIStage(sim.pty, VirtualClock(), mode="fast")
    with pytest.raises(ValueError, match="rate_hz must be > 0"):
        PIStage(sim.pty, VirtualClock(), rate_hz=0)
    with pytest.raises(StageError, match="needs a real-time clock"):
        PIStage(sim.pty, VirtualClock()).connect()


def test_connect_after_a_client_left_a_partial_line(sim, stage_factory):
    leftover = serial.serial_for_url(sim.pty, timeout=0)
    leftover.write(b"MOV 1 ")  # never finished
    leftover.close()
    stage = stage_factory(sim.pty)
    assert "E-727" in stage.describe()["idn"]
    assert stage.actual().pose == (0.0, 0.0, 0.0, 0.0)


def test_second_driver_on_the_same_port_is_refused(sim, stage_factory, clock):
    stage_factory(sim.pty)
    with pytest.raises(StageError, match="cannot open the port: .*lock"):
        PIStage(sim.pty, clock).connect()
