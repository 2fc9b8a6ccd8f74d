"""Tiny Trajectory implementations for the PI tests (drivers.interfaces.Trajectory, SI units)."""
from __future__ import annotations

import numpy as np


class Line:
    """Constant velocity v (m/s, xyz) from p0 (m, xyz) for duration s."""

    def __init__(self, p0, v, duration: float):
        self.p0 = np.array([*p0, 0.0])
        self.v = np.array([*v, 0.0])
        self.duration = duration

    def position(self, t):
        return self.p0 + self.v * np.asarray(t, dtype=float)[:, None]

    def velocity(self, t):
        return np.tile(self.v, (np.size(t), 1))


class Circle:
    """Counter-clockwise circle in x-y about centre (m) with radius r (m) at w rad/s."""

    def __init__(self, centre, r: float, w: float, duration: float):
        self.centre, self.r, self.w, self.duration = np.array(centre, dtype=float), r, w, duration

    def position(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros((t.size, 4))
        out[:, :3] = self.centre
        out[:, 0] += self.r * np.cos(self.w * t)
        out[:, 1] += self.r * np.sin(self.w * t)
        return out

    def velocity(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros((t.size, 4))
        out[:, 0] = -self.r * self.w * np.sin(self.w * t)
        out[:, 1] = self.r * self.w * np.cos(self.w * t)
        return out


class Yaw(Line):
    """A line that also commands a yaw rate (a NanoCube must refuse it)."""

    def position(self, t):
        out = super().position(t)
        out[:, 3] = 0.1 * np.asarray(t, dtype=float)
        return out

    def velocity(self, t):
        out = super().velocity(t)
        out[:, 3] = 0.1
        return out
