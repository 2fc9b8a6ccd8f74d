"""What a UR arm can follow: workspace, speed, yaw rate, and acceleration as following lag.

UR's speedL ramps the arm at max_accel (rotation at the same number in rad/s^2), so a velocity
step is not an error by itself; what counts is how far a velocity ramp-limited at max_accel falls
behind the trajectory: more than FOLLOW_TOLERANCE / YAW_FOLLOW_TOLERANCE is refused. Pure checks,
nothing moves.
"""
from __future__ import annotations

import math

import numpy as np

from drivers.interfaces import LimitError, Trajectory

FOLLOW_TOLERANCE = 5e-4  # m; largest lag the acceleration limit may cause
YAW_FOLLOW_TOLERANCE = 5e-3  # rad


def check_trajectory(trajectory: Trajectory, workspace: tuple[tuple[float, float, float], tuple[float, float, float]],
                     max_speed: float, max_yaw_rate: float, max_accel: float, period: float, name: str) -> None:
    """Raise LimitError naming `name` if the arm cannot follow the trajectory sampled every period s."""
    duration = float(trajectory.duration)
    if not math.isfinite(duration) or duration <= 0:
        raise LimitError(f"{name}: trajectory duration must be positive and finite, got {duration!r}")
    t = np.append(np.arange(0.0, duration, period), duration)
    pos = np.asarray(trajectory.position(t), dtype=float)
    vel = np.asarray(trajectory.velocity(t), dtype=float)
    if pos.shape != (t.size, 4) or vel.shape != (t.size, 4):
        raise LimitError(f"{name}: trajectory must give (N, 4) position and velocity, "
                         f"got {pos.shape} and {vel.shape}")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
        raise LimitError(f"{name}: trajectory has non-finite positions or velocities")
    lo, hi = workspace
    for axis, label in enumerate("xyz"):
        for bad, bound, word in ((pos[:, axis] < lo[axis], lo[axis], "below"),
                                 (pos[:, axis] > hi[axis], hi[axis], "above")):
            if bad.any():
                k = int(np.argmax(bad))
                raise LimitError(f"{name}: trajectory {label} = {pos[k, axis]:.4f} m at t = {t[k]:.3f} s is "
                                 f"{word} the workspace limit {bound:.4f} m")
    speed = np.linalg.norm(vel[:, :3], axis=1)
    if np.max(speed) > max_speed * (1 + 1e-9):
        k = int(np.argmax(speed))
        raise LimitError(f"{name}: trajectory speed {speed[k]:.4f} m/s at t = {t[k]:.3f} s exceeds "
                         f"max_speed {max_speed:g} m/s")
    yaw_rate = np.abs(vel[:, 3])
    if np.max(yaw_rate) > max_yaw_rate * (1 + 1e-9):
        k = int(np.argmax(yaw_rate))
        raise LimitError(f"{name}: trajectory yaw rate {vel[k, 3]:.4f} rad/s at t = {t[k]:.3f} s exceeds "
                         f"max_yaw_rate {max_yaw_rate:g} rad/s")
    _check_following(t, vel, max_speed, max_accel, period, name)


def _check_following(t: np.ndarray, vel: np.ndarray, max_speed: float, max_accel: float, period: float,
                     name: str) -> None:
    """The lag of a velocity ramp-limited at max_accel (what speedL does) behind the trajectory."""
    step = max_accel * period
    # from rest before the start, to rest after the end (the arm decelerates at max_accel)
    settle = int(math.ceil(max_speed / max_accel / period)) + 1
    full = np.vstack([np.zeros((1, 4)), vel, np.zeros((settle, 4))])
    dv = np.diff(full, axis=0)
    limit = step * (1 + 1e-9)
    if np.max(np.linalg.norm(dv[:, :3], axis=1)) <= limit and np.max(np.abs(dv[:, 3])) <= limit:
        return  # the ramp-limited arm matches the trajectory exactly
    dt = period
    vx = vy = vz = w = 0.0
    lx = ly = lz = lw = 0.0
    worst, worst_yaw, first = 0.0, 0.0, None
    for k, (tx, ty, tz, tw) in enumerate(full[1:].tolist()):
        dx, dy, dz = tx - vx, ty - vy, tz - vz
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        if n > step:
            dx, dy, dz = dx * step / n, dy * step / n, dz * step / n
        vx, vy, vz = vx + dx, vy + dy, vz + dz
        w += max(-step, min(step, tw - w))
        lx, ly, lz, lw = lx + (tx - vx) * dt, ly + (ty - vy) * dt, lz + (tz - vz) * dt, lw + (tw - w) * dt
        lag = math.sqrt(lx * lx + ly * ly + lz * lz)
        worst, worst_yaw = max(worst, lag), max(worst_yaw, abs(lw))
        if first is None and (lag > FOLLOW_TOLERANCE or abs(lw) > YAW_FOLLOW_TOLERANCE):
            first = t[min(k, t.size - 1)]
    if first is not None:
        raise LimitError(
            f"{name}: trajectory needs more acceleration than max_accel {max_accel:g} m/s^2 "
            f"(rad/s^2 for yaw): the arm would lag up to {worst * 1e3:.2f} mm / {worst_yaw * 1e3:.1f} mrad "
            f"behind, first beyond {FOLLOW_TOLERANCE * 1e3:g} mm / {YAW_FOLLOW_TOLERANCE * 1e3:g} mrad at "
            f"t = {first:.3f} s")
