"""The hardware contract: the few verbs the runner may call on a stage, a camera and a clock.

The runner only ever sees these Protocols, so a new driver is one module plus one row in
drivers.registry's table (its from_spec parses its own spec). Units are SI:
positions in m, yaw in rad, times in s on the rig's one clock (see drivers.clock).

A stage pose is a 4-vector ``[x, y, z, yaw]``. Stages without a yaw axis report yaw 0 and refuse
profiles that command one.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from ground.errors import BadInput, DeviceError


class StageError(DeviceError):
    """A stage refused a command or lost its connection; the message names the device and cause."""


class CameraError(DeviceError):
    """A camera could not be opened or stopped delivering frames."""


class LimitError(BadInput):
    """A trajectory leaves the stage's travel, velocity or acceleration limits (nothing moved)."""


@dataclass(frozen=True)
class StageLimits:
    """What the stage can do; every profile is checked against this before any motion.

    travel_min/travel_max: per-axis [x, y, z] travel in m. max_velocity: per-axis m/s.
    max_acceleration: per-axis m/s^2. max_yaw_rate: rad/s (0 = no yaw axis).
    """

    travel_min: tuple[float, float, float]
    travel_max: tuple[float, float, float]
    max_velocity: tuple[float, float, float]
    max_acceleration: tuple[float, float, float]
    max_yaw_rate: float = 0.0
    max_yaw_acceleration: float = 0.0


@dataclass(frozen=True)
class StageSample:
    """One actual-position reading: host-clock time, pose [x, y, z, yaw], optional device time."""

    t: float
    pose: tuple[float, float, float, float]
    device_t: float | None = None


@dataclass
class Frame:
    """One camera frame. image: HxW uint8 (mono8) or HxWx3 (rgb8).

    t: host-clock time of exposure/grab; device_t: the camera driver's own stamp where it has one;
    seq: the device's frame counter, so gaps mean dropped frames.
    """

    image: np.ndarray
    t: float
    seq: int
    device_t: float | None = None
    encoding: str = "mono8"


@runtime_checkable
class Trajectory(Protocol):
    """A motion known exactly in time: t in s from the trajectory's start, vectorised over t."""

    @property
    def duration(self) -> float: ...

    def position(self, t: np.ndarray) -> np.ndarray:
        """Absolute pose [x, y, z, yaw] at each t, shape (N, 4)."""
        ...

    def velocity(self, t: np.ndarray) -> np.ndarray:
        """Velocity [vx, vy, vz, yaw_rate] at each t, shape (N, 4)."""
        ...


@runtime_checkable
class Clock(Protocol):
    """The rig's one time base. Real: time.monotonic. Virtual: advances only when asked."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None:
        """Return once now() >= t (a virtual clock jumps there at once)."""
        ...

    @property
    def is_virtual(self) -> bool: ...


@runtime_checkable
class Stage(Protocol):
    """A positioning device: connect, check, move, follow a trajectory, report, stop."""

    name: str

    def connect(self) -> None:
        """Open the link, switch servos on, read limits. Raises StageError with a clear message."""
        ...

    def close(self) -> None:
        """Stop if moving and release the link. Idempotent."""
        ...

    def limits(self) -> StageLimits: ...

    def check(self, trajectory: Trajectory) -> None:
        """Raise LimitError if the trajectory cannot be run as given; never moves anything.

        Drivers add device-specific checks here (e.g. ask the controller); the runner also checks
        the trajectory against limits() itself before calling this.
        """
        ...

    def move_to(self, pose: Sequence[float], timeout: float = 30.0) -> None:
        """Go to pose [x, y, z, yaw] and block until there (within the device's tolerance)."""
        ...

    def start(self, trajectory: Trajectory, t0: float) -> float:
        """Begin following trajectory with its t=0 at clock time t0; the clock time its t=0 falls at.

        The driver chooses how: stream setpoints from its own thread at its rate, or upload to the
        controller (wave generator, robot script). An upload that outlasts the lead before t0 (a
        long table, a busy host) starts the trajectory that much later rather than failing: the
        time returned is then later than t0, and the caller's profile starts there. Faults
        surface from poll().
        """
        ...

    def poll(self) -> list[StageSample]:
        """Actual-position samples gathered since the last call (host clock), oldest first.

        Raises StageError if the device faulted or the link is lost.
        """
        ...

    def actual(self) -> StageSample:
        """The latest actual pose (may query the device)."""
        ...

    def stop(self) -> None:
        """Stop all motion now. Immediate, idempotent, safe from any thread or a signal handler.

        Nothing the driver sends after stop() moves the stage: streaming ends, a wave generator is
        switched off, a robot gets its speed stop. What is left when the rig cannot call it at all
        (SIGKILL, a power cut) differs per stage:

        - UR (`ur:HOST`): the driver runs in a child process. SIGKILL of the rig alone: the child
          sees its pipe end and stops and closes the driver itself. SIGKILL of both (the process
          group, the OOM killer): the controller's RTDE watchdog, armed at connect, ends the control
          script once its register goes unwritten for 0.5 s, and the arm stops. Both are tested
          against the simulated controller (tests/ur/test_sigkill.py).
        - PI E-727 (`pi:PORT`): the controller has no host watchdog. A trajectory streamed
          setpoint by setpoint stops at the last setpoint (the stage holds there); a wave-mode run
          keeps playing its wave table to the end (with WGC's cycle count, once) after the rig is
          gone. Nothing on the host can stop it after SIGKILL; only a later client's #24 / WGO n 0.
        - sim: in-process, it dies with the rig.
        """
        ...

    def describe(self) -> dict:
        """Driver, port, device identity and settings, for the log's `hardware` metadata."""
        ...


@runtime_checkable
class Camera(Protocol):
    """A frame source stamped on the rig clock."""

    name: str
    width: int
    height: int
    fps: float

    def open(self) -> None: ...

    def close(self) -> None: ...

    def grab(self, timeout: float = 2.0) -> Frame | None:
        """The next frame (blocks until it is exposed); None at end of stream (files).

        Raises CameraError if no frame arrives within timeout.
        """
        ...

    def describe(self) -> dict: ...
