"""The simulated controller against the real ur_rtde client (and raw sockets where exact bytes matter)."""
from __future__ import annotations

import math
import socket
import struct
import threading
import time

import numpy as np
import pytest
import rtde_control
import rtde_receive

from tests.helpers.ur_helpers import RawRTDE, wait_for
from simulators.ur_sim import kinematics

# What ur_rtde 1.6.5's RTDEReceiveInterface asks a 5.11 controller for by default (58 names)
DEFAULT_RECEIVE = (
    "timestamp target_q target_qd target_qdd target_current target_moment actual_q actual_qd actual_current "
    "joint_control_output actual_TCP_pose actual_TCP_speed actual_TCP_force target_TCP_pose target_TCP_speed "
    "actual_digital_input_bits joint_temperatures actual_execution_time robot_mode joint_mode safety_mode "
    "actual_tool_accelerometer speed_scaling target_speed_fraction actual_momentum actual_main_voltage "
    "actual_robot_voltage actual_robot_current actual_joint_voltage actual_digital_output_bits runtime_state "
    "standard_analog_input0 standard_analog_input1 standard_analog_output0 standard_analog_output1 "
    "robot_status_bits safety_status_bits ft_raw_wrench payload payload_cog payload_inertia "
    "output_int_register_2").split() + [f"output_int_register_{i}" for i in range(12, 20)] + \
    [f"output_double_register_{i}" for i in range(12, 20)]


def rotation(pose) -> np.ndarray:
    return kinematics.rotvec_to_matrix(pose[3:])


@pytest.fixture
def raw(sim):
    client = RawRTDE(sim.host)
    yield client
    client.close()


@pytest.fixture(scope="module")
def receive(sim):
    """One receive interface (default variables) for the module: each connect/disconnect costs ~1 s."""
    r = rtde_receive.RTDEReceiveInterface(sim.host)
    yield r
    r.disconnect()


@pytest.fixture(scope="module")
def control(sim):
    c = rtde_control.RTDEControlInterface(sim.host)
    yield c
    c.stopScript()
    c.disconnect()


def test_rtde_version_and_recipes(raw):
    assert raw.request("V", struct.pack(">H", 2)) == b"\x01"
    assert struct.unpack(">IIII", raw.request("v")) == (5, 11, 1, 108318)
    reply = raw.request("O", struct.pack(">d", 500.0) + (",".join(DEFAULT_RECEIVE) + ",").encode())
    types = reply[1:].decode().split(",")
    assert reply[0] == 1 and len(types) == 58 and "NOT_FOUND" not in types
    assert dict(zip(DEFAULT_RECEIVE, types))["joint_mode"] == "VECTOR6INT32"
    assert dict(zip(DEFAULT_RECEIVE, types))["payload_cog"] == "VECTOR3D"
    bad = raw.request("O", struct.pack(">d", 500.0) + b"timestamp,no_such_variable,")
    assert bad[0] == 0 and bad[1:].decode().split(",") == ["DOUBLE", "NOT_FOUND"]
    inputs = raw.request("I", b"input_int_register_30,input_double_register_30,")
    assert inputs[0] == 1 and inputs[1:] == b"INT32,DOUBLE"
    # nothing is streamed before S; after it, U packets for recipe 1 at 500 Hz
    assert raw.request("S") == b"\x01"
    first = raw.receive("U")
    second = raw.receive("U")
    (t1,), (t2,) = struct.unpack(">d", first[1:9]), struct.unpack(">d", second[1:9])
    assert first[0] == 1 and t2 - t1 == pytest.approx(0.002)


def test_receive_interface_default_variables(receive):
    assert receive.isConnected()
    t0 = receive.getTimestamp()
    time.sleep(0.05)
    assert receive.getTimestamp() - t0 == pytest.approx(0.05, abs=0.03)  # controller time advances
    assert receive.getActualQ() == pytest.approx(kinematics.HOME_Q, abs=1e-6)
    pose = receive.getActualTCPPose()
    assert pose[:3] == pytest.approx([0.4919, 0.1333, 0.4879], abs=1e-4)
    assert rotation(pose)[:, 2] == pytest.approx([0, 0, -1], abs=1e-9)  # tool points down
    assert receive.getActualToolAccelerometer() == pytest.approx([0, 0, -9.81], abs=1e-6)
    assert receive.getRobotMode() == 7 and receive.getSafetyMode() == 1
    assert receive.getJointMode() == [253] * 6
    assert receive.getSafetyStatusBits() == 1
    assert receive.getActualMainVoltage() == 48.0
    assert len(receive.getPayloadCog()) == 3 and len(receive.getPayloadInertia()) == 6
    # fields late in the packet decode in place only if every earlier size matched the client's
    assert receive.getOutputDoubleRegister(19) == 0.0
    assert receive.getJointTemperatures()[0] == pytest.approx(31.0)


def test_control_handshake_uploads_script(sim, receive, control):
    assert control.isConnected() and control.isProgramRunning()
    assert receive.getRuntimeState() == 2
    assert control.getRobotStatus() & 0b11 == 0b11  # powered, program running


class Trace:
    """Every U packet of one 500 Hz output recipe, read by a raw client in a thread: what the
    controller did cycle by cycle, however late the test's own ur_rtde calls ran on a busy host."""

    NAMES = ["timestamp", "actual_TCP_pose", "actual_TCP_speed", "actual_q", "actual_qd"]

    def __init__(self, host: str) -> None:
        self.raw = RawRTDE(host)
        self.raw.request("V", struct.pack(">H", 2))
        self.raw.request("O", struct.pack(">d", 500.0) + (",".join(self.NAMES) + ",").encode())
        self.raw.request("S")
        self.rows: list[tuple] = []
        self.unpack = struct.Struct(">B25d").unpack
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        try:
            while True:
                self.rows.append(self.unpack(self.raw.receive("U"))[1:])
        except (OSError, AssertionError, struct.error):
            return

    def stop(self) -> dict[str, np.ndarray]:
        time.sleep(0.05)  # a few more cycles at rest
        self.raw.sock.shutdown(socket.SHUT_RDWR)
        self.thread.join(2.0)
        self.raw.close()
        rows = np.array(self.rows)
        return {"t": rows[:, 0], "pose": rows[:, 1:7], "speed": rows[:, 7:13], "q": rows[:, 13:19],
                "qd": rows[:, 19:25]}


def stream(control, n: int, command, *args) -> None:
    for _ in range(n):
        cycle = control.initPeriod()
        command(*args)
        control.waitPeriod(cycle)


def cycles_between(t: np.ndarray, mask: np.ndarray) -> int:
    """Controller cycles from the first to the last True (inclusive)."""
    idx = np.flatnonzero(mask)
    return round((t[idx[-1]] - t[idx[0]]) / 0.002) + 1


def test_speedl_integrates_translation_and_yaw(sim, control):
    v, w, accel, decel, dt = np.array([0.02, -0.01, 0.005]), 0.3, 5.0, 10.0, 0.002
    trace = Trace(sim.host)
    stream(control, 400, control.speedL, [*v, 0.0, 0.0, w], accel, dt)
    assert control.speedStop(decel)
    data = trace.stop()
    speed, pose = data["speed"], data["pose"]
    assert np.allclose(np.diff(data["t"]), dt)  # every cycle seen
    cruise = np.all(np.abs(speed - [*v, 0, 0, w]) < 1e-12, axis=1)
    assert cruise.sum() > 200
    # ramps at the given rates: rotation 0.3 rad/s at 5 rad/s^2 up = 30 cycles, at 10 down = 15
    turning = np.abs(speed[:, 5]) > 0
    t = data["t"]
    ramp_up = t[np.flatnonzero(cruise)[0]] - t[np.flatnonzero(turning)[0]]
    assert ramp_up / dt == pytest.approx(w / accel / dt - 1, abs=1)  # the first turning sample is 1 cycle in
    assert cycles_between(t, turning) - cycles_between(t, cruise) == pytest.approx(w / accel / dt + w / decel / dt,
                                                                                  abs=2)
    # the pose is the integral of the reported velocity, translation and rotation about base z
    assert pose[-1, :3] - pose[0, :3] == pytest.approx(speed[1:, :3].sum(axis=0) * dt, abs=1e-9)
    turn = rotation(pose[-1]) @ rotation(pose[0]).T
    assert turn[2, 2] == pytest.approx(1.0, abs=1e-9)
    assert math.atan2(turn[1, 0], turn[0, 0]) == pytest.approx(speed[1:, 5].sum() * dt, abs=1e-9)
    assert np.all(speed[-5:] == 0.0)


def test_movel_reaches_pose_at_its_speed(sim, receive, control):
    start = receive.getActualTCPPose()
    target = [start[0] - 0.05, start[1] + 0.02, start[2] - 0.03, *start[3:]]
    trace = Trace(sim.host)
    assert control.moveL(target, 0.1, 0.5)
    data = trace.stop()
    assert receive.getActualTCPPose() == pytest.approx(target, abs=1e-6)
    linear = np.linalg.norm(data["speed"][:, :3], axis=1)
    assert linear.max() == pytest.approx(0.1)
    distance = math.dist(start[:3], target[:3])
    assert cycles_between(data["t"], linear > 0) * 0.002 == pytest.approx(distance / 0.1 + 0.1 / 0.5,
                                                                         abs=0.005)  # trapezoid


def test_speedstop_decelerates_at_the_given_rate(sim, control):
    trace = Trace(sim.host)
    stream(control, 150, control.speedL, [0.1, 0.0, 0.0, 0.0, 0.0, 0.0], 2.0, 0.002)
    assert control.speedStop(2.0)
    data = trace.stop()
    t, vx, x = data["t"], data["speed"][:, 0], data["pose"][:, 0]
    last_cruise = np.flatnonzero(np.isclose(vx, 0.1))[-1]
    stopping = slice(last_cruise, None)
    assert cycles_between(t[stopping], vx[stopping] > 0) - 1 == pytest.approx(0.1 / 2.0 / 0.002, abs=1)  # 25
    # the distance is the ramp's sum over whole cycles (the speed after each cycle's step times 2 ms):
    # 2.4 mm, not the continuous v^2 / 2a = 2.5 mm, which sat exactly on a 0.1 mm tolerance
    ramp = 0.1 - 2.0 * 0.002 * np.arange(1, 26)
    assert x[-1] - x[last_cruise] == pytest.approx(float(np.sum(ramp) * 0.002), abs=1e-9)
    assert vx[-1] == 0.0


def test_speedj_turns_joints_and_servol_follows(sim, receive, control):
    trace = Trace(sim.host)
    stream(control, 250, control.speedJ, [0, 0, 0, 0, 0, 0.5], 5.0, 0.002)
    assert control.speedStop(5.0)
    data = trace.stop()
    q, qd = data["q"], data["qd"]
    assert qd[:, 5].max() == pytest.approx(0.5) and np.all(qd[:, :5] == 0.0)
    assert q[-1, 5] - q[0, 5] == pytest.approx(qd[1:, 5].sum() * 0.002, abs=1e-9)
    assert q[-1, :5] == pytest.approx(q[0, :5])
    # the TCP follows the wrist: a rotation about the tool axis, here base -z (tool down)
    turn = rotation(data["pose"][-1]) @ rotation(data["pose"][0]).T
    assert math.atan2(turn[1, 0], turn[0, 0]) == pytest.approx(-(q[-1, 5] - q[0, 5]), abs=1e-6)
    # servoL towards a pose 1 cm away: a first-order lag with time constant = lookahead time
    start = receive.getActualTCPPose()
    target = [start[0] + 0.01, *start[1:]]
    stream(control, 250, control.servoL, target, 0.5, 0.5, 0.002, 0.05, 300)
    control.servoStop()
    assert receive.getActualTCPPose()[0] == pytest.approx(target[0], abs=1e-4)


def test_second_control_client_gets_in_use(sim, control):
    with pytest.raises(RuntimeError, match="already in use"):
        rtde_control.RTDEControlInterface(sim.host)


def test_reconnect_stops_and_reuploads_a_running_script(start_sim):
    own = start_sim()
    receive = rtde_receive.RTDEReceiveInterface(own.host, 500.0, ["timestamp", "runtime_state", "actual_TCP_pose"])
    first = rtde_control.RTDEControlInterface(own.host)
    first.disconnect()  # leaves rtde_control PLAYING on the controller
    assert wait_for(lambda: receive.getRuntimeState() == 2, 2.0)  # the receive thread's newest packet
    second = rtde_control.RTDEControlInterface(own.host)  # stopScript + dashboard stop + upload
    assert second.isProgramRunning()
    assert second.moveL(receive.getActualTCPPose(), 0.1, 0.5)
    second.stopScript()
    assert wait_for(lambda: receive.getRuntimeState() == 1, 2.0)  # seen a cycle or more later, not at once
    second.disconnect()
    receive.disconnect()


def test_remote_control_off_is_refused(start_sim):
    local = start_sim("--no-remote-control")
    with pytest.raises(RuntimeError, match="remote control"):
        rtde_control.RTDEControlInterface(local.host)


def dashboard(host: str, *commands: str) -> list[str]:
    with socket.create_connection((host, 29999), timeout=2.0) as sock:
        reader = sock.makefile("r")
        replies = [reader.readline().rstrip("\n")]
        for command in commands:
            sock.sendall(command.encode() + b"\n")
            replies.append(reader.readline().rstrip("\n"))
        return replies


def test_dashboard_replies(sim, receive):
    replies = dashboard(sim.host, "PolyscopeVersion", "get serial number", "is in remote control", "robotmode",
                        "stop", "power off", "robotmode", "play", "power on", "brake release", "robotmode",
                        "unlock protective stop", "fly me to the moon", "quit")
    assert replies == [
        "Connected: Universal Robots Dashboard Server", "URSoftware 5.11.1.108318 (Mar 22 2022)",
        "20215300001", "true", "Robotmode: RUNNING", "Stopped", "Powering off",
        "Robotmode: POWER_OFF", "Failed to execute: play", "Powering on", "Brake releasing", "Robotmode: RUNNING",
        "Protective stop releasing", "could not understand: 'fly me to the moon'", "Disconnected"]
    assert wait_for(lambda: receive.getRobotMode() == 7, 0.5)


def test_triggered_protective_stop_needs_5_s_before_unlock(start_sim):
    own = start_sim()
    c = rtde_control.RTDEControlInterface(own.host)
    r = rtde_receive.RTDEReceiveInterface(own.host)
    c.triggerProtectiveStop()
    assert wait_for(r.isProtectiveStopped, 0.5)  # the receive connection may be a packet behind
    assert r.getSafetyStatusBits() & 0b100 and r.getRuntimeState() == 4
    assert not c.speedL([0.01, 0, 0, 0, 0, 0], 1.0, 0.002)  # refused: program paused
    assert dashboard(own.host, "unlock protective stop")[1].startswith("Cannot unlock protective stop until 5s")
    c.disconnect()
    r.disconnect()
