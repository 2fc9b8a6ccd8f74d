"""Faults: the controller dies, freezes or safety-stops mid-run; nothing or a silent peer listens;
the host process dies (the controller's RTDE watchdog must stop the arm)."""
from __future__ import annotations

import signal
import socket
import subprocess
import sys
import textwrap
import time

import pytest
import rtde_receive

from simulators.ur_sim.process import unused_loopback
from tests.helpers import ROOT, child_env
from tests.helpers.ur_helpers import run_python, wait_for
from drivers.interfaces import StageError
from tests.helpers.ur_trajectories import Polyline


def run_line(stage, clock, length: float = 0.1, speed: float = 0.02) -> float:
    """Start a straight run in -x from where the arm is; returns its t0."""
    x, y, z, yaw = stage.actual().pose
    t0 = clock.now() + 0.02
    stage.start(Polyline([(x, y, z), (x - length, y, z)], speed=speed, yaw0=yaw), t0)
    return t0


def poll_until_error(stage, timeout: float) -> tuple[StageError | None, float]:
    started = time.monotonic()
    while time.monotonic() - started < timeout:
        try:
            stage.poll()
        except StageError as exc:
            return exc, time.monotonic() - started
        time.sleep(0.005)
    return None, timeout


def dashboard(host: str, command: str) -> str:
    with socket.create_connection((host, 29999), timeout=2.0) as sock:
        reader = sock.makefile("r")
        reader.readline()
        sock.sendall(command.encode() + b"\n")
        return reader.readline().strip()


# ur_rtde itself reports a lost link; its reconnect can instead crash the driver's process, which
# the rig sees as the same fault (drivers/isolated.py). Either way: a StageError, within a second.
LINK_LOST = ("lost the RTDE connection", "no RTDE data", "driver process died")


def test_controller_killed_mid_run(start_sim, isolated_stage_factory, clock):
    sim = start_sim()
    stage = isolated_stage_factory(sim.host)
    run_line(stage, clock)
    time.sleep(0.3)
    assert stage.poll()
    sim.kill()
    error, after = poll_until_error(stage, timeout=3.0)
    assert error is not None and after < 1.0, after
    assert any(text in str(error) for text in LINK_LOST), error
    started = time.monotonic()
    stage.stop()
    stage.close()
    assert time.monotonic() - started < 3.0
    with pytest.raises(StageError, match="closed"):
        stage.poll()


def test_controller_frozen_mid_run(start_sim, isolated_stage_factory, clock):
    sim = start_sim()
    stage = isolated_stage_factory(sim.host)
    run_line(stage, clock)
    time.sleep(0.3)
    sim.proc.send_signal(signal.SIGSTOP)
    try:
        error, after = poll_until_error(stage, timeout=3.0)
        assert error is not None and "no RTDE data" in str(error) and after < 1.0, (error, after)
        started = time.monotonic()
        stage.stop()
        stage.close()  # ur_rtde's own threads give up on the frozen peer after their 2.5 s deadlines
        assert time.monotonic() - started < 8.0
    finally:
        sim.proc.send_signal(signal.SIGCONT)


@pytest.mark.parametrize("flag, message, status", [
    ("--protective-stop-after", "protective stop", "PROTECTIVE_STOP"),
    ("--emergency-stop-after", "emergency stop", "ROBOT_EMERGENCY_STOP"),
])
def test_safety_stop_mid_run(start_sim, stage_factory, clock, flag, message, status):
    sim = start_sim(flag, "0.5")
    stage = stage_factory(sim.host)
    t0 = run_line(stage, clock)
    error, _ = poll_until_error(stage, timeout=3.0)
    assert error is not None and message in str(error)
    assert clock.now() - t0 < 0.5 + 0.3  # noticed within a few cycles of the stop
    assert dashboard(sim.host, "safetystatus") == f"Safetystatus: {status}"
    with pytest.raises(StageError, match=message):
        stage.move_to((0.40, 0.10, 0.40, 0.0))  # faults are sticky until close() + connect()


def test_nothing_listening_is_a_clear_error_at_once(clock):
    from drivers.ur import URStage
    host = unused_loopback()
    started = time.monotonic()
    with pytest.raises(StageError, match=f"cannot connect to {host}:30004: Connection refused"):
        URStage(host, clock).connect()
    assert time.monotonic() - started < 1.0


def test_nothing_listening_raw_ur_rtde_in_a_subprocess():
    """The real client on an empty address, guarded by a subprocess timeout: fails fast, no hang."""
    host = unused_loopback()
    result = run_python(textwrap.dedent(f"""
        import time, rtde_receive
        started = time.monotonic()
        try:
            rtde_receive.RTDEReceiveInterface("{host}")
        except RuntimeError as exc:
            print(f"{{time.monotonic() - started:.3f}} {{exc}}")
    """), timeout=20)
    seconds, text = result.stdout.strip().split(" ", 1)
    assert float(seconds) < 1.0 and text == f"Error: Could not connect to: {host} at 30004, verify the IP"


def test_silent_peer_times_out_in_the_preflight(clock):
    """Accepts (the kernel completes the handshake on a listening socket) but never answers:
    ur_rtde's constructor would block forever holding the GIL; the driver gives up after 2 s."""
    from drivers.ur import URStage
    host = unused_loopback()
    listener = socket.socket()
    listener.bind((host, 30004))
    listener.listen(4)
    try:
        started = time.monotonic()
        with pytest.raises(StageError, match="did not answer the RTDE handshake within 2 s"):
            URStage(host, clock).connect()
        assert time.monotonic() - started < 3.0
    finally:
        listener.close()


def test_rtde_watchdog_stops_the_arm_when_the_host_process_dies(start_sim):
    sim = start_sim()
    child = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from drivers.clock import MonotonicClock
        from drivers.ur import URStage
        from tests.helpers.ur_trajectories import Polyline
        clock = MonotonicClock()
        stage = URStage("{sim.host}", clock)
        stage.connect()
        x, y, z, yaw = stage.actual().pose
        stage.start(Polyline([(x, y, z), (x - 0.2, y, z)], speed=0.05, yaw0=yaw), clock.now())
        time.sleep(0.3)
        print("running", flush=True)
        time.sleep(60)
    """)], cwd=ROOT, stdout=subprocess.PIPE, text=True, env=child_env())
    try:
        assert child.stdout.readline().strip() == "running"
        watch = rtde_receive.RTDEReceiveInterface(sim.host, 500.0, ["timestamp", "actual_TCP_speed", "runtime_state"])
        assert watch.getActualTCPSpeed()[0] == pytest.approx(-0.05, abs=0.01)
        child.kill()  # no close(), no atexit: the arm keeps its last speedL until the watchdog trips
        killed = time.monotonic()
        assert wait_for(lambda: watch.getRuntimeState() == 1 and watch.getActualTCPSpeed() == [0.0] * 6, 2.0)
        assert time.monotonic() - killed < 0.5 + 0.3
        watch.disconnect()
    finally:
        child.kill()
        child.wait()
        child.stdout.close()
