"""PIStage: a PI NanoCube on an E-727 (or any GCS 2 controller) as a drivers.interfaces.Stage.

SI units here; the wire speaks um and um/s, converted only where commands are formatted and
replies parsed. Axis k of the pose (x, y, z) is the k-th controller axis (SAI? order, or `axes`).

Two ways to run a trajectory:
- mode="stream": the driver's thread wakes every 1/rate_hz on the rig clock (clock.sleep_until),
  sends a MOV setpoint sampled from trajectory.position() at that moment, and reads POS? after
  each (the actual-position samples, stamped at the middle of the POS? round trip).
- mode="wave": the trajectory is sampled at servo time x WTR (WTR chosen near rate_hz) into one
  PNT wave table per axis, uploaded in start(); the thread starts the generators (WGO) at t0 and
  reads the data recorder (actual positions every servo time x RTR, triggered by WGO) back with
  DRR? while the wave plays, mapping recorder sample i to host time t_WGO + i x sample time.

Stage-triggered frames (arm_trigger, drivers.pi_gcs.trigger): trigger line OUT1 fires the camera
periodically from the schedule's lead_frames frames before the trajectory start, and the exposure
schedule (drivers.trigger) maps the controller's edges to host time the same way: edge k at
t_start + k x period, t_start the host time the generator start (wave, its table led by points
holding the start pose) or the trigger enable (stream) went out.
"""
from __future__ import annotations

import functools
import math
import threading
from typing import Sequence

import numpy as np
import serial

from ground.errors import BadInput
from drivers.interfaces import Clock, LimitError, StageError, StageLimits, StageSample, Trajectory
from drivers.pi_gcs.gcs import GCSClient, GCSError, GCSProtocolError, parse_gcs_array
from drivers.pi_gcs.profile import check_trajectory, rate_divider, sample
from drivers.realtime import CycleOverruns, raise_priority
from drivers.pi_gcs.trigger import (TRIGGER_LINE, TRIGGER_TAIL, generator_trigger_command, time_trigger_command,
                                    time_trigger_cycles, trigger_points, tws_commands, wave_trigger_plan)
from drivers.spec import SpecError, SpecOptions
from drivers.stage_support import StageSupport
from drivers.trigger import TriggerSchedule

UM_PER_M = 1e6  # the controller speaks um
SERVO_TIME_PARAM = "0x0E000200"  # E-727: servo update time in s
WAVE_TABLE_POINTS = 65536  # E-727 points per wave table
RECORDER_POINTS = 262144  # E-727 data recorder, shared by the configured tables
PNT_CHUNK = 100  # wave points per WAV line, keeps lines far below the controller's buffer
DRR_CHUNK = 1000  # recorder rows per DRR? query
START_TOLERANCE = 1e-6  # m: how far from the trajectory's start start() accepts the stage
WAVE_START_MARGIN = 0.05  # s between a wave's upload and its WGO, at the least (a late upload moves the start)
ERR_CHECK_RATE = 10.0  # Hz: ERR? during streaming (each MOV is not checked on its own)
BUFFER_SECONDS = 120.0  # s of samples kept when nobody polls
DEFAULT_MAX_ACCELERATION = 0.5  # m/s^2 per axis: well below a P-611.3's resonance-limited capability


class PIStage:
    """Stage protocol over GCS (pyserial: /dev/ttyUSB0, /dev/pts/N or socket://HOST:PORT)."""

    def __init__(self, url: str, clock: Clock, *, mode: str = "stream", rate_hz: float = 100.0,
                 timeout: float = 1.0, baud: int = 115200, axes: Sequence[str] | None = None,
                 max_velocity: float | None = None, max_acceleration: float = DEFAULT_MAX_ACCELERATION):
        """max_velocity: m/s per axis, written to the controller with VEL at connect (None: keep
        and use the controller's VEL?). max_acceleration: m/s^2 per axis, checked by check()."""
        if mode not in ("stream", "wave"):
            raise BadInput(f"pi_gcs: mode must be 'stream' or 'wave', got {mode!r}")
        for label, value in (("rate_hz", rate_hz), ("timeout", timeout), ("max_acceleration", max_acceleration)):
            if not value > 0:
                raise BadInput(f"pi_gcs: {label} must be > 0, got {value}")
        if max_velocity is not None and not max_velocity > 0:
            raise BadInput(f"pi_gcs: max_velocity must be > 0 m/s, got {max_velocity}")
        if axes is not None and len(axes) != 3:
            raise BadInput(f"pi_gcs: axes must name 3 controller axes (x, y, z), got {list(axes)}")
        self.name = "pi"
        self.url, self.clock, self.mode, self.rate_hz = url, clock, mode, float(rate_hz)
        self.timeout, self.baud = float(timeout), int(baud)
        self._axes_setting = list(axes) if axes is not None else None
        self._max_velocity_setting = max_velocity
        self._max_acceleration = float(max_acceleration)
        self._where = f"PI controller on {url}"
        self._client: GCSClient | None = None
        self._port: serial.SerialBase | None = None
        self._axes: list[str] = []
        self._generators: list[int] = []
        self._idn = ""
        self._limits: StageLimits | None = None
        self._servo_time: float | None = None
        self._thread: threading.Thread | None = None
        self._latest: StageSample | None = None  # the newest sample of the running trajectory
        self._playing: tuple[Trajectory, float] | None = None  # the wave the generators play, from when
        self._halt = threading.Event()
        self._support = StageSupport(self._where, max_samples=int(BUFFER_SECONDS * max(self.rate_hz, 1.0)))
        self._wave_active = False
        self._wave_plan: dict | None = None
        self._trigger: TriggerSchedule | None = None
        self._trigger_period: float | None = None  # s, the frame period the controller keeps
        self._trigger_on = False
        self._overruns = CycleOverruns(1.0 / self.rate_hz)  # the streaming thread's wake-ups, per run
        self._priority = "not asked"  # the driver thread's scheduling (drivers.realtime), once it ran

    @classmethod
    def from_spec(cls, target: str, options: dict[str, str], clock: Clock, **_) -> "PIStage":
        """`pi:PORT[?baud=115200&rate=100&mode=stream|wave]`, PORT a serial device, a pty or
        socket://HOST:PORT; rate: setpoints (stream) or wave/recorder samples (wave) per s."""
        if not target:
            raise SpecError("pi stage: give a port, e.g. pi:/dev/ttyUSB0 or pi:socket://127.0.0.1:50000")
        read = SpecOptions(options, f"pi:{target}")
        baud, rate = read.integer("baud", 115200), read.positive("rate", 100.0)
        mode = read.choice("mode", ("stream", "wave"))
        read.done()
        return cls(target, clock, mode=mode, rate_hz=rate, baud=baud)

    # -- lifecycle -----------------------------------------------------------------------------
    def connect(self) -> None:
        if self._client is not None:
            return
        if self.clock.is_virtual:
            raise StageError(f"{self._where}: real hardware needs a real-time clock, not a virtual one")
        try:
            port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0, write_timeout=self.timeout,
                                         exclusive=True)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise StageError(f"{self._where}: cannot open the port: {exc}") from exc
        try:
            client = GCSClient(port, self._where, self.timeout)
        except (AttributeError, OSError, serial.SerialException) as exc:
            port.close()
            raise StageError(f"{self._where}: transport has no pollable file descriptor: {exc}") from exc
        try:
            self._setup(client)
        except BaseException:
            port.close()
            raise
        self._port, self._client = port, client

    def _setup(self, client: GCSClient) -> None:
        client.send("")  # ends a partial line a previous client may have left in the controller
        lines = client.query("*IDN?")
        self._idn = lines[0] if len(lines) == 1 and lines[0] else ""
        if not self._idn:
            raise GCSProtocolError(f"{self._where}: unexpected reply to '*IDN?': {lines!r}")
        client.error_code()  # clear an error latched before we connected
        available = client.query("SAI?")
        axes = self._axes_setting or available[:3]
        if len(axes) != 3 or any(a not in available for a in axes):
            raise StageError(f"{self._where}: needs 3 axes {axes} among the controller's axes {available}")
        self._axes = axes
        self._generators = [available.index(a) + 1 for a in axes]  # E-727: generator n drives axis n
        tmn = client.query_floats("TMN?", axes)
        tmx = client.query_floats("TMX?", axes)
        client.set("SVO " + self._pairs([1] * 3))
        client.set("VCO " + self._pairs([1] * 3))  # so VEL limits every closed-loop move
        if self._max_velocity_setting is not None:
            client.set("VEL " + self._pairs([f"{self._max_velocity_setting * UM_PER_M:.6f}"] * 3))
        vel = client.query_floats("VEL?", axes)
        if self.mode == "wave" or self._trigger is not None:
            self._servo_time = self._query_servo_time(client)
        if self._trigger is not None:
            self._configure_trigger(client)
        self._limits = StageLimits(
            travel_min=tuple(tmn[a] / UM_PER_M for a in axes), travel_max=tuple(tmx[a] / UM_PER_M for a in axes),
            max_velocity=tuple(vel[a] / UM_PER_M for a in axes), max_acceleration=(self._max_acceleration,) * 3)

    def _query_servo_time(self, client: GCSClient) -> float:
        command = f"SPA? {self._axes[0]} {SERVO_TIME_PARAM}"
        lines = client.query(command)
        try:
            value = float(lines[0].rpartition("=")[2])
        except (IndexError, ValueError):
            raise GCSProtocolError(f"{self._where}: unexpected reply to {command!r}: {lines!r}") from None
        if not 0 < value < 0.01:
            raise GCSProtocolError(f"{self._where}: implausible servo time {value} s from {command!r}")
        return value

    # -- trigger output ------------------------------------------------------------------------
    def arm_trigger(self, fps: float) -> TriggerSchedule:
        """Fire a camera from trigger line OUT1 at about fps from each trajectory's start; the
        schedule begins when the trigger runs. Configured (and refused, if the controller cannot)
        at connect, before anything moves."""
        self._trigger = TriggerSchedule(fps)
        if self._client is not None:
            self._servo_time = self._servo_time or self._query_servo_time(self._client)
            self._configure_trigger(self._client)
        return self._trigger

    def _configure_trigger(self, client: GCSClient) -> None:
        assert self._trigger is not None and self._servo_time is not None
        client.set(f"TRO {TRIGGER_LINE} 0")
        if self.mode == "wave":
            client.set(generator_trigger_command(self._axes[0]))
            return
        period = time_trigger_cycles(self._trigger.requested_fps, self._servo_time) * self._servo_time
        command = time_trigger_command(self._axes[0], period)
        try:
            client.set(command)
        except GCSError as exc:
            raise StageError(f"{self._where}: the controller refuses a time-interval trigger ({exc}); "
                             "stage-triggered frames need mode=wave on it") from exc
        lines = client.query(f"CTO? {TRIGGER_LINE} 1")
        try:
            self._trigger_period = float(lines[0].rpartition("=")[2])
        except (IndexError, ValueError):
            raise GCSProtocolError(f"{self._where}: unexpected reply to 'CTO? {TRIGGER_LINE} 1': {lines!r}") from None

    def _trigger_started(self, t_start: float, count: int | None) -> None:
        """The trigger runs from host time t_start (the caller holds the lock)."""
        assert self._trigger is not None and self._trigger_period is not None
        self._trigger_on = True
        self._trigger.begin(t_start, self._trigger_period, count)

    def close(self) -> None:
        """Stop, wait for the driver's thread, release the port. Idempotent."""
        if self._client is None:
            return
        self.stop()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(self.timeout * 3 + 1.0)
        self._thread = None
        if self._port is not None:
            self._port.close()
        self._client = self._port = None

    def limits(self) -> StageLimits:
        self._require()
        assert self._limits is not None
        return self._limits

    def describe(self) -> dict:
        lim = self._limits
        return {
            "driver": "pi_gcs", "port": self.url, "idn": self._idn, "axes": list(self._axes),
            "mode": self.mode, "rate_hz": self.rate_hz, "timeout_s": self.timeout, "baud": self.baud,
            "servo_time_s": self._servo_time,
            "travel_m": [list(lim.travel_min), list(lim.travel_max)] if lim else None,
            "max_velocity_m_s": list(lim.max_velocity) if lim else self._max_velocity_setting,
            "max_acceleration_m_s2": self._max_acceleration,
            "last_wave": self._wave_plan, "priority": self._priority, "overruns": self._overruns.as_dict(),
            "trigger": ({"line": TRIGGER_LINE, **self._trigger.describe()} if self._trigger is not None else None),
        }

    # -- checks and moves ----------------------------------------------------------------------
    def _require(self) -> GCSClient:
        """The client; a fault of the last run does not block moves (start() clears it)."""
        return self._support.require(self._client, fault=False)

    def _pairs(self, values: Sequence[object]) -> str:
        return " ".join(f"{a} {v}" for a, v in zip(self._axes, values))

    def _mov(self, pose_m: Sequence[float]) -> str:
        return "MOV " + self._pairs([f"{p * UM_PER_M:.6f}" for p in pose_m[:3]])

    def check(self, trajectory: Trajectory) -> None:
        """Travel (TMN?/TMX?), velocity (VEL? or the setting), acceleration and no yaw; never moves."""
        self._require()
        check_trajectory(trajectory, self.limits(), self._where)

    def move_to(self, pose: Sequence[float], timeout: float = 30.0) -> None:
        """MOV there (the controller validates it: error 7 raises GCSLimitError), wait for ONT?."""
        client = self._require()
        if self._running():
            raise StageError(f"{self._where}: move_to while a trajectory is running")
        if len(pose) not in (3, 4) or (len(pose) == 4 and pose[3] != 0):
            raise LimitError(f"{self._where}: pose must be [x, y, z] or [x, y, z, 0] (no yaw axis), got {list(pose)}")
        client.set(self._mov(pose))
        deadline = self.clock.now() + timeout
        while True:
            on_target = client.query_axes("ONT?", self._axes)
            if all(v == "1" for v in on_target.values()):
                return
            if self.clock.now() > deadline:
                pos = self.actual().pose
                raise StageError(f"{self._where}: not on target {list(pose[:3])} m within {timeout} s "
                                 f"(at {list(pos[:3])} m)")
            self.clock.sleep_until(self.clock.now() + 0.005)

    def _read_position(self, client: GCSClient) -> StageSample:
        t_send = self.clock.now()
        pos = client.query_floats("POS?", self._axes)
        t = 0.5 * (t_send + self.clock.now())  # the controller sampled it somewhere in the round trip
        return StageSample(t, _pose([pos[a] for a in self._axes]))

    def planned_pose(self, t: float) -> np.ndarray | None:
        """The pose [x, y, z, yaw] the wave generators put the stage at, at clock time t, while a
        wave plays; else None. The controller plays the wave on its own clock, so this holds
        whenever the host's reads of the data recorder come late (drivers.sim.reported_pose)."""
        playing = self._playing
        if playing is None or self._halt.is_set() or not self._running():
            return None
        trajectory, t_start = playing
        return sample(trajectory, np.array([t - t_start]))[0]

    def actual(self) -> StageSample:
        """The pose now: asked of the controller (POS?) when no trajectory runs; while one runs, the
        newest sample the driver's own thread read (a stream's POS? of each cycle, a wave's data
        recorder rows), as the UR driver does, so a caller (a simulated camera imaging the stage,
        every frame) never queues on the serial link behind a long recorder read, which stalled
        its frames on a busy host."""
        client = self._require()
        latest = self._latest
        if latest is not None and self._running() and not self._halt.is_set():  # after stop(): where it stopped
            return latest
        with client.lock:
            return self._read_position(client)

    # -- running -------------------------------------------------------------------------------
    def _running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, trajectory: Trajectory, t0: float) -> float:
        client = self._require()
        if self._running():
            raise StageError(f"{self._where}: a trajectory is already running")
        self.check(trajectory)
        start = sample(trajectory, np.zeros(1))[0]
        here = np.array(self.actual().pose)
        off = float(np.max(np.abs(here[:3] - start[:3])))
        if off > START_TOLERANCE:
            raise StageError(f"{self._where}: stage is {off * 1e6:.3f} um from the trajectory's start "
                             f"{list(start[:3])} m; move_to it first")
        self._halt.clear()
        self._support.reset()
        self._latest = None
        self._playing = None
        late, begin = 0.0, t0  # s the trajectory starts after t0; when the driver's thread begins
        if self.mode == "stream":
            target = self._stream
        else:
            trigger_plan, lead = None, 0.0
            if self._trigger is not None:  # frames at rest before the motion and after it
                trigger_plan = self._wave_trigger_plan(trajectory.duration + TRIGGER_TAIL)
                wtr, _, per_frame = trigger_plan
                lead = self._trigger.lead_frames * per_frame * wtr * self._servo_time
                trajectory = _Held(trajectory, TRIGGER_TAIL, lead)  # the wave starts lead before t0
            plan = self._upload_wave(client, trajectory, trigger_plan)
            # an upload that outlasted the lead (a long table over a busy host's serial link) starts
            # the wave later, and the caller's profile with it, instead of failing the run
            late = max(0.0, self.clock.now() + WAVE_START_MARGIN - (t0 - lead))
            begin = t0 - lead + late
            target = functools.partial(self._play_wave, plan=plan)
        self._thread = threading.Thread(target=self._run, args=(target, trajectory, begin), daemon=True,
                                        name=f"pi_gcs {self.mode}")
        self._thread.start()
        return t0 + late

    def _run(self, target, trajectory: Trajectory, t0: float) -> None:
        if not self.clock.is_virtual:  # a virtual clock's sleep returns at once: no priority for a spin
            self._priority = raise_priority()
        try:
            target(trajectory, t0)
        except StageError as exc:
            self._support.fail(exc)
            self.stop()
        except Exception as exc:  # a bug or a broken trajectory must still stop the stage
            self._support.fail(StageError(f"{self._where}: driver thread failed: {exc!r}"))
            self.stop()

    def _deliver(self, samples: list[StageSample]) -> None:
        if samples:
            self._latest = samples[-1]
        self._support.deliver(samples)

    def _stream(self, trajectory: Trajectory, t0: float) -> None:
        client = self._require()
        period = 1.0 / self.rate_hz
        last = int(math.ceil(trajectory.duration * self.rate_hz - 1e-9))
        check_every = max(1, round(self.rate_hz / ERR_CHECK_RATE))
        if self._trigger is not None:  # the trigger runs lead_frames periods before the first setpoint
            assert self._trigger_period is not None
            self.clock.sleep_until(t0 - self._trigger.lead_frames * self._trigger_period)
            with client.lock:
                if self._halt.is_set():
                    return
                client.send(f"TRO {TRIGGER_LINE} 1")
                self._trigger_started(self.clock.now(), None)
                client.check_error(f"TRO {TRIGGER_LINE} 1")
        k = 0
        self._overruns = CycleOverruns(period)
        woke = None
        while k <= last and not self._halt.is_set():
            self.clock.sleep_until(t0 + k * period)
            if self._halt.is_set():
                break
            now = self.clock.now()
            if woke is not None:
                self._overruns.add(now - woke)
            woke = now
            # the profile at the moment of sending: a late wake-up costs no tracking error
            tau = max(k * period, self.clock.now() - t0) if k < last else trajectory.duration
            command = self._mov(sample(trajectory, np.array([tau]))[0])
            with client.lock:
                if self._halt.is_set():  # stop() came while we sampled: no setpoint after it
                    break
                client.send(command)
                if k % check_every == 0 or k == last:
                    client.check_error(command)
                reading = self._read_position(client)
            self._deliver([reading])
            # late (a slow link, a stalled host): skip setpoints whose time has already passed
            k = max(k + 1, min(last, int((self.clock.now() - t0) * self.rate_hz)))

    def _wave_trigger_plan(self, duration: float) -> tuple[int, int, int]:
        """(WTR, points, points per frame) of a triggered wave: the schedule's lead-in, then duration."""
        assert self._trigger is not None and self._servo_time is not None
        return wave_trigger_plan(duration, self._servo_time, self.rate_hz, self._trigger.requested_fps,
                                 WAVE_TABLE_POINTS, self._trigger.lead_frames)

    def _upload_wave(self, client: GCSClient, trajectory: Trajectory,
                     trigger_plan: tuple[int, int, int] | None = None) -> dict:
        """The trajectory as wave tables (triggered: trigger_plan's points, its head the lead-in)."""
        servo = self._servo_time
        assert servo is not None
        duration = trajectory.duration
        if trigger_plan is not None:
            wtr, n_points, per_frame = trigger_plan
        else:
            wtr, n_points = rate_divider(duration, servo, self.rate_hz, WAVE_TABLE_POINTS)
        table = sample(trajectory, np.arange(n_points) * servo * wtr)[:, :3] * UM_PER_M
        rtr, n_records = rate_divider(duration, servo, self.rate_hz, RECORDER_POINTS // 3)
        with client.lock:
            for j, gen in enumerate(self._generators):
                for first in range(0, n_points, PNT_CHUNK):
                    chunk = table[first:first + PNT_CHUNK, j]
                    values = " ".join(f"{v:.4f}" for v in chunk)
                    client.send(f"WAV {gen} {'X' if first == 0 else '&'} PNT 1 {chunk.size} {values}")
                client.check_error(f"WAV {gen} ... PNT (table of {n_points} points)")
                count = client.query(f"WAV? {gen} 1")
                if count != [f"{gen} 1={n_points}"]:
                    raise GCSProtocolError(f"{self._where}: wave table {gen} holds {count!r}, sent {n_points} points")
            gens = self._generators
            client.set("WSL " + " ".join(f"{g} {g}" for g in gens))
            client.set("WGC " + " ".join(f"{g} 1" for g in gens))
            client.set(f"WTR 0 {wtr} 1")
            for j, axis in enumerate(self._axes):
                client.set(f"DRC {j + 1} {axis} 2")
            client.set(f"RTR {rtr}")
            client.set("DRT 0 9 0")
            if trigger_plan is not None:
                points = trigger_points(n_points, per_frame)
                client.set("TWC")
                for command in tws_commands(points):
                    client.send(command)
                client.check_error(f"TWS (trigger at {len(points)} wave points)")
                client.set(f"TRO {TRIGGER_LINE} 1")  # edges from the first point WGO outputs
                self._trigger_period = per_frame * wtr * servo
        self._wave_plan = {"wtr": wtr, "points": n_points, "rtr": rtr, "records": n_records, "dt": servo * rtr}
        if trigger_plan is not None:
            self._wave_plan.update(trigger_points=len(points), points_per_frame=per_frame,
                                   lead_points=self._trigger.lead_frames * per_frame)
        return self._wave_plan

    def _play_wave(self, trajectory: Trajectory, t0: float, *, plan: dict) -> None:
        client = self._require()
        self.clock.sleep_until(t0)
        if self._halt.is_set():
            return
        start = "WGO " + " ".join(f"{g} 1" for g in self._generators)
        with client.lock:
            if self._halt.is_set():  # stop() came while we waited for t0: never start the wave
                return
            client.send(start)
            t_start = self.clock.now()
            self._wave_active = True
            self._playing = (trajectory, t_start)
            if self._trigger is not None:
                self._trigger_started(t_start, plan["trigger_points"])
            client.check_error(start)
        dt, needed = plan["dt"], plan["records"]
        tables = " ".join(str(j + 1) for j in range(3))
        period = 1.0 / self.rate_hz
        give_up = t_start + trajectory.duration + 10 * period + 2 * self.timeout
        got, tick = 0, t_start
        while got < needed and not self._halt.is_set():
            tick += period
            self.clock.sleep_until(tick)
            recorded = int(client.query_axes("DRL?", ["1"])["1"])
            while got < min(recorded, needed) and not self._halt.is_set():
                n = min(DRR_CHUNK, min(recorded, needed) - got)
                command = f"DRR? {got + 1} {n} {tables}"
                header, data = parse_gcs_array(client.query(command), command, self._where)
                if data.shape != (n, 3):
                    raise GCSProtocolError(f"{self._where}: {command!r} returned {data.shape[0]} rows")
                device_t = (got + np.arange(n)) * dt
                self._deliver([StageSample(float(t_start + d), _pose(r), float(d)) for d, r in zip(device_t, data)])
                got += n
            if got < needed and self.clock.now() > give_up:
                raise StageError(f"{self._where}: data recorder stalled at {got} of {needed} samples")
        with client.lock:
            if self._wave_active and not self._halt.is_set():
                client.set("WGO " + " ".join(f"{g} 0" for g in self._generators))
                self._wave_active = False

    def poll(self) -> list[StageSample]:
        """Samples since the last call; once the driver thread faulted, those before the fault,
        then its StageError."""
        return self._support.take()

    def stop(self) -> None:
        """Stop all motion now. Idempotent; safe from any thread and from a signal handler.

        The halt flag ends the driver thread's loop. #24 (stop all: the axes and, on the E-727, the
        wave generators) goes out at once, without the lock, even between the bytes of another
        thread's exchange. Then, holding the lock (bounded by the timeout), #24 again, which
        cancels a setpoint the streaming thread sent between its last halt check and the first
        #24, and WGO n 0 for every generator if a wave was started, so the generators are off
        whatever #24 does. Once this holds the lock the thread sees the flag before it sends
        anything more, so no motion command follows stop()."""
        self._halt.set()
        if self._trigger_on and self._trigger is not None:
            self._trigger.end(self.clock.now())  # frames after the stop are no exposures of the run
        client = self._client
        if client is None:
            return
        try:
            client.stop_all()
        except StageError:
            return  # the link is gone; nothing more can reach the controller
        busy = self._running() or self._wave_active or self._trigger_on
        if not busy or not client.lock.acquire(timeout=self.timeout):
            return
        try:
            client.stop_all()
            if self._wave_active:
                client.send("WGO " + " ".join(f"{g} 0" for g in self._generators))
                self._wave_active = False
            if self._trigger_on:
                client.send(f"TRO {TRIGGER_LINE} 0")
                self._trigger_on = False
        except StageError:
            pass  # the link died after the first #24, which already stopped everything
        finally:
            client.lock.release()


def _pose(values_um: Sequence[float]) -> tuple[float, float, float, float]:
    """Controller um (x, y, z) -> pose [x, y, z, yaw=0] in m."""
    x, y, z = (float(v) / UM_PER_M for v in values_um)
    return (x, y, z, 0.0)


class _Held:
    """A trajectory led by `lead` s holding its start pose and followed by `tail` s holding its end
    pose (a triggered wave's frames before and after the motion)."""

    def __init__(self, trajectory: Trajectory, tail: float, lead: float = 0.0):
        self._inner, self._lead = trajectory, lead
        self.duration = lead + trajectory.duration + tail

    def _inner_t(self, t: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(t, dtype=float) - self._lead, 0.0, self._inner.duration)

    def position(self, t: np.ndarray) -> np.ndarray:
        return self._inner.position(self._inner_t(t))

    def velocity(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float) - self._lead
        held = (t < 0) | (t > self._inner.duration)
        return np.where(held[:, None], 0.0, self._inner.velocity(np.clip(t, 0.0, self._inner.duration)))
