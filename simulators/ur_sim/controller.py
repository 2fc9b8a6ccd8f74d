"""The simulated controller: state, the 500 Hz cycle, the three servers and the command line.

One lock guards everything the cycle and the connection threads share. Each cycle (2 ms, absolute
schedule, controller `timestamp` = cycles * 2 ms since start): inject scheduled faults, step the arm
through the last cycle's command to this cycle's time (its state then is what the cycle measures),
run one pass of the control script on that state, then stream U packets to every started RTDE
client. As on a real controller, a packet's actual_TCP_pose is the pose measured at its timestamp,
the one the program's get_actual_tcp_pose() read in that cycle, and a motion the program commands
in a cycle moves the arm from the next: stepping before reporting would stamp each pose one cycle
early (a table played on the controller's clock then read 1-2 ms ahead of its setpoints). A
simulator starved of CPU runs the missed cycles back to back (each still streamed, as a controller
would), so the controller clock and the arm keep real time; only a stall over 1 s (SIGSTOP)
pauses the clock.

Digital outputs an RTDE client sets (standard_digital_output and its mask) change in the cycle after
the packet arrives, as on the controller, where RTDE inputs are applied once per cycle; that cycle's
packets report them in actual_digital_output_bits. Every rising edge of a standard output goes to
`on_output_edge(output, controller timestamp, host monotonic time the cycle was due)`
(`--trigger-log PATH` writes them down, like `rig sim pi --trigger-log`): the due time is the
controller clock on the host's, as a real-time controller keeps it; a starved simulator runs
the cycle later.

Hostile clients cost only themselves: running out of file descriptors pauses accepting briefly
(never for good), at most MAX_CONNECTIONS clients are served, line and program buffers are
bounded and scanned once, and a connection whose handler fails is logged in one line and closed.
"""
from __future__ import annotations

import argparse
import codecs
import errno
import math
import re
import signal
import socket
import sys
import threading
import time
from typing import Callable, Iterator

import numpy as np

from drivers.realtime import raise_priority
from simulators.ur_sim import dashboard, kinematics, table_player
from simulators.ur_sim.robot import Arm, Idle
from simulators.ur_sim.rtde import OUTPUT_TYPES, RtdeConnection
from simulators.ur_sim.script import ControlScript, Registers

RTDE_PORT = 30004
DASHBOARD_PORT = 29999
SCRIPT_PORT = 30003
SAFETY_STOP_DECEL = 10.0  # m/s^2 (rad/s^2 for joints) when the program stops or a safety stop hits

_OFFSET_INT = re.compile(r"reg_offset_int = # int register offset\n(\d+)")
_OFFSET_FLOAT = re.compile(r"reg_offset_float = # float register offset\n(\d+)")
_PROGRAM_START = re.compile(r"(def|sec)\s+(\w+)\s*\(\s*\)\s*:")
MAX_CONNECTIONS = 64  # clients on all three ports together; more are closed as they arrive
ACCEPT_BACKOFF = 0.2  # s without accepting after the process ran out of file descriptors
WARN_EVERY = 10.0  # s: the same problem is logged at most this often
LAG_WARN = 0.02  # s behind real time that the simulator's log says
CYCLE_PRIORITY = 30  # SCHED_FIFO priority of the cycle, above the host driver's (drivers.realtime)
MAX_SCRIPT_LINE = 1 << 16  # characters in one line sent to port 30003
MAX_PROGRAM = 1 << 22  # characters in one program (ur_rtde's rtde_control is far smaller)


class ProgramReader:
    """Splits the byte stream on port 30003 into programs (`def name():` ... `end` at column 0).

    Each chunk is split once and an unfinished line is kept as pieces, so a stream costs linear
    time; a line over MAX_SCRIPT_LINE or a program over MAX_PROGRAM raises ValueError."""

    def __init__(self) -> None:
        self._partial: list[str] = []
        self._partial_size = 0
        self._name: str | None = None
        self._lines: list[str] = []
        self._size = 0

    def feed(self, text: str) -> Iterator[tuple[str | None, str]]:
        """Yield (program name, program text) for each complete program; (None, line) for a lone command."""
        *lines, rest = text.split("\n")
        if lines:
            lines[0] = "".join(self._partial) + lines[0]
            self._partial, self._partial_size = [], 0
        self._partial.append(rest)
        self._partial_size += len(rest)
        if self._partial_size > MAX_SCRIPT_LINE or any(len(line) > MAX_SCRIPT_LINE for line in lines):
            raise ValueError(f"a line longer than {MAX_SCRIPT_LINE} characters")
        for line in lines:
            if self._name is None:
                match = _PROGRAM_START.match(line)
                if match:
                    self._name, self._lines, self._size = match.group(2), [line], len(line)
                elif line.strip():
                    yield None, line
            else:
                self._lines.append(line)
                self._size += len(line) + 1
                if self._size > MAX_PROGRAM:
                    raise ValueError(f"program {self._name!r} longer than {MAX_PROGRAM} characters")
                if line.rstrip() == "end":
                    name, self._name = self._name, None
                    yield name, "\n".join(self._lines) + "\n"


class Controller:
    """A UR e-series controller (PolyScope 5.11) reduced to what ur_rtde and rig use."""

    # runtime_state
    STOPPED, PLAYING, PAUSED = 1, 2, 4
    # robot_mode
    POWER_OFF, IDLE, RUNNING = 3, 5, 7
    # safety_mode
    NORMAL, PROTECTIVE_STOP, ROBOT_EMERGENCY_STOP = 1, 3, 7

    def __init__(self, host: str, *, frequency: float = 500.0, remote_control: bool = True,
                 protective_stop_after: float | None = None, emergency_stop_after: float | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.host = host
        self.frequency = frequency
        self.dt = 1.0 / frequency
        self.version = (5, 11, 1, 108318)
        self.version_string = "5.11.1.108318"
        self.serial_number = "20215300001"
        self.remote_control = remote_control
        self.protective_stop_after = protective_stop_after
        self.emergency_stop_after = emergency_stop_after
        self._log = log or (lambda msg: print(f"ur_sim {host}: {msg}", file=sys.stderr, flush=True))

        self.lock = threading.RLock()
        self.arm = Arm()
        self.regs = Registers()
        self.script: ControlScript | None = None
        self.program_name: str | None = None
        self.runtime_state = self.STOPPED
        self.robot_mode = self.RUNNING
        self.protective_stopped = False
        self.protective_since = 0.0
        self.emergency_stopped = False
        self.ticks = 0
        self.timestamp = 0.0
        self.first_motion: float | None = None
        self.execution_time = 0.0
        self.qdd = np.zeros(6)
        self.pose = self.arm.pose()
        self.speed = self.arm.speed()
        self.in_int_written = [0.0] * 48  # controller time of each input int register's last write
        self.digital_out = 0
        self._digital_out_last = 0  # as the previous cycle output it
        self.on_output_edge: Callable[[int, float, float], None] | None = None
        self.analog_out = [0.0, 0.0]
        self.speed_fraction = 1.0
        self.external_wrench = (0.0,) * 6

        self.rtde_connections: list[RtdeConnection] = []
        self._claims: dict[str, RtdeConnection] = {}
        self._listeners: list[socket.socket] = []
        self._sockets: set[socket.socket] = set()
        self._elbow_last: np.ndarray | None = None
        self._getters: dict[str, Callable[[], object]] = {}
        self._warned: dict[str, float] = {}
        self.stopping = threading.Event()
        self.lag = Lag(self.dt)

    def log(self, msg: str) -> None:
        self._log(msg)

    def warn(self, key: str, msg: str) -> None:
        """Log `msg` unless the same `key` was logged within WARN_EVERY s (an abuser cannot flood the log)."""
        now = time.monotonic()
        with self.lock:
            last = self._warned.get(key)
            if last is not None and now - last < WARN_EVERY:
                return
            self._warned[key] = now
        self._log(msg)

    # -- names for the dashboard ---------------------------------------------------------------
    def robot_mode_name(self) -> str:
        return {self.POWER_OFF: "POWER_OFF", self.IDLE: "IDLE", self.RUNNING: "RUNNING"}[self.robot_mode]

    def safety_mode_name(self) -> str:
        if self.emergency_stopped:
            return "ROBOT_EMERGENCY_STOP"
        return "PROTECTIVE_STOP" if self.protective_stopped else "NORMAL"

    def program_state_name(self) -> str:
        return {self.STOPPED: "STOPPED", self.PLAYING: "PLAYING", self.PAUSED: "PAUSED"}[self.runtime_state]

    # -- programs ------------------------------------------------------------------------------
    def start_program(self, name: str, text: str) -> None:
        parsed: table_player.Program | str | None = None
        if name == table_player.NAME:  # parsed before the lock: the cycle runs on meanwhile
            try:
                parsed = table_player.Program(text)
            except ValueError as exc:
                parsed = str(exc)
        with self.lock:
            if self.script is not None:
                self.end_program(f"replaced by program {name!r}")
            self.program_name = name
            if name not in ("rtde_control", table_player.NAME):
                self.log(f"program {name!r} received; only ur_rtde's rtde_control and rig's "
                         f"{table_player.NAME} are simulated, not run")
                return
            if self.robot_mode != self.RUNNING or self.safety_stopped():
                self.log(f"program {name!r} not started: robot is {self.robot_mode_name()}, "
                         f"safety {self.safety_mode_name()}")
                return
            if isinstance(parsed, str):
                self.log(f"program {name!r} not started: {parsed}")
                self.runtime_state = self.STOPPED
                return
            if parsed is not None:
                self.script = table_player.TablePlayer(self.arm, self.regs, parsed, self.log)
                self.runtime_state = self.PLAYING
                return
            int_offset = _OFFSET_INT.search(text)
            float_offset = _OFFSET_FLOAT.search(text)
            self.script = ControlScript(self.arm, self.regs, int(int_offset.group(1)) if int_offset else 0,
                                        int(float_offset.group(1)) if float_offset else 0,
                                        self.protective_stop, self.log)
            self.runtime_state = self.PLAYING

    def end_program(self, why: str) -> None:
        with self.lock:
            if self.script is not None:
                self.log(f"program {self.program_name!r} ended: {why}")
            self.script = None
            self.runtime_state = self.STOPPED
            self._halt_motion()

    def pause_program(self) -> None:
        with self.lock:
            if self.script is not None:
                self.runtime_state = self.PAUSED
                self._halt_motion()

    def resume_program(self) -> None:
        with self.lock:
            if self.script is not None:
                self.runtime_state = self.PLAYING

    def _halt_motion(self) -> None:
        if not isinstance(self.arm.motion, Idle):
            self.arm.stop(SAFETY_STOP_DECEL)

    # -- safety and power ----------------------------------------------------------------------
    def safety_stopped(self) -> bool:
        return self.protective_stopped or self.emergency_stopped

    def protective_stop(self, why: str) -> None:
        with self.lock:
            if self.protective_stopped:
                return
            self.log(f"protective stop: {why}")
            self.protective_stopped = True
            self.protective_since = self.timestamp
            self.pause_program()
            self._halt_motion()

    def emergency_stop(self, why: str) -> None:
        with self.lock:
            if self.emergency_stopped:
                return
            self.log(f"emergency stop: {why}")
            self.emergency_stopped = True
            self.end_program("emergency stop")
            self.robot_mode = self.POWER_OFF

    def unlock_protective_stop(self) -> str:
        with self.lock:
            if not self.protective_stopped:
                return "Protective stop releasing"
            if self.timestamp - self.protective_since < 5.0:
                return ("Cannot unlock protective stop until 5s after occurrence. "
                        "Always inspect cause of protective stop before unlocking")
            self.protective_stopped = False
            self.arm.fault = None
            return "Protective stop releasing"

    def restart_safety(self) -> None:
        with self.lock:
            self.protective_stopped = False
            self.emergency_stopped = False
            self.arm.fault = None
            self.end_program("safety restarted")
            self.robot_mode = self.POWER_OFF

    def power_on(self) -> None:
        with self.lock:
            if self.robot_mode == self.POWER_OFF and not self.emergency_stopped:
                self.robot_mode = self.IDLE

    def power_off(self) -> None:
        with self.lock:
            self.end_program("power off")
            self.arm.start(Idle())
            self.robot_mode = self.POWER_OFF

    def brake_release(self) -> None:
        with self.lock:
            if self.robot_mode == self.IDLE:
                self.robot_mode = self.RUNNING

    # -- RTDE hooks ----------------------------------------------------------------------------
    def claim_inputs(self, conn: RtdeConnection, names: list[str]) -> set[str]:
        """Reserve input names for one connection; returns those another connection holds."""
        with self.lock:
            taken = {n for n in names if self._claims.get(n, conn) is not conn}
            if not taken:
                for n in names:
                    self._claims[n] = conn
            return taken

    def rtde_closed(self, conn: RtdeConnection) -> None:
        with self.lock:
            if conn in self.rtde_connections:
                self.rtde_connections.remove(conn)
            for name in [n for n, c in self._claims.items() if c is conn]:
                del self._claims[name]

    def write_inputs(self, names: list[str], values: list) -> None:
        regs = self.regs
        with self.lock:
            for name, value in zip(names, values):
                if name.startswith("input_int_register_"):
                    regs.in_int[int(name[19:])] = value
                    self.in_int_written[int(name[19:])] = self.timestamp
                elif name.startswith("input_double_register_"):
                    regs.in_double[int(name[22:])] = value
                elif name.startswith("input_bit_register_"):
                    bit = 1 << int(name[19:])
                    regs.in_bits = regs.in_bits | bit if value else regs.in_bits & ~bit
                elif name == "input_bit_registers0_to_31":
                    regs.in_bits = (regs.in_bits & ~0xFFFFFFFF) | value
                elif name == "input_bit_registers32_to_63":
                    regs.in_bits = (regs.in_bits & ~(0xFFFFFFFF << 32)) | (value << 32)
                elif name == "external_force_torque":
                    self.external_wrench = tuple(value)
                elif name == "speed_slider_fraction" and self._input_set(names, values, "speed_slider_mask"):
                    self.speed_fraction = min(1.0, max(0.0, value))
                elif name.endswith("digital_output"):
                    shift = {"standard": 0, "configurable": 8, "tool": 16}[name.split("_")[0]]
                    mask = self._input_set(names, values, name + "_mask") << shift
                    self.digital_out = (self.digital_out & ~mask) | ((value << shift) & mask)
                elif name.startswith("standard_analog_output_") and name[-1] in "01":
                    i = int(name[-1])
                    if self._input_set(names, values, "standard_analog_output_mask") & (1 << i):
                        self.analog_out[i] = value

    @staticmethod
    def _input_set(names: list[str], values: list, mask_name: str) -> int:
        return values[names.index(mask_name)] if mask_name in names else 0

    def output_getter(self, name: str) -> Callable[[], object]:
        """A zero-argument function giving the current value of one RTDE output variable (made once per name)."""
        getter = self._getters.get(name)
        if getter is None:
            getter = self._getters[name] = self._make_getter(name)
        return getter

    def _make_getter(self, name: str) -> Callable[[], object]:
        regs, arm = self.regs, self.arm
        if name.startswith("output_int_register_"):
            i = int(name[20:])
            return lambda: regs.out_int[i]
        if name.startswith("output_double_register_"):
            i = int(name[23:])
            return lambda: regs.out_double[i]
        if name.startswith("input_int_register_"):
            i = int(name[19:])
            return lambda: regs.in_int[i]
        if name.startswith("input_double_register_"):
            i = int(name[22:])
            return lambda: regs.in_double[i]
        if name.startswith(("output_bit_register_", "input_bit_register_")):
            bit = int(name.rsplit("_", 1)[1])
            if name.startswith("output"):
                return lambda: bool(regs.out_bits >> bit & 1)
            return lambda: bool(regs.in_bits >> bit & 1)
        if name.endswith("_registers0_to_31"):
            return (lambda: regs.out_bits & 0xFFFFFFFF) if name.startswith("output") else \
                (lambda: regs.in_bits & 0xFFFFFFFF)
        if name.endswith("_registers32_to_63"):
            return (lambda: regs.out_bits >> 32 & 0xFFFFFFFF) if name.startswith("output") else \
                (lambda: regs.in_bits >> 32 & 0xFFFFFFFF)
        zeros6 = (0.0,) * 6
        powered = lambda: self.robot_mode != self.POWER_OFF  # noqa: E731
        getters: dict[str, Callable[[], object]] = {
            "timestamp": lambda: self.timestamp,
            "target_q": lambda: arm.q, "actual_q": lambda: arm.q,
            "target_qd": lambda: arm.qd, "actual_qd": lambda: arm.qd,
            "target_qdd": lambda: self.qdd, "actual_qdd": lambda: self.qdd,
            "target_current": lambda: zeros6, "actual_current": lambda: zeros6,
            "actual_current_as_torque": lambda: zeros6, "target_moment": lambda: zeros6,
            "actual_moment": lambda: zeros6, "joint_control_output": lambda: zeros6,
            "actual_TCP_pose": lambda: self.pose, "target_TCP_pose": lambda: self.pose,
            "actual_TCP_speed": lambda: self.speed, "target_TCP_speed": lambda: self.speed,
            "actual_TCP_force": lambda: self.external_wrench, "ft_raw_wrench": lambda: self.external_wrench,
            "joint_temperatures": lambda: (31.0, 32.5, 32.0, 34.0, 34.5, 35.0),
            "actual_execution_time": lambda: self.execution_time,
            "robot_mode": lambda: self.robot_mode,
            "joint_mode": lambda: (253,) * 6 if self.robot_mode == self.RUNNING else
            (255,) * 6 if self.robot_mode == self.IDLE else (239,) * 6,
            "safety_mode": self._safety_mode, "safety_status": self._safety_mode,
            "safety_status_bits": self._safety_status_bits,
            "robot_status_bits": lambda: (1 if powered() else 0) | (2 if self.runtime_state == self.PLAYING else 0),
            "runtime_state": lambda: self.runtime_state,
            "actual_tool_accelerometer": lambda: (arm.r.T @ np.array([0.0, 0.0, 9.81])).tolist(),
            "speed_scaling": lambda: 1.0 if powered() else 0.0,
            "target_speed_fraction": lambda: self.speed_fraction,
            "actual_momentum": lambda: 0.0,
            "actual_main_voltage": lambda: 48.0,
            "actual_robot_voltage": lambda: 48.0 if powered() else 0.0,
            "actual_robot_current": lambda: 0.6 if powered() else 0.0,
            "actual_joint_voltage": lambda: (47.8,) * 6 if powered() else zeros6,
            "actual_digital_input_bits": lambda: 0,
            "actual_digital_output_bits": lambda: self.digital_out,
            "standard_analog_input0": lambda: 0.0, "standard_analog_input1": lambda: 0.0,
            "standard_analog_output0": lambda: self.analog_out[0],
            "standard_analog_output1": lambda: self.analog_out[1],
            "payload": lambda: 0.0, "payload_cog": lambda: (0.0, 0.0, 0.0), "payload_inertia": lambda: zeros6,
            "elbow_position": self._elbow_position, "elbow_velocity": self._elbow_velocity,
            "tool_temperature": lambda: 33.0, "script_control_line": lambda: 0,
        }
        if name in getters:
            return getters[name]
        # the rest (euromap, tool I/O, ...) reads as an idle, unconnected controller: zero of its type
        kind = OUTPUT_TYPES[name]
        zero = (0.0,) * 6 if kind == "VECTOR6D" else (0.0,) * 3 if kind == "VECTOR3D" else \
            (0,) * 6 if kind.startswith("VECTOR6") else 0.0 if kind == "DOUBLE" else 0
        return lambda: zero

    def _safety_mode(self) -> int:
        if self.emergency_stopped:
            return self.ROBOT_EMERGENCY_STOP
        return self.PROTECTIVE_STOP if self.protective_stopped else self.NORMAL

    def _safety_status_bits(self) -> int:
        if self.emergency_stopped:
            return (1 << 6) | (1 << 7) | (1 << 10)
        if self.protective_stopped:
            return (1 << 2) | (1 << 10)
        return 1

    def _elbow_position(self) -> list[float]:
        return kinematics.forward(self.arm.q)[2][3][:3, 3].tolist()

    def _elbow_velocity(self) -> list[float]:
        now = np.array(self._elbow_position())
        last, self._elbow_last = self._elbow_last, now
        return ((now - last) / self.dt).tolist() if last is not None else [0.0, 0.0, 0.0]

    # -- the controller cycle ------------------------------------------------------------------
    def _inject_faults(self) -> None:
        if self.first_motion is None:
            if isinstance(self.arm.motion, Idle):
                return
            self.first_motion = self.timestamp
        moving_for = self.timestamp - self.first_motion
        if self.protective_stop_after is not None and moving_for >= self.protective_stop_after:
            self.protective_stop_after = None
            self.protective_stop("injected fault (--protective-stop-after)")
        if self.emergency_stop_after is not None and moving_for >= self.emergency_stop_after:
            self.emergency_stop_after = None
            self.emergency_stop("injected fault (--emergency-stop-after)")

    def tick(self, due: float | None = None) -> None:
        """One cycle; due: the host monotonic time it was due (None: now)."""
        started = time.perf_counter()
        due = time.monotonic() if due is None else due
        with self.lock:
            self.ticks += 1
            self.timestamp = self.ticks * self.dt
            self._output_edges(due)
            self._inject_faults()
            # the arm moves through the motion commanded up to the last cycle: this cycle's measurement
            qd_before = self.arm.qd.copy()
            self.arm.step(self.dt)
            if self.arm.fault is not None and not self.protective_stopped:
                self.protective_stop(self.arm.fault)
            self.qdd = (self.arm.qd - qd_before) / self.dt
            self.pose = self.arm.pose()
            self.speed = self.arm.speed()
            # the program reads that measurement; what it commands moves the arm from the next cycle
            if self.script is not None and self.runtime_state == self.PLAYING:
                if not self.script.cycle():
                    self.end_program("stopScript" if isinstance(self.script, ControlScript) else "its end")
                elif self.script.watchdog is not None:
                    register, frequency = self.script.watchdog
                    silent = self.timestamp - self.in_int_written[register]
                    if silent > 1.0 / frequency:
                        self.end_program(f"RTDE watchdog: input_int_register_{register} not written for "
                                         f"{silent:.3f} s")
            # each variable read once per cycle however many recipes name it; one write per client
            snapshot = _Snapshot(self._getters)
            packets = [(conn, b"".join(recipe.pack(snapshot) for recipe in conn.outputs
                                       if self.ticks % recipe.every == 0))
                       for conn in self.rtde_connections if conn.started]
        for conn, packet in packets:
            if packet:
                conn.stream(packet)
        self.execution_time = (time.perf_counter() - started) * 1e3  # ms, like the real field

    def _output_edges(self, now: float) -> None:
        """Rising edges of the standard digital outputs in this cycle (set since the last one)."""
        rising = self.digital_out & ~self._digital_out_last & 0xFF
        self._digital_out_last = self.digital_out
        if rising and self.on_output_edge is not None:
            for output in range(8):
                if rising >> output & 1:
                    self.on_output_edge(output, self.timestamp, now)

    def run(self) -> None:
        """The cycle on an absolute schedule until `stopping` is set; its lag behind real time is
        counted (`lag`) and said, so a test can tell a starved simulator from a rig defect."""
        next_t = time.monotonic()
        while not self.stopping.is_set():
            behind = time.monotonic() - next_t
            self.lag.add(behind, self.timestamp)
            if behind > LAG_WARN:
                self.warn("lag", f"the simulator runs {behind * 1e3:.0f} ms behind real time (the host "
                                 f"starves it of CPU; {self.lag.line()})")
            if behind > 1.0:  # stalled (e.g. SIGSTOP): resume from now, the controller clock paused
                next_t = time.monotonic()
            self.tick(next_t)
            next_t += self.dt
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    # -- servers -------------------------------------------------------------------------------
    def bind(self) -> None:
        """Open the three listening sockets on the loopback host; OSError if any is taken."""
        for port, handler in ((RTDE_PORT, self._serve_rtde), (DASHBOARD_PORT, self._serve_dashboard),
                              (SCRIPT_PORT, self._serve_script)):
            listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                listener.bind((self.host, port))
            except OSError:
                listener.close()
                self.close()
                raise
            listener.listen(8)
            self._listeners.append(listener)
            threading.Thread(target=self._accept, args=(listener, handler), daemon=True,
                             name=f"ur_sim-accept-{port}").start()

    def _accept(self, listener: socket.socket, handler: Callable[[socket.socket, str], None]) -> None:
        """Accept until the controller stops; a failed accept (EMFILE, ...) waits and tries again."""
        port = listener.getsockname()[1]
        while not self.stopping.is_set():
            try:
                sock, addr = listener.accept()
            except OSError as exc:
                if self.stopping.is_set() or listener.fileno() < 0:
                    return
                if exc.errno not in (errno.ECONNABORTED, errno.EINTR):
                    self.warn(f"accept {port}", f"port {port}: cannot accept clients ({exc.strerror}); "
                                                f"retrying every {ACCEPT_BACKOFF} s")
                    self.stopping.wait(ACCEPT_BACKOFF)
                continue
            with self.lock:
                full = len(self._sockets) >= MAX_CONNECTIONS
                if not full:
                    self._sockets.add(sock)
            if full:
                self.warn("full", f"{MAX_CONNECTIONS} clients connected; closing new ones until one leaves")
                sock.close()
                continue
            peer = f"{addr[0]}:{addr[1]}"
            try:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                threading.Thread(target=self._handle, args=(handler, sock, peer), daemon=True,
                                 name=f"ur_sim-conn-{addr[1]}").start()
            except (OSError, RuntimeError) as exc:  # no thread to spare: this client only
                self.warn("thread", f"port {port}: cannot serve {peer} ({exc}); closed")
                self._forget(sock)

    def _handle(self, handler: Callable[[socket.socket, str], None], sock: socket.socket, peer: str) -> None:
        """A connection thread: whatever the client sent, one log line at most, never a traceback."""
        try:
            handler(sock, peer)
        except Exception as exc:  # noqa: BLE001 - a bad client must cost its connection, not print a traceback
            self.warn(f"fail {peer}", f"{peer}: {type(exc).__name__}: {exc}; connection closed")
        finally:
            self._forget(sock)

    def _forget(self, sock: socket.socket) -> None:
        with self.lock:
            self._sockets.discard(sock)
        sock.close()

    def _serve_rtde(self, sock: socket.socket, peer: str) -> None:
        conn = RtdeConnection(sock, peer, self)
        with self.lock:
            self.rtde_connections.append(conn)
        conn.serve()

    def _serve_dashboard(self, sock: socket.socket, peer: str) -> None:
        dashboard.serve(self, sock)

    def _serve_script(self, sock: socket.socket, peer: str) -> None:
        reader = ProgramReader()
        decoder = codecs.getincrementaldecoder("utf-8")("replace")
        try:
            while True:
                chunk = sock.recv(65536)
                if not chunk:
                    break
                for name, text in reader.feed(decoder.decode(chunk)):
                    if name is None:
                        self.warn(f"script {peer}", f"script port: single command {text.strip()[:80]!r} is not "
                                                    f"simulated; ignored")
                    else:
                        self.start_program(name, text)
        except ValueError as exc:
            self.log(f"script port: {peer} sent {exc}; connection closed")
        except OSError:
            pass
        finally:
            sock.close()

    def close(self) -> None:
        self.stopping.set()
        for listener in self._listeners:
            listener.close()
        with self.lock:
            sockets = list(self._sockets)
        for sock in sockets:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()


class Lag:
    """How far the cycle ran behind its schedule: cycles late by more than one period, the longest lag."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.cycles = 0
        self.late = 0
        self.longest = 0.0
        self.longest_at = 0.0  # controller time of the longest lag

    def add(self, behind: float, timestamp: float) -> None:
        self.cycles += 1
        if behind > self.period:
            self.late += 1
            if behind > self.longest:
                self.longest, self.longest_at = behind, timestamp

    def line(self) -> str:
        return (f"{self.late} of {self.cycles} cycles ran over {self.period * 1e3:g} ms late, "
                f"longest {self.longest * 1e3:.0f} ms at controller time {self.longest_at:.3f} s")


class _Snapshot(dict):
    """RTDE output values of one controller cycle, each read from its getter on first use."""

    def __init__(self, getters: dict[str, Callable[[], object]]) -> None:
        super().__init__()
        self._getters = getters

    def __missing__(self, name: str) -> object:
        value = self[name] = self._getters[name]()
        return value


def realtime_cycle() -> str:
    """A controller's cycle runs on a real-time OS: ask for SCHED_FIFO, else a better nice value,
    for the calling thread and the threads it starts (all of them: a connection thread holding
    the GIL while descheduled would hold the cycle back too)."""
    return raise_priority(CYCLE_PRIORITY)


def _loopback(host: str) -> str:
    try:
        addr = socket.gethostbyname(host)
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot resolve {host!r}: {exc}") from None
    if not addr.startswith("127."):
        raise argparse.ArgumentTypeError(f"{host!r} is {addr}, not a loopback address (127.0.0.0/8)")
    return addr


def _seconds(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    """`rig sim ur` / `python -m simulators.ur_sim`: run a simulated UR until SIGTERM/SIGINT."""
    parser = argparse.ArgumentParser(
        prog="rig sim ur",
        description="Simulated UR e-series controller (PolyScope 5.11) for ur_rtde: RTDE on 30004, "
                    "dashboard on 29999, script port 30003, on a loopback address.")
    parser.add_argument("--host", type=_loopback, default="127.0.0.1",
                        help="loopback address to listen on (default 127.0.0.1)")
    parser.add_argument("--protective-stop-after", type=_seconds, metavar="S",
                        help="protective stop (safety_status_bits bit 2) S s after the arm first moves")
    parser.add_argument("--emergency-stop-after", type=_seconds, metavar="S",
                        help="emergency stop (safety_status_bits bit 7) S s after the arm first moves")
    parser.add_argument("--no-remote-control", action="store_true",
                        help="answer 'is in remote control' with false (ur_rtde then refuses to connect "
                             "unless the host is 127.0.0.1/localhost)")
    parser.add_argument("--trigger-log", metavar="PATH",
                        help="write every rising edge of a standard digital output as a line "
                             "'OUTPUT CONTROLLER_S MONOTONIC_S', MONOTONIC_S the host time the cycle was due "
                             "(for tests and tools)")
    args = parser.parse_args(argv)

    scheduling = realtime_cycle()  # before any thread starts: every one inherits it
    ctl = Controller(args.host, remote_control=not args.no_remote_control,
                     protective_stop_after=args.protective_stop_after,
                     emergency_stop_after=args.emergency_stop_after)
    try:
        ctl.bind()
    except OSError as exc:
        print(f"ur_sim: cannot listen on {args.host}: {exc}", file=sys.stderr)
        return 1
    edges = open(args.trigger_log, "w", buffering=1) if args.trigger_log else None
    if edges is not None:
        ctl.on_output_edge = lambda output, stamp, now: edges.write(f"{output} {stamp:.6f} {now:.9f}\n")

    def on_signal(signum, frame):
        ctl.stopping.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    ctl.log(f"scheduling: {scheduling}")
    print(f"ur: {args.host}", flush=True)
    try:
        ctl.run()
    finally:
        ctl.close()
        ctl.log(f"lag behind real time: {ctl.lag.line()}")
        if edges is not None:
            edges.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
