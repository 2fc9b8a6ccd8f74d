"""A Universal Robots arm as a rig Stage, through ur_rtde's RTDE control and receive interfaces.

Pose mapping. A stage pose [x, y, z, yaw] is the TCP pose: x, y, z are the TCP position in the
robot base frame minus `base_pose`'s position, and yaw is a rotation about base z applied to the
reference tool orientation (`base_pose`'s rotation vector, or the TCP orientation read at connect
when base_pose is None), so the tool keeps pointing the way it did (e.g. down) while it yaws. The
TCP rotates about itself, so yaw plus translation is true rigid planar motion of a plate held at
the TCP.

Following a trajectory. mode=table: the trajectory goes to the controller as a program that
plays it on the controller's own clock while the host renews a lease (drivers.ur.table), so a
busy host cannot move the arm off its profile. mode=stream (the default until the fault and
SIGKILL tests are shown to pass in table mode too): a driver
thread runs at the controller rate (sleeping to an absolute schedule, see _run) and streams
speedL each cycle with

    v = v_traj(t_now) + clamp(K * (p_traj(t_sample) - p_actual(t_sample)))

feed-forward velocity from the trajectory plus a proportional correction (K = 5 /s, at most
1 cm/s and 0.05 rad/s) computed against the pose the robot reported and the trajectory at the
time of that report, so drift cannot accumulate and latency does not bias the correction. speedL's
acceleration is max_accel: the arm ramps through velocity steps at that rate. If the arm falls
more than 5 mm or 0.05 rad behind, the run aborts.

Timestamps. Every RTDE packet carries the controller `timestamp` (s since controller start). Each
new packet's host-clock read time minus its timestamp is an upper bound of the clock offset. The
estimate follows the minimum over the last 2 s (the least-delayed packet): down at once (a packet
that fast is proof), up by at most 200 ppm of elapsed time. A plain window minimum steps up by
the delay of a busy spell when the fast packet before it ages out (a few ms, seen on a loaded
host); the clocks themselves drift far slower (quartz: tens of ppm).
Samples are (device timestamp + offset, pose, device timestamp).

Faults. ur_rtde drops sends silently once the link is down, so every cycle checks isConnected()
on both interfaces, data freshness (0.5 s), safety_status_bits (bit 2 protective stop, bit 7
emergency stop) and the control script's runtime state; the first fault stops the arm if the
link still works and is raised by poll() (and by every later call until close() + connect()).
stop() only sets a flag (safe from any thread or a signal handler); the driver thread sends
speedStop (or stopL during a move) at 10 m/s^2 within one cycle. Before the blocking ur_rtde
constructors a short socket handshake with timeouts (drivers.ur.preflight) checks that a
controller answers.

If this process dies, the arm must not keep going at the last speedL: connect() arms the
controller's RTDE watchdog (setWatchdog, 2 Hz) and the driver thread writes the command register
at least every 0.1 s (kickWatchdog when it has nothing to send), so the controller stops the
program within 0.5 s of the last write. Stages still open at interpreter exit are closed.

Stage-triggered frames (arm_trigger, drivers.ur.trigger): standard digital output `trigger_out`
is set high over RTDE inputs (ur_rtde's RTDEIOInterface) once a frame is due, every whole number
of controller cycles from the trajectory's t0, and low half a frame later, until stop(). Each
edge's time is the controller timestamp of the first packet that reports the output high
(actual_digital_output_bits), read in order from every cycle's packet (drivers.ur.output_stream)
and mapped to host time with an offset tracker of that stream's own: the schedule
(drivers.trigger) is observed edge by edge, not a fixed grid.

Limits. check() refuses positions outside the workspace, |v| above max_speed, yaw rates above
max_yaw_rate, and acceleration the arm cannot give (drivers.ur.arm_limits: the lag of a velocity
ramp-limited at max_accel, so small velocity steps pass and a yaw step from rest needs a ramp).
move_to uses moveL at max_speed / max_accel.
"""
from __future__ import annotations

import atexit
import importlib.metadata
import math
import socket
import threading
import time
import weakref
from typing import Sequence

import numpy as np

from ground.errors import BadInput
from drivers.clock_offset import OffsetTracker
from drivers.interfaces import Clock, LimitError, Stage, StageError, StageLimits, StageSample, Trajectory
from drivers.realtime import CycleOverruns
from drivers.spec import SpecError, SpecOptions
from drivers.stage_support import StageSupport
from drivers.trigger import TriggerSchedule
from drivers.ur.arm_limits import check_trajectory
from drivers.ur.output_stream import OutputStream
from drivers.ur.preflight import preflight
from drivers.ur.rotations import matrix_to_rotvec, rot_z, rotvec_to_matrix, wrap
from drivers.ur import table
from drivers.ur.trigger import OUTPUTS, OutputTrigger

PROTECTIVE_STOP_BIT = 1 << 2
EMERGENCY_STOP_BIT = 1 << 7
RUNTIME_PLAYING = 2

POSITION_GAIN = 5.0  # 1/s
CORRECTION_LIMIT = 0.01  # m/s
YAW_CORRECTION_LIMIT = 0.05  # rad/s
TRACKING_LIMIT = 0.005  # m; further behind than this aborts the run
YAW_TRACKING_LIMIT = 0.05  # rad
START_TOLERANCE = 1e-3  # m; start() needs the arm this close to the trajectory's start
YAW_START_TOLERANCE = 0.01  # rad
MOVE_TOLERANCE = 2e-4  # m; move_to() arrives within this
YAW_MOVE_TOLERANCE = 2e-3  # rad
MOVE_SETTLE = 0.5  # s after moveL reports done for the received pose to arrive within tolerance
STOP_DECELERATION = 10.0  # m/s^2, stop(): UR's speedStop default
WATCHDOG_FREQUENCY = 2.0  # Hz: the controller stops the program after 0.5 s without a register write
KICK_INTERVAL = 0.1  # s: longest gap between register writes when the driver has nothing to send
STALE_DATA = 0.5  # s without a new RTDE packet = controller frozen or link down
STUCK_THREAD = 1.0  # s without a driver-thread cycle = blocked in a ur_rtde call
OFFSET_WINDOW = 2.0  # s of packets for the clock-offset minimum
BUFFER_SECONDS = 120.0  # samples kept when nobody polls
DEFAULT_REACH = 1.3  # m; without a workspace, travel is this box around the base (UR10e reach)
RECEIVE_VARIABLES = ["timestamp", "actual_TCP_pose", "actual_TCP_speed", "safety_status_bits",
                     "runtime_state", "robot_mode", "safety_mode"]

_IDLE, _MOVE_REQUESTED, _MOVING, _RUNNING = "idle", "move requested", "moving", "running"
# table mode: the rig_table program uploaded, playing, ending, then rtde_control uploaded again
_LOADING, _PLAYING, _RELOADING = "loading the table program", "playing the table", "reloading the control script"
MODES = ("stream", "table")  # the first is the default
LOAD_TIMEOUT = 3.0  # s for the controller to start the table program
LATE_START_MARGIN = 0.05  # s from a table that was ready after its t0 to the start it is then given
RENEW_CYCLES = 10  # the lease is renewed every this many cycles (20 ms at 500 Hz; it reaches 0.5 s ahead)
_OPEN: "weakref.WeakSet[URStage]" = weakref.WeakSet()


@atexit.register
def _close_open_stages() -> None:
    """A crashed runner must not leave the arm streaming nor abort in ur_rtde's destructors."""
    for stage in list(_OPEN):
        stage.close()


def _interpolate(table: np.ndarray, step: float, tau: float) -> list[float]:
    """Linear interpolation in a table sampled every `step` s from 0."""
    x = tau / step
    i = min(int(x), table.shape[0] - 2)
    f = min(1.0, x - i)
    a, b = table[i], table[i + 1]
    return (a + (b - a) * f).tolist()


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise BadInput(f"URStage: {name} must be a positive number, got {value!r}")
    return value


class URStage:
    """A UR e-series (or CB3 with frequency=125) arm over RTDE. Pose [x, y, z, yaw] in m and rad."""

    def __init__(self, host: str, clock: Clock, *, frequency: float = 500.0, max_speed: float = 0.25,
                 max_accel: float = 1.0, max_yaw_rate: float = 1.0,
                 workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
                 base_pose: Sequence[float] | None = None, trigger_out: int = 0, mode: str = "stream") -> None:
        """trigger_out: the standard digital output (0..7) arm_trigger fires the camera with; mode:
        "table" plays trajectories on the controller's clock (drivers.ur.table), "stream" sends
        speedl from the host every cycle."""
        if mode not in MODES:
            raise ValueError(f"URStage: mode must be one of {', '.join(MODES)}, got {mode!r}")
        self.mode = mode
        if trigger_out not in OUTPUTS:
            raise BadInput(f"URStage: trigger_out must be a standard digital output 0..7, got {trigger_out!r}")
        self.trigger_out = trigger_out
        self.host = host
        self.clock = clock
        self.frequency = _positive("frequency", frequency)
        self.max_speed = _positive("max_speed", max_speed)
        self.max_accel = _positive("max_accel", max_accel)
        self.max_yaw_rate = _positive("max_yaw_rate", max_yaw_rate)
        if workspace is None:
            lo, hi = (-DEFAULT_REACH,) * 3, (DEFAULT_REACH,) * 3
        else:
            lo, hi = (tuple(float(v) for v in corner) for corner in workspace)
            if len(lo) != 3 or len(hi) != 3 or not all(a < b for a, b in zip(lo, hi)):
                raise BadInput(f"URStage: workspace must be ((xmin, ymin, zmin), (xmax, ymax, zmax)) "
                                 f"with min < max, got {workspace!r}")
        self.workspace = (lo, hi)
        if base_pose is not None:
            base_pose = [float(v) for v in base_pose]
            if len(base_pose) != 6 or not all(math.isfinite(v) for v in base_pose):
                raise BadInput(f"URStage: base_pose must be a UR pose [x, y, z, rx, ry, rz], got {base_pose!r}")
        self.base_pose = base_pose
        self.name = f"ur:{host}"
        self.period = 1.0 / self.frequency

        self._receive = None
        self._control = None
        self._io = None  # RTDEIOInterface, only for a trigger output
        self._trigger: TriggerSchedule | None = None
        self._pulses: OutputTrigger | None = None
        self._trigger_on = False  # pulses run (from start() until stop())
        self._stop_at = math.inf  # host time of the last stop(): no edge after it belongs to the run
        self._outputs: OutputStream | None = None  # every cycle's output bits, for the edges
        self._output_offset = OffsetTracker(OFFSET_WINDOW)  # host - controller clock, from that stream
        self._trigger_lock = threading.Lock()  # pulses: the stream's thread vs start/stop
        self._trigger_failure: str | None = None
        self._identity: dict = {}
        self._origin = np.zeros(3)
        self._reference = np.eye(3)  # tool orientation at yaw 0
        self._lock = threading.Lock()
        self._support = StageSupport(self.name, max_samples=int(BUFFER_SECONDS * self.frequency))
        self._last: StageSample | None = None
        self._last_device_t: float | None = None
        self._last_speed = 0.0
        self._offset = OffsetTracker(OFFSET_WINDOW)
        self._yaw_near = 0.0
        self._stop_requested = False
        self._quit = False
        self._thread: threading.Thread | None = None
        self._heartbeat = 0.0
        self._mode = _IDLE
        self._plan: tuple | None = None  # (positions, velocities, grid step, t0, duration)
        self._move_target: tuple[list[float], float] | None = None
        self._move_op = 0
        self._settle_deadline: float | None = None  # monotonic s; set once moveL reports done
        self._move_done: threading.Event | None = None
        self._move_stopped = False
        self._last_data_host = 0.0
        self._last_send = 0.0
        self._overruns = CycleOverruns(self.period)  # the driver thread's cycles, reset at each start()
        self._cycle_start = time.monotonic()  # when the cycle under way began (a stall inside it is a gap too)
        self._io_lock = threading.Lock()  # the IO interface: the driver thread vs the trigger's stream thread
        self._program: str | None = None  # table mode: the rig_table program of the next start()
        self._loading_since = 0.0
        self._table_state = 0
        self._reloaded = False  # _RELOADING: rtde_control sent again
        self._horizon = 0  # the last lease written

    @classmethod
    def from_spec(cls, target: str, options: dict[str, str], clock: Clock, **_) -> Stage:
        """`ur:HOST[?frequency=500&trigger_out=0&mode=stream]` (frequency 125 for a CB3; trigger_out the
        standard digital output arm_trigger fires; mode table: the trajectory plays on the
        controller's clock, stream: the host sends speedl every cycle), run in a child process
        (drivers.isolated): ur_rtde's reconnect after a lost link can crash its process, and then
        only the child dies."""
        from drivers.isolated import IsolatedStage

        if not target:
            raise SpecError("ur stage: give the robot's address, e.g. ur:192.168.1.10")
        read = SpecOptions(options, f"ur:{target}")
        frequency = read.positive("frequency", 500.0)
        trigger_out = read.integer("trigger_out", 0)
        mode = read.choice("mode", MODES)
        read.done()
        if trigger_out not in OUTPUTS:
            raise SpecError(f"ur:{target}: trigger_out={trigger_out} is not a standard digital output (0..7)")
        return IsolatedStage(f"ur:{target}", clock, cls.__module__, cls.__name__, target, frequency=frequency,
                             trigger_out=trigger_out, mode=mode)

    # -- connection ----------------------------------------------------------------------------
    def connect(self) -> None:
        if self._control is not None:
            return
        if self.clock.is_virtual:
            raise StageError(f"{self.name}: a UR arm moves in real time; it needs a real clock, not a virtual one")
        self._identity = preflight(self.host, self.name)
        try:
            import rtde_control
            import rtde_receive
        except ImportError as exc:
            raise StageError(f"{self.name}: ur_rtde is not installed ({exc})") from None
        try:
            variables = RECEIVE_VARIABLES + (table.RECEIVE_REGISTERS if self.mode == "table" else [])
            self._receive = rtde_receive.RTDEReceiveInterface(self.host, self.frequency, variables)
        except Exception as exc:
            self._receive = None
            raise StageError(f"{self.name}: RTDE receive interface failed: {exc}") from None
        if not self._receive.isConnected():
            self._release()
            raise StageError(f"{self.name}: controller accepted RTDE but sent no data")
        try:
            self._control = rtde_control.RTDEControlInterface(self.host, self.frequency)
        except Exception as exc:
            self._release()
            raise StageError(f"{self.name}: RTDE control interface failed: {exc}") from None
        if not self._control.setWatchdog(WATCHDOG_FREQUENCY):
            self._release()
            raise StageError(f"{self.name}: controller refused setWatchdog (control script not running?)")
        if self._trigger is not None or self.mode == "table":
            self._connect_io()
        self._last_send = time.monotonic()
        self._quit, self._stop_requested = False, False
        self._mode, self._plan = _IDLE, None
        self._support.reset()
        self._offset = OffsetTracker(OFFSET_WINDOW)
        self._last = self._last_device_t = None
        self._init_reference()
        self._heartbeat = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"{self.name} driver", daemon=True)
        self._thread.start()
        _OPEN.add(self)

    def _connect_io(self) -> None:
        """The RTDE input connection the table's registers and the trigger output are set through;
        the output starts low (and the output stream starts with a trigger only)."""
        if self._io is None:
            try:
                import rtde_io

                self._io = rtde_io.RTDEIOInterface(self.host)
            except Exception as exc:
                self._io = None
                self._release()
                raise StageError(f"{self.name}: RTDE IO interface failed: {exc}") from None
        if self._trigger is None or self._outputs is not None:
            return
        with self._io_lock:
            self._io.setStandardDigitalOut(self.trigger_out, False)
        self._output_offset = OffsetTracker(OFFSET_WINDOW)
        try:
            self._outputs = OutputStream(self.host, self.frequency, self._on_outputs, now=self.clock.now)
        except StageError:
            self._release()
            raise

    def _on_outputs(self, device_t: float, bits: int, host_t: float) -> None:
        """Every controller cycle (the output stream's thread): the edges seen, the level to set."""
        self._output_offset.add(device_t, host_t)
        with self._trigger_lock:
            if not self._trigger_on:
                return
            edge = self._pulses.observe(device_t, bits, self._output_offset.offset)
            if edge is not None:
                self._trigger.add(*edge)
            level = self._pulses.command(self.clock.now())
            if level is not None:
                try:
                    with self._io_lock:
                        self._io.setStandardDigitalOut(self.trigger_out, level)
                except Exception as exc:  # the link is gone: the driver thread reports it
                    self._trigger_failure = f"setting digital output {self.trigger_out} failed: {exc}"

    def arm_trigger(self, fps: float) -> TriggerSchedule:
        """Fire standard digital output `trigger_out` about every 1/fps s (whole controller cycles)
        from each trajectory's t0 until stop(); the schedule gets each edge once the controller
        reports it."""
        self._trigger = TriggerSchedule(fps)
        self._pulses = OutputTrigger(self.trigger_out, self.period, fps)
        if self._control is not None and self._outputs is None:
            self._connect_io()
        return self._trigger

    def _init_reference(self) -> None:
        """Read ~0.1 s of packets: orientation reference, origin and the initial clock offset."""
        start = time.monotonic()
        first = None
        while time.monotonic() - start < (1.0 if first is None else 0.1):
            reading = self._read()
            first = first or reading
            time.sleep(self.period / 2)
        if first is None:
            self._release()
            raise StageError(f"{self.name}: no RTDE data after connecting")
        tcp = first[1]
        if self.base_pose is None:
            self._origin = np.zeros(3)
            self._reference = rotvec_to_matrix(tcp[3:])
        else:
            self._origin = np.array(self.base_pose[:3])
            self._reference = rotvec_to_matrix(self.base_pose[3:])
        self._yaw_near = 0.0
        device_t, tcp, _ = self._read_latest()
        self._last = self._to_sample(device_t, tcp)

    def close(self) -> None:
        """Stop, end the control script, disconnect. Never blocks for long, even if the link died."""
        _OPEN.discard(self)
        if self._control is None and self._receive is None:
            return
        self.stop()
        self._quit = True
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        control, link_ok = self._control, self._link_ok()
        done = threading.Event()

        io = self._io

        def teardown() -> None:
            try:
                if io is not None and link_ok:
                    io.setStandardDigitalOut(self.trigger_out, False)
                if control is not None and link_ok:
                    self._stop_table()
                    control.speedStop(STOP_DECELERATION)
                    control.stopScript()
            finally:
                done.set()

        threading.Thread(target=teardown, name=f"{self.name} close", daemon=True).start()
        done.wait(timeout=2.0)
        self._release()

    def _release(self) -> None:
        """Disconnect both interfaces side by side (each ur_rtde disconnect sleeps 0.5 s)."""
        def disconnect(iface) -> None:
            try:
                iface.disconnect()
            except Exception:
                pass  # the link is gone either way

        if self._outputs is not None:
            self._outputs.close()
            self._outputs = None
        threads = [threading.Thread(target=disconnect, args=(iface,), name=f"{self.name} disconnect", daemon=True)
                   for iface in (self._control, self._receive, self._io) if iface is not None]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=5.0)
        self._control = self._receive = self._io = None

    def _link_ok(self) -> bool:
        try:
            return (self._receive is not None and self._control is not None and self._receive.isConnected()
                    and self._control.isConnected() and time.monotonic() - self._last_data_host < STALE_DATA)
        except Exception:
            return False

    # -- reading -------------------------------------------------------------------------------
    def _read_latest(self) -> tuple[float, list[float], float]:
        r = self._receive
        device_t = r.getTimestamp()
        tcp = r.getActualTCPPose()
        again = r.getTimestamp()
        if again != device_t:  # a packet landed between the two reads: take both from the new one
            tcp, device_t = r.getActualTCPPose(), again
        return device_t, tcp, self.clock.now()

    def _read(self) -> tuple[float, list[float]] | None:
        """The newest packet if it is new: updates the offset estimate and freshness."""
        device_t, tcp, host_t = self._read_latest()
        if device_t == self._last_device_t:
            return None
        self._last_device_t = device_t
        self._offset.add(device_t, host_t)
        self._last_data_host = time.monotonic()
        return device_t, tcp

    def _to_sample(self, device_t: float, tcp: list[float]) -> StageSample:
        rel = rotvec_to_matrix(tcp[3:]) @ self._reference.T
        yaw = math.atan2(rel[1, 0], rel[0, 0])
        yaw = self._yaw_near + wrap(yaw - self._yaw_near)
        self._yaw_near = yaw
        p = np.asarray(tcp[:3]) - self._origin
        return StageSample(device_t + self._offset.offset, (float(p[0]), float(p[1]), float(p[2]), yaw), device_t)

    # -- Stage verbs ---------------------------------------------------------------------------
    def limits(self) -> StageLimits:
        lo, hi = self.workspace
        return StageLimits(travel_min=lo, travel_max=hi, max_velocity=(self.max_speed,) * 3,
                           max_acceleration=(self.max_accel,) * 3, max_yaw_rate=self.max_yaw_rate,
                           max_yaw_acceleration=self.max_accel)

    def check(self, trajectory: Trajectory) -> None:
        """Workspace, speed, yaw rate and acceleration as following lag (drivers.ur.arm_limits)."""
        check_trajectory(trajectory, self.workspace, self.max_speed, self.max_yaw_rate, self.max_accel, self.period,
                         self.name)

    def _require_connected(self) -> None:
        self._support.require(self._control)

    def _after_pending_stop(self) -> None:
        """A stop() issued before a new command must not cancel it: let the driver thread take it first."""
        deadline = time.monotonic() + 10 * STUCK_THREAD
        while self._stop_requested and self._support.fault is None and time.monotonic() < deadline:
            time.sleep(self.period / 2)

    def move_to(self, pose: Sequence[float], timeout: float = 30.0) -> None:
        """moveL to the pose at max_speed / max_accel; blocks until there (0.2 mm, 2 mrad)."""
        x, y, z, yaw = (float(v) for v in pose)
        lo, hi = self.workspace
        for value, name, a, b in zip((x, y, z), "xyz", lo, hi):
            if not a <= value <= b:
                raise LimitError(f"{self.name}: move_to {name} = {value:.4f} m is outside the workspace [{a}, {b}] m")
        self._require_connected()
        self._after_pending_stop()
        self._wait_idle()
        self._require_connected()
        position = self._origin + [x, y, z]
        rotation = matrix_to_rotvec(rot_z(yaw) @ self._reference)
        done = threading.Event()
        with self._lock:
            if self._mode != _IDLE:
                raise StageError(f"{self.name}: cannot move_to while {self._mode}")
            self._move_target = ([*position.tolist(), *rotation], yaw)
            self._move_done = done
            self._move_stopped = False
            self._mode = _MOVE_REQUESTED
        deadline = time.monotonic() + timeout
        while not done.wait(0.05):
            self._check_stuck()
            if time.monotonic() > deadline:
                self.stop()
                raise StageError(f"{self.name}: move_to {list(pose)} did not arrive within {timeout:g} s")
        self._support.raise_fault()
        if self._move_stopped:
            raise StageError(f"{self.name}: move_to {list(pose)} interrupted by stop()")

    def start(self, trajectory: Trajectory, t0: float) -> float:
        """Follow the trajectory from clock time t0, the arm already at its start. The time returned
        is when it starts: in table mode the last controller cycle at or before t0 (a cycle's table row
        plays from the cycle on), or a later one when the program was ready after t0."""
        self._require_connected()
        duration = float(trajectory.duration)
        if not math.isfinite(duration) or duration <= 0:
            raise StageError(f"{self.name}: trajectory duration must be positive and finite, got {duration!r}")
        t = np.linspace(0.0, duration, int(math.ceil(duration / self.period)) + 1)
        positions = np.asarray(trajectory.position(t), dtype=float)
        velocities = np.asarray(trajectory.velocity(t), dtype=float)
        here = self._last
        error = math.dist(here.pose[:3], positions[0, :3])
        yaw_error = abs(here.pose[3] - positions[0, 3])
        if error > START_TOLERANCE or yaw_error > YAW_START_TOLERANCE:
            raise StageError(f"{self.name}: arm is {error * 1e3:.2f} mm / {yaw_error * 1e3:.1f} mrad from the "
                             f"trajectory's start {positions[0].tolist()}; move_to it first")
        self._after_pending_stop()
        self._wait_idle()
        self._require_connected()
        program = self._table_program(trajectory) if self.mode == "table" else None
        with self._lock:
            if self._mode != _IDLE:
                raise StageError(f"{self.name}: cannot start a trajectory while {self._mode}")
            self._plan = (positions, velocities, float(t[1]), float(t0), duration)
            self._overruns.reset()
            if program is None:
                self._mode = _RUNNING
            else:
                self._program, self._table_state = program, 0
                self._loading_since = time.monotonic()
                self._mode = _LOADING
        if program is not None:  # wait for the program: its t0 is then known (moved later if it was ready late)
            deadline = time.monotonic() + LOAD_TIMEOUT + 1.0
            while self._mode == _LOADING and self._support.fault is None and time.monotonic() < deadline:
                time.sleep(self.period)
            self._support.raise_fault()
            with self._lock:
                t0 = self._plan[3] if self._plan is not None else t0
        if self._trigger is not None:
            with self._trigger_lock:
                # the schedule's lead-in: lead_frames edges before t0, frames at rest as an untriggered run has
                self._pulses.reset(float(t0) - self._trigger.lead_frames * self._pulses.period)
                self._trigger.begin_observed(self._pulses.period)
                self._stop_at = math.inf
                self._trigger_on = True
        return float(t0)

    def _table_program(self, trajectory: Trajectory) -> str:
        """The rig_table program of this trajectory, its registers reset to "not started"."""
        rows = table.sample_table(trajectory, self._origin)
        with self._io_lock:
            self._io.setInputIntRegister(table.START_REGISTER, 0)
            self._io.setInputIntRegister(table.HORIZON_REGISTER, 0)
        return table.program_text(
            rows, matrix_to_rotvec(self._reference), period=self.period, gain=POSITION_GAIN,
            correction=CORRECTION_LIMIT, yaw_correction=YAW_CORRECTION_LIMIT, accel=self.max_accel,
            max_speed=self.max_speed, max_yaw_rate=self.max_yaw_rate, stop_decel=STOP_DECELERATION,
            follow_limit=TRACKING_LIMIT, yaw_follow_limit=YAW_TRACKING_LIMIT)

    def _wait_idle(self) -> None:
        """A table that just ended hands the controller back to rtde_control first (reloading)."""
        deadline = time.monotonic() + 10 * STUCK_THREAD
        while self._mode in (_PLAYING, _RELOADING) and self._support.fault is None and time.monotonic() < deadline:
            time.sleep(self.period)

    def poll(self) -> list[StageSample]:
        self._support.require(self._control, fault=False)
        self._check_stuck()
        return self._support.take()

    def _check_stuck(self) -> None:
        if self._thread is not None and self._thread.is_alive() and self._support.fault is None:
            stuck = time.monotonic() - self._heartbeat
            if stuck > STUCK_THREAD:
                self._fail(StageError(f"{self.name}: driver blocked in a ur_rtde call for {stuck:.1f} s "
                                      f"(controller not responding)"))

    def actual(self) -> StageSample:
        self._require_connected()
        return self._last

    def stop(self) -> None:
        """Request an immediate stop; the driver thread sends it within one cycle. No locks taken."""
        if self._trigger_on:
            self._stop_at = self.clock.now()
        self._stop_requested = True

    def describe(self) -> dict:
        try:
            ur_rtde = importlib.metadata.version("ur_rtde")
        except importlib.metadata.PackageNotFoundError:
            ur_rtde = None
        return {
            "driver": "ur", "host": self.host, **self._identity, "ur_rtde": ur_rtde,
            "frequency": self.frequency, "max_speed": self.max_speed, "max_accel": self.max_accel,
            "max_yaw_rate": self.max_yaw_rate, "workspace": [list(c) for c in self.workspace],
            "base_pose": self.base_pose, "origin": self._origin.tolist(),
            "reference_rotation": matrix_to_rotvec(self._reference),
            "position_gain": POSITION_GAIN, "clock_offset": self._offset.offset if self._offset.known else None,
            "mode": self.mode, "table_step": table.TABLE_STEP if self.mode == "table" else None,
            "table_lease": table.LEASE if self.mode == "table" else None,
            "overruns": self._overruns.as_dict(),
            "trigger": ({**self._pulses.describe(), **self._trigger.describe()} if self._trigger is not None
                        else None),
        }

    # -- the driver thread ---------------------------------------------------------------------
    def _fail(self, error: StageError) -> None:
        """Record the first fault and stop the arm if the link still works (bounded wait)."""
        # only the message is kept (StageSupport.fail): a traceback would pin the ur_rtde objects,
        # whose destructors hold the GIL, until the cyclic GC frees them at a random moment
        if not self._support.fail(error):
            return
        self._end_trigger(self.clock.now(), str(error))
        with self._lock:
            self._mode, self._plan = _IDLE, None
            done, self._move_done = self._move_done, None
        if done is not None:
            done.set()
        control = self._control
        if control is not None and self._link_ok():
            stopped = threading.Event()

            def send_stop() -> None:
                try:
                    self._stop_table()
                    control.speedStop(STOP_DECELERATION)
                finally:
                    stopped.set()

            threading.Thread(target=send_stop, name=f"{self.name} fault stop", daemon=True).start()
            stopped.wait(timeout=1.0)

    def _stop_table(self) -> None:
        """Tell a table program to stop the arm (a horizon below zero); harmless when none runs."""
        if self.mode == "table" and self._io is not None:
            with self._io_lock:
                self._io.setInputIntRegister(table.HORIZON_REGISTER, -1)

    def _run(self) -> None:
        """The driver cycle on an absolute schedule of controller periods. It sleeps (time.sleep)
        rather than ur_rtde's waitPeriod, which spins the CPU for the rest of each cycle: a spinning
        thread at raised priority would take a core from everything else, the controller's
        simulator included. A late cycle is counted (drivers.realtime) and the schedule moves on
        from now: missed cycles are not run back to back."""
        control = self._control
        last = due = time.monotonic()
        while not self._quit:
            now = time.monotonic()
            self._overruns.add(now - last)
            if now - last > STALE_DATA / 2:  # this process was stopped or starved, ur_rtde's receiver in it
                self._last_data_host = max(self._last_data_host, now)  # too: data counts as stale from here
            last = self._cycle_start = now
            try:
                self._cycle(control)
            except StageError as exc:
                self._fail(exc)
                return
            except Exception as exc:  # ur_rtde raised (e.g. its own reconnect attempt failed)
                if self._receive.isConnected() and control.isConnected():
                    self._fail(StageError(f"{self.name}: ur_rtde error: {exc}"))
                else:
                    self._fail(StageError(f"{self.name}: lost the RTDE connection to the controller ({exc})"))
                return
            self._heartbeat = time.monotonic()
            due = max(due + self.period, time.monotonic() - self.period)
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def _cycle(self, control) -> None:
        receive = self._receive
        if not (receive.isConnected() and control.isConnected()):
            raise StageError(f"{self.name}: lost the RTDE connection to the controller")
        reading = self._read()
        if reading is not None:
            sample = self._to_sample(*reading)
            speed = receive.getActualTCPSpeed()
            self._last_speed = math.sqrt(speed[0] ** 2 + speed[1] ** 2 + speed[2] ** 2)
            self._support.deliver([sample])
            self._last = sample
        elif time.monotonic() - self._last_data_host > STALE_DATA:
            raise StageError(f"{self.name}: no RTDE data for {STALE_DATA:g} s (controller frozen or link down)")
        bits = receive.getSafetyStatusBits()
        if bits & EMERGENCY_STOP_BIT:
            raise StageError(f"{self.name}: emergency stop (safety_status_bits {bits:#x})")
        if bits & PROTECTIVE_STOP_BIT:
            raise StageError(f"{self.name}: protective stop (safety_status_bits {bits:#x}); "
                             f"clear it on the pendant before moving again")
        mode = self._mode
        if mode in (_LOADING, _PLAYING, _RELOADING):
            self._table_cycle(control, mode)
            return
        runtime_state = receive.getRuntimeState()
        if runtime_state != RUNTIME_PLAYING:
            raise StageError(f"{self.name}: the control script is not running on the controller "
                             f"(runtime_state {runtime_state}; stopped on the pendant or by the RTDE watchdog?)")

        if self._stop_requested:
            self._stop_requested = False
            if self._trigger_on:
                self._end_trigger(self._stop_at)
            with self._lock:
                mode, self._mode, self._plan = self._mode, _IDLE, None
                done, self._move_done = self._move_done, None
            self._move_stopped = done is not None
            if mode == _MOVING:
                control.stopL(STOP_DECELERATION, False)
            elif mode == _RUNNING or self._last_speed > 1e-4:
                control.speedStop(STOP_DECELERATION)
            if done is not None:
                done.set()
            return

        if self._trigger_on and self._outputs is not None and self._outputs.failure is not None:
            raise StageError(f"{self.name}: the RTDE output stream of the trigger ended: {self._outputs.failure}")
        if self._trigger_on and self._trigger_failure is not None:
            raise StageError(f"{self.name}: trigger output: {self._trigger_failure}")
        mode = self._mode
        if mode == _RUNNING:
            self._follow(control)
        elif mode == _MOVE_REQUESTED:
            target, _ = self._move_target
            self._move_op = control.getAsyncOperationProgressEx().operationId()
            if not control.moveL(target, self.max_speed, self.max_accel, True):
                raise StageError(f"{self.name}: controller refused moveL to {target}: {self._refusal(control)}")
            self._last_send = time.monotonic()
            self._mode = _MOVING
            self._settle_deadline = None
        elif mode == _MOVING:
            status = control.getAsyncOperationProgressEx()
            if status.operationId() != self._move_op and not status.isAsyncOperationRunning():
                # the control connection reports "done" before the receive stream shows the arm
                # there (a loaded host delays it by a few cycles): allow MOVE_SETTLE for the pose
                if self._settle_deadline is None:
                    self._settle_deadline = time.monotonic() + MOVE_SETTLE
                self._finish_move(final=time.monotonic() >= self._settle_deadline)
        if time.monotonic() - self._last_send > KICK_INTERVAL:
            control.kickWatchdog()
            self._last_send = time.monotonic()

    def _end_trigger(self, t: float, failure: str | None = None) -> None:
        """No more pulses, nor edges after host time t (failure: why, if a fault ended them); the
        output goes low (best effort)."""
        with self._trigger_lock:
            if not self._trigger_on:
                return
            self._trigger_on = False
            self._trigger.end(t, failure)
            try:
                if self._io is not None and self._io.isConnected():
                    self._io.setStandardDigitalOut(self.trigger_out, False)
            except Exception:
                pass  # the link is gone: the output is the controller's to reset

    def _refusal(self, control) -> str:
        """Why the control script refused a command. The control interface saw the reason first;
        the receive interface (a separate connection) shows it within a few cycles."""
        for _ in range(10):
            bits, runtime_state = self._receive.getSafetyStatusBits(), self._receive.getRuntimeState()
            if bits & EMERGENCY_STOP_BIT:
                return f"emergency stop (safety_status_bits {bits:#x})"
            if bits & PROTECTIVE_STOP_BIT:
                return f"protective stop (safety_status_bits {bits:#x}); clear it on the pendant before moving again"
            if runtime_state != RUNTIME_PLAYING:
                return f"the control script is not running (runtime_state {runtime_state})"
            time.sleep(self.period)
        if not control.isProgramRunning():
            return "the control script is not running"
        return "control script not ready (busy with another command?)"

    def _finish_move(self, final: bool) -> None:
        """Done once the reported pose is at the target; a StageError if it still is not when final."""
        target, yaw = self._move_target
        here = self._last
        error = math.dist(np.asarray(here.pose[:3]) + self._origin, target[:3])
        yaw_error = abs(wrap(here.pose[3] - yaw))
        if error > MOVE_TOLERANCE or yaw_error > YAW_MOVE_TOLERANCE:
            if not final:
                return
            raise StageError(f"{self.name}: moveL ended {error * 1e3:.2f} mm / {yaw_error * 1e3:.1f} mrad "
                             f"from its target")
        self._yaw_near = yaw + wrap(here.pose[3] - yaw)  # report yaw on the branch that was asked for
        with self._lock:
            self._last = StageSample(here.t, (*here.pose[:3], self._yaw_near), here.device_t)
            self._mode = _IDLE
            done, self._move_done = self._move_done, None
        if done is not None:
            done.set()

    def _following_error(self, tau: float) -> tuple[float, float, float, float, float]:
        """The newest sample's error against the trajectory at its own time (ex, ey, ez, eyaw, |e|);
        a StageError beyond the tracking limits, naming the cycles the host missed if it did."""
        positions, _, step, t0, duration = self._plan
        sample = self._last
        ref = _interpolate(positions, step, min(max(sample.t - t0, 0.0), duration))
        ex, ey, ez = ref[0] - sample.pose[0], ref[1] - sample.pose[1], ref[2] - sample.pose[2]
        eyaw = ref[3] - sample.pose[3]
        error = math.sqrt(ex * ex + ey * ey + ez * ez)
        if error > TRACKING_LIMIT or abs(eyaw) > YAW_TRACKING_LIMIT:
            starved = self._overruns.line(running=time.monotonic() - self._cycle_start)
            raise StageError(f"{self.name}: arm is {error * 1e3:.2f} mm / {abs(eyaw) * 1e3:.1f} mrad behind the "
                             f"trajectory at t = {tau:.3f} s (limits {TRACKING_LIMIT * 1e3:g} mm / "
                             f"{YAW_TRACKING_LIMIT * 1e3:g} mrad)" + (f"; {starved}" if starved else ""))
        return ex, ey, ez, eyaw, error

    # -- table mode (drivers.ur.table) ---------------------------------------------------------
    def _table_cycle(self, control, mode: str) -> None:
        """One driver cycle while rig_table has the controller: load it, renew its lease, take it back."""
        receive = self._receive
        state = receive.getOutputIntRegister(table.STATE_REGISTER)
        counter = receive.getOutputIntRegister(table.COUNTER_REGISTER)
        running = receive.getRuntimeState() == RUNTIME_PLAYING
        stop, self._stop_requested = self._stop_requested, False
        if stop and self._trigger_on:
            self._end_trigger(self._stop_at)
        if mode == _LOADING:
            if stop and self._program is not None:  # not sent yet: rtde_control still has the controller
                self._program = None
                self._enter(_IDLE)
            elif stop:
                self._stop_table()  # the program ends as soon as it runs
                self._enter(_RELOADING)
            elif self._program is not None:
                program, self._program = self._program, None
                self._table_state = counter  # a new program's counter moves (from 0): a stale value does not
                self._send_program(program)
            elif running and state == table.WAITING and counter != self._table_state:
                counter, device_t = self._counter_at()
                # the program's cycle at t0: its counter ticks with the controller's timestamp
                positions, velocities, step, t0, duration = self._plan
                ahead = math.floor((t0 - self._offset.offset - device_t) / self.period + 1e-6)  # at or before t0
                if ahead < 2:  # ready after t0 (a busy host, a slow load): the table, and start()'s t0, move later
                    ahead = max(2, round(LATE_START_MARGIN / self.period))  # cycles for the start register to land
                start = counter + ahead
                # the table's t = 0 is that cycle, not t0 (up to a cycle before it): the profile starts at the
                # cycle's clock time, which start() returns, so the run's setpoints are the ones played
                t0 = device_t + ahead * self.period + self._offset.offset
                self._plan = (positions, velocities, step, t0, duration)
                self._horizon = start + self._lease_cycles()
                with self._io_lock:
                    self._io.setInputIntRegister(table.HORIZON_REGISTER, self._horizon)
                    self._io.setInputIntRegister(table.START_REGISTER, start)
                self._enter(_PLAYING)
            elif time.monotonic() - self._loading_since > LOAD_TIMEOUT:
                raise StageError(f"{self.name}: the controller did not start the {table.PROGRAM} program within "
                                 f"{LOAD_TIMEOUT:g} s (runtime_state {receive.getRuntimeState()}, "
                                 f"program state {table.STATE_NAMES.get(state, state)})")
        elif mode == _PLAYING:
            if stop:
                self._stop_table()  # the program stops the arm at STOP_DECELERATION in its next cycle
                self._enter(_RELOADING)
            elif state in table.FINISHED or not running:
                self._table_ended(state, running)
            else:
                tau = self.clock.now() - self._plan[3]
                if tau >= 0:
                    self._following_error(tau)
                horizon = counter + self._lease_cycles()
                if horizon - self._horizon >= RENEW_CYCLES:  # a packet every RENEW_CYCLES, not every cycle
                    with self._io_lock:
                        self._io.setInputIntRegister(table.HORIZON_REGISTER, horizon)
                    self._horizon = horizon
        elif not self._reloaded and (running or control.isProgramRunning()):  # _RELOADING: the table
            if time.monotonic() - self._loading_since > LOAD_TIMEOUT + 10.0:  # program still stops the arm
                raise StageError(f"{self.name}: the table program did not end after it was told to stop")
        else:  # it ended (as ur_rtde's control interface sees it too): rtde_control back for moves and the watchdog
            self._heartbeat = time.monotonic()
            self._reloaded = self._reloaded or control.reuploadScript()
            if self._reloaded and control.isProgramRunning() and control.setWatchdog(WATCHDOG_FREQUENCY):
                self._last_send = time.monotonic()
                self._enter(_IDLE)
            elif time.monotonic() - self._loading_since > LOAD_TIMEOUT:
                raise StageError(f"{self.name}: the control script did not start again after the table program")

    def _counter_at(self) -> tuple[int, float]:
        """The program's cycle counter and the controller timestamp of the same packet."""
        receive = self._receive
        while True:
            device_t = receive.getTimestamp()
            counter = receive.getOutputIntRegister(table.COUNTER_REGISTER)
            if receive.getTimestamp() == device_t:
                return counter, device_t

    def _lease_cycles(self) -> int:
        return int(round(table.LEASE / self.period))

    def _enter(self, mode: str) -> None:
        with self._lock:
            self._mode = mode
            self._loading_since = time.monotonic()
            self._reloaded = False
            if mode == _IDLE:
                self._plan = None

    def _table_ended(self, state: int, running: bool) -> None:
        """The program finished on its own: the end of the table, or a stop it made (named)."""
        if state == table.DONE:
            self._enter(_RELOADING)
            return
        starved = self._overruns.line(running=time.monotonic() - self._cycle_start)
        if state == table.STARVED:
            raise StageError(f"{self.name}: the controller stopped the arm: the host did not renew the table's "
                             f"{table.LEASE:g} s lease" + (f" ({starved})" if starved else ""))
        if state == table.BEHIND:
            raise StageError(f"{self.name}: the controller stopped the arm: it fell more than "
                             f"{TRACKING_LIMIT * 1e3:g} mm / {YAW_TRACKING_LIMIT * 1e3:g} mrad behind the table")
        raise StageError(f"{self.name}: the table program ended on the controller while playing "
                         f"(state {table.STATE_NAMES.get(state, state)}, "
                         f"{'running' if running else 'stopped on the pendant or by another program'})")

    def _send_program(self, program: str) -> None:
        """The program to the controller's script port (it replaces rtde_control until it ends)."""
        try:
            with socket.create_connection((self.host, table.SCRIPT_PORT), timeout=2.0) as sock:
                sock.sendall(program.encode())
        except OSError as exc:
            raise StageError(f"{self.name}: could not send the table program to port {table.SCRIPT_PORT}: "
                             f"{exc}") from None

    def _follow(self, control) -> None:
        positions, velocities, step, t0, duration = self._plan
        now = self.clock.now()
        tau = now - t0
        if tau < 0:
            return
        if tau >= duration:
            with self._lock:
                self._mode, self._plan = _IDLE, None
            control.speedStop(self.max_accel)
            return
        ex, ey, ez, eyaw, error = self._following_error(tau)
        scale = min(1.0, CORRECTION_LIMIT / (POSITION_GAIN * error)) if error > 0 else 1.0
        ff = _interpolate(velocities, step, tau)
        vx = ff[0] + POSITION_GAIN * ex * scale
        vy = ff[1] + POSITION_GAIN * ey * scale
        vz = ff[2] + POSITION_GAIN * ez * scale
        wz = ff[3] + max(-YAW_CORRECTION_LIMIT, min(YAW_CORRECTION_LIMIT, POSITION_GAIN * eyaw))
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > self.max_speed:
            vx, vy, vz = (v * self.max_speed / speed for v in (vx, vy, vz))
        wz = max(-self.max_yaw_rate, min(self.max_yaw_rate, wz))
        if not control.speedL([vx, vy, vz, 0.0, 0.0, wz], self.max_accel, self.period):
            raise StageError(f"{self.name}: controller refused speedL: {self._refusal(control)}")
        self._last_send = time.monotonic()
