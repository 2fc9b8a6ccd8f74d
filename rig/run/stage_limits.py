"""Check a whole trajectory against a stage's limits before anything moves.

Every violation is reported in one line naming the axis, the value, the limit and when it
happens, in micrometres (the lab's unit at this edge).
"""
from __future__ import annotations

import numpy as np

from drivers.interfaces import LimitError, StageLimits
from rig.run.profiles import Profile

AXES = "xyz"
_TOLERANCE = 1e-12  # m: ignore float round-off at a travel boundary


def check_profile(profile: Profile, start: np.ndarray, limits: StageLimits, *, where: str = "profile") -> None:
    """Raise LimitError for travel, velocity, acceleration or yaw violations (nothing has moved)."""
    profile = profile.as_profile()
    lo, hi = profile.envelope(start)
    for i, axis in enumerate(AXES):
        if lo[i] < limits.travel_min[i] - _TOLERANCE or hi[i] > limits.travel_max[i] + _TOLERANCE:
            t = _first_time(profile, start, i, limits.travel_min[i], limits.travel_max[i])
            raise LimitError(
                f"{where}: {axis} reaches {lo[i] * 1e6:.3f}..{hi[i] * 1e6:.3f} um (at t={t:.3f} s), outside the "
                f"stage travel {limits.travel_min[i] * 1e6:.3f}..{limits.travel_max[i] * 1e6:.3f} um")
    speed = profile.max_speed()
    for i, axis in enumerate(AXES):
        if speed[i] > limits.max_velocity[i] * (1 + 1e-9):
            raise LimitError(f"{where}: {axis} velocity {speed[i] * 1e6:.3f} um/s exceeds the stage limit "
                             f"{limits.max_velocity[i] * 1e6:.3f} um/s")
    accel = profile.max_acceleration()
    for i, axis in enumerate(AXES):
        if accel[i] > limits.max_acceleration[i] * (1 + 1e-9):
            raise LimitError(f"{where}: {axis} acceleration {accel[i] * 1e6:.1f} um/s^2 exceeds the stage limit "
                             f"{limits.max_acceleration[i] * 1e6:.1f} um/s^2")
    for t, jump in profile.velocity_jumps():
        i = int(np.argmax(np.abs(jump)))
        name = AXES[i] if i < 3 else "yaw"
        unit = "um/s" if i < 3 else "rad/s"
        size = jump[i] * (1e6 if i < 3 else 1.0)
        raise LimitError(f"{where}: {name} velocity jumps by {size:.3f} {unit} at t={t:.3f} s (infinite "
                         f"acceleration); put a ramp() there")
    yaw_used = speed[3] > 0 or abs(start[3]) > 0
    if yaw_used and limits.max_yaw_rate <= 0:
        raise LimitError(f"{where}: commands a yaw, but this stage has no yaw axis")
    if speed[3] > limits.max_yaw_rate * (1 + 1e-9):
        raise LimitError(f"{where}: yaw rate {speed[3]:.3f} rad/s exceeds the stage limit {limits.max_yaw_rate:.3f} rad/s")
    if accel[3] > limits.max_yaw_acceleration * (1 + 1e-9) and yaw_used:
        raise LimitError(f"{where}: yaw acceleration {accel[3]:.3f} rad/s^2 exceeds the stage limit "
                         f"{limits.max_yaw_acceleration:.3f} rad/s^2")


def _first_time(profile: Profile, start: np.ndarray, axis: int, lo: float, hi: float) -> float:
    t = profile.sample_times()  # bounded in number, every extreme included
    x = start[axis] + profile.displacement(t)[:, axis]
    bad = np.nonzero((x < lo - _TOLERANCE) | (x > hi + _TOLERANCE))[0]
    return float(t[bad[0]]) if bad.size else 0.0
