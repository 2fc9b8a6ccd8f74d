"""RTDE (port 30004) as a UR controller speaks it: framing, variable tables, one client connection.

Packets are `>HB` (total size incl. the 3 header bytes, type) + payload, big-endian. The
connection answers V, v, O, I, S, P one reply per request and, once started, streams each output
recipe as U packets at its requested frequency (the controller cycle is 500 Hz). U packets from the
client write the input registers of the recipe they name.

Variable types are the controller's RTDE types; the ones ur_rtde knows are decoded by the client
with fixed sizes (6 doubles per vector except actual_tool_accelerometer, payload_cog, elbow_*), and
the table below matches those sizes.

A client costs the controller cycle at most MAX_OUTPUT_RECIPES recipes of MAX_OUTPUT_FIELDS
variables in all (setups past that fail like an unknown variable would); a malformed packet is
logged in one line and ends its connection; replies never block the controller cycle.
"""
from __future__ import annotations

import select
import socket
import struct
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping

from ground.errors import RigError

if TYPE_CHECKING:
    from simulators.ur_sim.ports import RtdeHost

HEADER = struct.Struct(">HB")
V_REQUEST_PROTOCOL_VERSION = 86
V_GET_URCONTROL_VERSION = 118
TEXT_MESSAGE = 77
DATA_PACKAGE = 85
SETUP_OUTPUTS = 79
SETUP_INPUTS = 73
START = 83
PAUSE = 80

FORMATS = {
    "DOUBLE": "d", "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I",
    "UINT64": "Q", "UINT32": "I", "INT32": "i", "UINT8": "B", "BOOL": "?",
}
VECTOR_TYPES = frozenset({"VECTOR3D", "VECTOR6D", "VECTOR6INT32", "VECTOR6UINT32"})
MAX_OUTPUT_RECIPES = 16  # per connection; ur_rtde asks for one per interface
MAX_OUTPUT_FIELDS = 1024  # variables over all of a connection's output recipes
MAX_INPUT_RECIPES = 255  # recipe ids are one byte


class Malformed(RigError):
    """A packet that cannot be what its type says: the connection is closed after one log line."""


def _output_types() -> dict[str, str]:
    v6 = "VECTOR6D"
    types = {name: v6 for name in (
        "target_q", "target_qd", "target_qdd", "target_current", "target_moment", "actual_q", "actual_qd",
        "actual_qdd", "actual_current", "actual_current_as_torque", "actual_moment", "joint_control_output",
        "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose", "target_TCP_speed",
        "joint_temperatures", "actual_joint_voltage", "ft_raw_wrench", "payload_inertia")}
    types.update({name: "DOUBLE" for name in (
        "timestamp", "actual_execution_time", "speed_scaling", "target_speed_fraction", "actual_momentum",
        "actual_main_voltage", "actual_robot_voltage", "actual_robot_current", "standard_analog_input0",
        "standard_analog_input1", "standard_analog_output0", "standard_analog_output1", "io_current",
        "euromap67_24V_voltage", "euromap67_24V_current", "tool_analog_input0", "tool_analog_input1",
        "tool_output_current", "tool_temperature", "tcp_force_scalar", "payload",
        "joint_position_deviation_ratio", "collision_detection_ratio")})
    types.update({name: "VECTOR3D" for name in (
        "actual_tool_accelerometer", "payload_cog", "elbow_position", "elbow_velocity")})
    types.update({name: "UINT32" for name in (
        "runtime_state", "robot_status_bits", "safety_status_bits", "analog_io_types", "euromap67_input_bits",
        "euromap67_output_bits", "tool_mode", "tool_analog_input_types", "output_bit_registers0_to_31",
        "output_bit_registers32_to_63", "input_bit_registers0_to_31", "input_bit_registers32_to_63",
        "script_control_line")})
    types.update({name: "INT32" for name in ("robot_mode", "safety_mode", "safety_status", "tool_output_voltage")})
    types.update({name: "UINT8" for name in (
        "tool_output_mode", "tool_digital_output0_mode", "tool_digital_output1_mode")})
    types.update({"actual_digital_input_bits": "UINT64", "actual_digital_output_bits": "UINT64",
                  "joint_mode": "VECTOR6INT32"})
    for i in range(48):
        types[f"output_int_register_{i}"] = "INT32"
        types[f"output_double_register_{i}"] = "DOUBLE"
        types[f"input_int_register_{i}"] = "INT32"
        types[f"input_double_register_{i}"] = "DOUBLE"
    for i in range(64, 128):
        types[f"output_bit_register_{i}"] = "BOOL"
        types[f"input_bit_register_{i}"] = "BOOL"
    return types


def _input_types() -> dict[str, str]:
    types = {
        "speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE",
        "standard_digital_output_mask": "UINT8", "standard_digital_output": "UINT8",
        "configurable_digital_output_mask": "UINT8", "configurable_digital_output": "UINT8",
        "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
        "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8",
        "standard_analog_output_0": "DOUBLE", "standard_analog_output_1": "DOUBLE",
        "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
        "external_force_torque": "VECTOR6D",
    }
    for i in range(48):
        types[f"input_int_register_{i}"] = "INT32"
        types[f"input_double_register_{i}"] = "DOUBLE"
    for i in range(64, 128):
        types[f"input_bit_register_{i}"] = "BOOL"
    return types


OUTPUT_TYPES = _output_types()
INPUT_TYPES = _input_types()


@dataclass
class OutputRecipe:
    recipe_id: int
    names: list[str]
    every: int  # send every `every` controller cycles
    packer: struct.Struct
    vectors: list[bool]  # per name: a vector type, packed flat

    def pack(self, values_now: Mapping[str, object]) -> bytes:
        """One U packet from this cycle's values (a mapping that reads each variable once)."""
        values: list = [self.recipe_id]
        for name, is_vector in zip(self.names, self.vectors):
            if is_vector:
                values.extend(values_now[name])
            else:
                values.append(values_now[name])
        body = self.packer.pack(*values)
        return HEADER.pack(len(body) + 3, DATA_PACKAGE) + body


@dataclass
class InputRecipe:
    recipe_id: int
    names: list[str]
    types: list[str]
    unpacker: struct.Struct


@dataclass
class RtdeConnection:
    """One client on port 30004; `pending` holds bytes the kernel would not take yet."""

    sock: socket.socket
    peer: str
    controller: "RtdeHost"
    outputs: list[OutputRecipe] = field(default_factory=list)
    inputs: dict[int, InputRecipe] = field(default_factory=dict)
    started: bool = False
    closed: bool = False
    pending: bytes = b""
    send_lock: threading.Lock = field(default_factory=threading.Lock)

    MAX_PENDING = 1 << 16

    # -- sending -------------------------------------------------------------------------------
    def reply(self, kind: int, payload: bytes) -> None:
        """A reply behind anything still pending. A client that does not read it holds up only this
        connection's reader thread: the lock the controller cycle streams under is never held waiting."""
        with self.send_lock:
            if self.closed:
                return
            self.pending += HEADER.pack(len(payload) + 3, kind) + payload
            self._send_pending()
        while True:
            with self.send_lock:
                if self.closed or not self.pending:
                    return
            try:
                poller = select.poll()  # not select(): no limit on descriptor numbers
                poller.register(self.sock, select.POLLOUT)
                poller.poll(1000)
            except (OSError, ValueError):  # closed meanwhile
                return
            with self.send_lock:
                if not self.closed:
                    self._send_pending()

    def _send_pending(self) -> None:
        """Write what the kernel takes now (send_lock held)."""
        try:
            sent = self.sock.send(self.pending, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return
        except OSError:
            self.close()
            return
        self.pending = self.pending[sent:]

    def stream(self, packet: bytes) -> None:
        """A streamed U packet from the controller cycle: never blocks; a stuck client is dropped."""
        with self.send_lock:
            if self.closed:
                return
            data = self.pending + packet
            try:
                sent = self.sock.send(data, socket.MSG_DONTWAIT)
            except BlockingIOError:
                sent = 0
            except OSError:
                self.close()
                return
            self.pending = data[sent:]
            if len(self.pending) > self.MAX_PENDING:
                self.controller.log(f"rtde: {self.peer} is not reading; dropping the connection")
                self.close()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()

    # -- receiving -----------------------------------------------------------------------------
    def _recv_exact(self, n: int) -> bytes | None:
        chunks = []
        while n:
            try:
                chunk = self.sock.recv(n)
            except OSError:
                return None
            if not chunk:
                return None
            chunks.append(chunk)
            n -= len(chunk)
        return b"".join(chunks)

    def serve(self) -> None:
        """Reader thread: handle requests until the client goes away or sends a malformed packet."""
        try:
            while not self.closed:
                header = self._recv_exact(3)
                if header is None:
                    break
                size, kind = HEADER.unpack(header)
                if size < 3:
                    raise Malformed(f"a packet of size {size} (the 3-byte header included)")
                payload = self._recv_exact(size - 3) if size > 3 else b""
                if payload is None:
                    break
                self._handle(kind, payload)
        except Malformed as exc:
            self.controller.log(f"rtde: {self.peer} sent {exc}; connection closed")
        finally:
            self.controller.rtde_closed(self)
            self.close()

    def _handle(self, kind: int, payload: bytes) -> None:
        ctl = self.controller
        if kind == V_REQUEST_PROTOCOL_VERSION:
            _need(payload, 2, "request protocol version")
            (version,) = struct.unpack(">H", payload[:2])
            self.reply(kind, struct.pack(">B", 1 if version in (1, 2) else 0))
        elif kind == V_GET_URCONTROL_VERSION:
            self.reply(kind, struct.pack(">IIII", *ctl.version))
        elif kind == SETUP_OUTPUTS:
            _need(payload, 8, "setup outputs")
            (frequency,) = struct.unpack(">d", payload[:8])
            names = [n for n in payload[8:].decode("ascii", "replace").split(",") if n]
            self._setup_outputs(frequency, names)
        elif kind == SETUP_INPUTS:
            names = [n for n in payload.decode("ascii", "replace").split(",") if n]
            self._setup_inputs(names)
        elif kind == START:
            self.started = True
            self.reply(kind, b"\x01")
        elif kind == PAUSE:
            self.started = False
            self.reply(kind, b"\x01")
        elif kind == DATA_PACKAGE:
            self._write_inputs(payload)
        elif kind == TEXT_MESSAGE:
            pass  # a client's log message: the controller shows it, nothing is sent back
        else:
            ctl.warn(f"rtde type {self.peer}", f"rtde: {self.peer} sent unknown packet type {kind}; ignored")

    def _setup_outputs(self, frequency: float, names: list[str]) -> None:
        ctl = self.controller
        types = [OUTPUT_TYPES.get(n, "NOT_FOUND") for n in names]
        too_many = len(self.outputs) >= MAX_OUTPUT_RECIPES or \
            sum(len(r.names) for r in self.outputs) + len(names) > MAX_OUTPUT_FIELDS
        if too_many:
            ctl.warn(f"rtde recipes {self.peer}", f"rtde: {self.peer} asked for more than {MAX_OUTPUT_RECIPES} "
                                                  f"output recipes or {MAX_OUTPUT_FIELDS} variables; refused")
        if too_many or "NOT_FOUND" in types or not names or not 0 < frequency <= ctl.frequency:
            self.reply(SETUP_OUTPUTS, b"\x00" + ",".join(types).encode())
            return
        recipe_id = len(self.outputs) + 1
        fmt = ">B" + "".join(FORMATS[t] for t in types)
        for n in names:
            ctl.output_getter(n)  # the cycle reads it by name from now on
        every = max(1, round(ctl.frequency / frequency))
        recipe = OutputRecipe(recipe_id, names, every, struct.Struct(fmt), [t in VECTOR_TYPES for t in types])
        with self.send_lock:
            self.outputs.append(recipe)
        self.reply(SETUP_OUTPUTS, struct.pack(">B", recipe_id) + ",".join(types).encode())

    def _setup_inputs(self, names: list[str]) -> None:
        types = [INPUT_TYPES.get(n, "NOT_FOUND") for n in names]
        if "NOT_FOUND" in types or not names or len(self.inputs) >= MAX_INPUT_RECIPES:
            self.reply(SETUP_INPUTS, b"\x00" + ",".join(types).encode())
            return
        in_use = self.controller.claim_inputs(self, names)
        if in_use:
            types = ["IN_USE" if n in in_use else t for n, t in zip(names, types)]
            self.reply(SETUP_INPUTS, b"\x00" + ",".join(types).encode())
            return
        recipe_id = len(self.inputs) + 1
        fmt = ">" + "".join(FORMATS[t] for t in types)
        self.inputs[recipe_id] = InputRecipe(recipe_id, names, types, struct.Struct(fmt))
        self.reply(SETUP_INPUTS, struct.pack(">B", recipe_id) + ",".join(types).encode())

    def _write_inputs(self, payload: bytes) -> None:
        if not payload:
            return
        recipe = self.inputs.get(payload[0])
        if recipe is None or len(payload) - 1 != recipe.unpacker.size:
            self.controller.warn(f"rtde data {self.peer}", f"rtde: {self.peer} sent a data package for unknown "
                                                           f"recipe {payload[0]} or of the wrong size; ignored")
            return
        flat = recipe.unpacker.unpack(payload[1:])
        values, i = [], 0
        for t in recipe.types:
            n = 6 if t.startswith("VECTOR6") else 3 if t == "VECTOR3D" else 1
            values.append(flat[i] if n == 1 else flat[i:i + n])
            i += n
        self.controller.write_inputs(recipe.names, values)


def _need(payload: bytes, size: int, what: str) -> None:
    if len(payload) < size:
        raise Malformed(f"a {what} packet of {len(payload)} payload bytes (needs {size})")
