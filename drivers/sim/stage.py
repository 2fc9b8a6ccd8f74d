"""A simulated NanoCube-like stage: setpoints followed through a first-order servo lag.

State advances lazily to the clock's now() whenever it is read, in fixed servo steps, so the same
code runs on a virtual clock (as fast as the CPU allows, deterministic for a seed) or in real time.
"""
from __future__ import annotations

import math
import threading
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from drivers.interfaces import Clock, StageError, StageLimits, StageSample, Trajectory
from drivers.spec import SpecError, SpecOptions
from drivers.trigger import TriggerSchedule


@dataclass(frozen=True)
class SimStageSettings:
    """Defaults model a PI P-611.3 NanoCube on an E-727: 100 um travel per axis, closed loop."""

    travel_min: tuple[float, float, float] = (0.0, 0.0, 0.0)
    travel_max: tuple[float, float, float] = (100e-6, 100e-6, 100e-6)
    max_velocity: float = 1e-3  # m/s per axis
    max_acceleration: float = 0.5  # m/s^2 per axis
    servo_lag: float = 0.005  # s, first-order time constant of the closed loop
    servo_rate: float = 1000.0  # Hz, integration step of the simulated servo
    position_noise: float = 2e-9  # m, 1 sigma sensor noise on reported positions
    feedback_rate: float = 100.0  # Hz, actual-position samples delivered by poll()
    initial: tuple[float, float, float] = (50e-6, 50e-6, 50e-6)
    in_position_tolerance: float = 1e-9  # m, move_to returns once this close
    max_yaw_rate: float = 0.0  # rad/s; 0 = no yaw axis
    max_yaw_acceleration: float = 0.0  # rad/s^2


# `--stage sim:NAME`: stages to simulate. "ur" is a UR-like planar carrier (TCP x, y, z and yaw about
# the base z) so UR protocols run on the virtual clock without a controller.
PRESETS: dict[str, SimStageSettings] = {
    "nanocube": SimStageSettings(),
    "ur": SimStageSettings(travel_min=(-0.8, -0.8, 0.0), travel_max=(0.8, 0.8, 1.0), max_velocity=0.25,
                           max_acceleration=1.0, servo_lag=0.004, servo_rate=500.0, position_noise=20e-6,
                           feedback_rate=125.0, initial=(0.40, -0.10, 0.30), in_position_tolerance=1e-6,
                           max_yaw_rate=1.0, max_yaw_acceleration=2.0),
}


class SimStage:
    """Implements drivers.interfaces.Stage without hardware."""

    @classmethod
    def from_spec(cls, target: str, options: dict[str, str], clock: Clock, *, seed: int = 0, **_) -> "SimStage":
        """`sim[:PRESET]` (PRESETS; default nanocube); no options."""
        preset = target or "nanocube"
        if preset not in PRESETS:
            raise SpecError(f"sim stage: unknown simulated stage {preset!r} (known: {', '.join(PRESETS)})")
        SpecOptions(options, f"sim:{preset}").done()
        return cls(clock, PRESETS[preset], seed=seed, model=f"simulated {preset}")

    def __init__(self, clock: Clock, settings: SimStageSettings = SimStageSettings(), seed: int = 0,
                 model: str = "simulated NanoCube (P-611.3-like)"):
        self.name = "sim"
        self.model = model
        self.clock = clock
        self.settings = settings
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        self._connected = False
        self._pos = np.array([*settings.initial, 0.0])
        self._t = clock.now()
        self._hold = self._pos.copy()  # setpoint when no trajectory runs
        self._trajectory: Trajectory | None = None
        self._t0 = 0.0
        self._next_feedback = self._t
        self._samples: list[StageSample] = []
        self.commands: list[str] = []  # every motion verb received, so tests can prove nothing moved
        self._trigger: TriggerSchedule | None = None

    # -- lifecycle -------------------------------------------------------------------------
    def connect(self) -> None:
        self._connected = True
        self._t = self.clock.now()
        self._next_feedback = self._t

    def close(self) -> None:
        if self._connected:
            self.stop()
        self._connected = False

    def limits(self) -> StageLimits:
        s = self.settings
        return StageLimits(s.travel_min, s.travel_max, (s.max_velocity,) * 3, (s.max_acceleration,) * 3,
                           s.max_yaw_rate, s.max_yaw_acceleration)

    def check(self, trajectory: Trajectory) -> None:
        """Nothing beyond the generic limit check (which covers the yaw axis too)."""

    def describe(self) -> dict:
        return {"driver": "sim", "model": self.model, **asdict(self.settings)}

    # -- motion ----------------------------------------------------------------------------
    def _require_connected(self) -> None:
        if not self._connected:
            raise StageError("sim stage: not connected")

    def move_to(self, pose: Sequence[float], timeout: float = 30.0) -> None:
        """Go there along a straight line at half the velocity limit, then settle within tolerance."""
        self._require_connected()
        self.commands.append("move_to")
        target = np.zeros(4)
        target[: len(pose)] = pose
        with self._lock:
            self._advance()
            start = self._hold.copy()
        distance = float(np.max(np.abs(target[:3] - start[:3])))
        travel = distance / (0.5 * self.settings.max_velocity)
        if travel + 5 * self.settings.servo_lag > timeout:
            raise StageError(f"sim stage: move to {target[:3]} m would take {travel:.1f} s > timeout {timeout} s")
        t_start = self.clock.now()
        line = _Line(start, target, max(travel, 1e-9))
        with self._lock:
            self._trajectory, self._t0 = line, t_start
        self.clock.sleep_until(t_start + travel)
        deadline = t_start + timeout
        while True:  # settle: wait until the lagging servo is within tolerance of the target
            with self._lock:
                self._advance()
                error = float(np.max(np.abs(self._pos[:3] - target[:3])))
            if error <= self.settings.in_position_tolerance:
                break
            if self.clock.now() > deadline:
                raise StageError(f"sim stage: not in position after {timeout} s (error {error * 1e9:.1f} nm)")
            self.clock.sleep_until(self.clock.now() + self.settings.servo_lag)
        with self._lock:
            self._trajectory = None
            self._hold = target

    def arm_trigger(self, fps: float) -> TriggerSchedule:
        """A trigger output firing exactly every 1/fps s from each trajectory's t0 (lead_frames
        edges before it) until stop()."""
        self._trigger = TriggerSchedule(fps)
        return self._trigger

    def start(self, trajectory: Trajectory, t0: float) -> float:
        self._require_connected()
        self.commands.append("start")
        with self._lock:
            self._advance()
            self._trajectory, self._t0 = trajectory, t0
        if self._trigger is not None:
            period = 1.0 / self._trigger.requested_fps
            self._trigger.begin(t0 - self._trigger.lead_frames * period, period)
        return t0

    def stop(self) -> None:
        """Freeze the setpoint where the stage is now (callable from a signal handler)."""
        if self._trigger is not None and self._trigger.start is not None:
            self._trigger.end(self.clock.now())
        with self._lock:
            if self._connected:
                self._advance()
            self._trajectory = None
            self._hold = self._pos.copy()

    # -- readback --------------------------------------------------------------------------
    def poll(self) -> list[StageSample]:
        self._require_connected()
        with self._lock:
            self._advance()
            out, self._samples = self._samples, []
        return out

    def actual(self) -> StageSample:
        with self._lock:
            self._advance()
            return StageSample(self._t, tuple(self._noisy(self._pos)))

    def true_pose(self, t: float | None = None) -> np.ndarray:
        """Noise-free pose for the simulated camera, which sees the real stage. The stage lives on the
        same clock, so the exposure time t is its now()."""
        with self._lock:
            self._advance()
            return self._pos.copy()

    # -- simulation ------------------------------------------------------------------------
    def _setpoints(self, t: np.ndarray) -> np.ndarray:
        """Commanded pose at each servo time (N, 4): hold before t0, trajectory, hold its end after."""
        if self._trajectory is None:
            return np.broadcast_to(self._hold, (t.size, 4))
        tau = t - self._t0
        sp = self._trajectory.position(np.clip(tau, 0.0, self._trajectory.duration))
        sp[tau < 0] = self._hold
        return sp

    def _noisy(self, pose: np.ndarray) -> np.ndarray:
        noisy = pose.copy()
        noisy[:3] += self._rng.normal(0.0, self.settings.position_noise, 3)
        return noisy

    def _advance(self) -> None:
        """Integrate the servo from the last state to clock.now() in servo_rate steps (exact ZOH)."""
        dt = 1.0 / self.settings.servo_rate
        n = int((self.clock.now() - self._t) / dt + 1e-9)
        if n <= 0:
            return
        times = self._t + dt * np.arange(1, n + 1)
        setpoints = self._setpoints(times)
        alpha = 1.0 - math.exp(-dt / self.settings.servo_lag)
        fb_dt = 1.0 / self.settings.feedback_rate
        pos = self._pos
        for k in range(n):
            pos = pos + alpha * (setpoints[k] - pos)
            if times[k] + 1e-12 >= self._next_feedback:
                self._samples.append(StageSample(float(times[k]), tuple(self._noisy(pos))))
                self._next_feedback += fb_dt
        self._pos, self._t = pos, float(times[-1])


class _Line:
    """Straight move used by move_to; a minimal Trajectory."""

    def __init__(self, a: np.ndarray, b: np.ndarray, duration: float):
        self.a, self.b, self.duration = a, b, duration

    def position(self, t: np.ndarray) -> np.ndarray:
        s = np.clip(np.asarray(t) / self.duration, 0.0, 1.0)[:, None]
        return self.a + (self.b - self.a) * s

    def velocity(self, t: np.ndarray) -> np.ndarray:
        return np.broadcast_to((self.b - self.a) / self.duration, (np.size(t), 4)).copy()
