"""The simulated controller against the real ur_rtde client (and raw sockets where exact bytes matter)."""
from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest
import rtde_control
import rtde_receive

from drivers.simulators.ur_sim import kinematics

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


class RawRTDE:
    """A minimal RTDE client on a plain socket, to look at the controller's exact replies."""

    def __init__(self, host: str) -> None:
        self.sock = socket.create_connection((host, 30004), timeout=2.0)

    def request(self, kind: str, payload: bytes = b"") -> bytes:
        self.sock.sendall(struct.pack(">HB", len(payload) + 3, ord(kind)) + payload)
        return self.receive(kind)

    def receive(self, kind: str) -> bytes:
        size, got = struct.unpack(">HB", self._exact(3))
        body = self._exact(size - 3)
        assert chr(got) == kind
        return body

    def _exact(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            assert chunk, "controller closed the connection"
            data += chunk
        return data

    def close(self) -> None:
        self.sock.close()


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


def test_speedl_integrates_translation_and_yaw(receive, control):
    v, w, accel, decel = np.array([0.02, -0.01, 0.005]), 0.3, 5.0, 10.0
    p0, ts0 = receive.getActualTCPPose(), receive.getTimestamp()
    for _ in range(400):
        cycle = control.initPeriod()
        control.speedL([*v, 0.0, 0.0, w], accel, 0.002)
        control.waitPeriod(cycle)
    commanded = receive.getTimestamp() - ts0
    assert control.speedStop(decel)
    p1 = receive.getActualTCPPose()
    # cruise minus the ramp-up lag plus the stopping distance, per component (both ramps scale with |v|)
    speed = np.linalg.norm(v)
    linear = v * (commanded - speed / (2 * accel) + speed / (2 * decel))
    assert np.array(p1[:3]) - p0[:3] == pytest.approx(linear, abs=3e-4)
    turn = rotation(p1) @ rotation(p0).T
    assert turn[2, 2] == pytest.approx(1.0, abs=1e-9)  # a rotation about base z only
    yaw = math.atan2(turn[1, 0], turn[0, 0])
    assert yaw == pytest.approx(w * (commanded - w / (2 * accel) + w / (2 * decel)), abs=5e-3)
    assert receive.getActualTCPSpeed() == pytest.approx([0.0] * 6, abs=1e-12)


def test_movel_reaches_pose_at_its_speed(receive, control):
    start = receive.getActualTCPPose()
    target = [start[0] - 0.05, start[1] + 0.02, start[2] - 0.03, *start[3:]]
    ts0 = receive.getTimestamp()
    assert control.moveL(target, 0.1, 0.5)
    elapsed = receive.getTimestamp() - ts0
    assert receive.getActualTCPPose() == pytest.approx(target, abs=1e-6)
    distance = math.dist(start[:3], target[:3])
    assert elapsed == pytest.approx(distance / 0.1 + 0.1 / 0.5, abs=0.03)  # trapezoid


def test_speedstop_decelerates_at_the_given_rate(receive, control):
    for _ in range(150):
        cycle = control.initPeriod()
        control.speedL([0.1, 0.0, 0.0, 0.0, 0.0, 0.0], 2.0, 0.002)
        control.waitPeriod(cycle)
    assert receive.getActualTCPSpeed()[0] == pytest.approx(0.1)
    x0 = receive.getActualTCPPose()[0]
    ts0 = receive.getTimestamp()
    assert control.speedStop(2.0)
    assert receive.getActualTCPPose()[0] - x0 == pytest.approx(0.1 ** 2 / (2 * 2.0), abs=3e-4)
    assert receive.getTimestamp() - ts0 == pytest.approx(0.05, abs=0.02)
    assert receive.getActualTCPSpeed()[0] == 0.0


def test_speedj_turns_joints_and_servol_follows(receive, control):
    q0 = receive.getActualQ()
    for _ in range(250):
        cycle = control.initPeriod()
        control.speedJ([0, 0, 0, 0, 0, 0.5], 5.0, 0.002)
        control.waitPeriod(cycle)
    assert control.speedStop(5.0)
    q1 = receive.getActualQ()
    assert q1[5] - q0[5] == pytest.approx(0.5 * 0.5, abs=0.02) and q1[:5] == pytest.approx(q0[:5])
    # servoL towards a pose 1 cm away: a first-order lag with time constant = lookahead time
    start = receive.getActualTCPPose()
    target = [start[0] + 0.01, *start[1:]]
    for _ in range(250):
        cycle = control.initPeriod()
        control.servoL(target, 0.5, 0.5, 0.002, 0.05, 300)
        control.waitPeriod(cycle)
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
    assert receive.getRuntimeState() == 2
    second = rtde_control.RTDEControlInterface(own.host)  # stopScript + dashboard stop + upload
    assert second.isProgramRunning()
    assert second.moveL(receive.getActualTCPPose(), 0.1, 0.5)
    second.stopScript()
    assert receive.getRuntimeState() == 1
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
    assert receive.getRobotMode() == 7


def test_triggered_protective_stop_needs_5_s_before_unlock(start_sim):
    own = start_sim()
    c = rtde_control.RTDEControlInterface(own.host)
    r = rtde_receive.RTDEReceiveInterface(own.host)
    c.triggerProtectiveStop()
    assert r.isProtectiveStopped() and r.getSafetyStatusBits() & 0b100 and r.getRuntimeState() == 4
    assert not c.speedL([0.01, 0, 0, 0, 0, 0], 1.0, 0.002)  # refused: program paused
    assert dashboard(own.host, "unlock protective stop")[1].startswith("Cannot unlock protective stop until 5s")
    c.disconnect()
    r.disconnect()
