"""Pure computations for the PI driver: limit checks on a trajectory and wave/recorder timing.

No I/O: everything here is tested exactly without a controller.
"""
from __future__ import annotations

import math

import numpy as np

from drivers.interfaces import LimitError, StageLimits, Trajectory

AXES = "xyz"
CHECK_RATE = 1000.0  # Hz: how densely a trajectory is sampled for the limit check
_TOLERANCE = 1e-12  # m: float round-off at a travel boundary


def sample(trajectory: Trajectory, t: np.ndarray) -> np.ndarray:
    """trajectory.position at t clipped to [0, duration], validated to shape (N, 4)."""
    t = np.clip(np.asarray(t, dtype=float), 0.0, trajectory.duration)
    pos = np.asarray(trajectory.position(t), dtype=float)
    if pos.shape != (t.size, 4):
        raise LimitError(f"trajectory.position returned shape {pos.shape}, expected ({t.size}, 4)")
    return pos


def check_trajectory(trajectory: Trajectory, limits: StageLimits, where: str) -> None:
    """LimitError if the trajectory leaves travel, velocity or acceleration limits or uses yaw."""
    duration = float(trajectory.duration)
    if not math.isfinite(duration) or duration < 0:
        raise LimitError(f"{where}: trajectory duration {duration} s is not a finite, non-negative time")
    t = np.linspace(0.0, duration, max(2, int(math.ceil(duration * CHECK_RATE)) + 1))
    pos = sample(trajectory, t)
    vel = np.asarray(trajectory.velocity(t), dtype=float)
    if vel.shape != pos.shape:
        raise LimitError(f"{where}: trajectory.velocity returned shape {vel.shape}, expected {pos.shape}")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
        raise LimitError(f"{where}: trajectory has non-finite positions or velocities")
    if np.any(pos[:, 3] != 0) or np.any(vel[:, 3] != 0):
        raise LimitError(f"{where}: trajectory commands a yaw, but a NanoCube has no yaw axis")
    for i, axis in enumerate(AXES):
        lo, hi = limits.travel_min[i], limits.travel_max[i]
        bad = np.nonzero((pos[:, i] < lo - _TOLERANCE) | (pos[:, i] > hi + _TOLERANCE))[0]
        if bad.size:
            k = bad[0]
            raise LimitError(f"{where}: {axis} reaches {pos[k, i] * 1e6:.3f} um at t={t[k]:.3f} s, outside the "
                             f"travel {lo * 1e6:.3f}..{hi * 1e6:.3f} um")
        peak = np.max(np.abs(vel[:, i]))
        if peak > limits.max_velocity[i] * (1 + 1e-9):
            k = int(np.argmax(np.abs(vel[:, i])))
            raise LimitError(f"{where}: {axis} velocity {peak * 1e6:.3f} um/s at t={t[k]:.3f} s exceeds the "
                             f"limit {limits.max_velocity[i] * 1e6:.3f} um/s")
        if t.size > 1:
            accel = np.abs(np.diff(vel[:, i])) / np.diff(t)
            if accel.size and np.max(accel) > limits.max_acceleration[i] * (1 + 1e-9):
                k = int(np.argmax(accel))
                raise LimitError(f"{where}: {axis} acceleration {accel[k]:.3g} m/s^2 at t={t[k]:.3f} s exceeds "
                                 f"the limit {limits.max_acceleration[i]:.3g} m/s^2")


def rate_divider(duration: float, servo_time: float, rate_hz: float, max_points: int) -> tuple[int, int]:
    """Servo cycles per point (WTR / RTR) near rate_hz, and the points needed to cover duration.

    The divider grows until the points fit in max_points (a wave table or a record table).
    """
    divider = max(1, round(1.0 / (rate_hz * servo_time)))
    while True:
        points = int(math.ceil(duration / (servo_time * divider) - 1e-9)) + 1
        if points <= max_points:
            return divider, points
        divider = int(math.ceil(divider * points / max_points))
