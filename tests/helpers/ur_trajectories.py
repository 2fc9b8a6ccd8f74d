"""Small exact trajectories for the UR tests (drivers.interfaces.Trajectory), independent of rig."""
from __future__ import annotations

import numpy as np


class Polyline:
    """Straight edges at constant speed through `corners` (x, y, z), turning at `yaw_rate` rad/s.

    Translation steps its velocity at the corners (the UR ramps through them at its acceleration
    limit); the yaw rate ramps up over the first `yaw_ramp` s and down over the last.
    """

    def __init__(self, corners, speed: float, yaw_rate: float = 0.0, yaw0: float = 0.0,
                 yaw_ramp: float = 0.0) -> None:
        self.corners = np.asarray(corners, dtype=float)
        lengths = np.linalg.norm(np.diff(self.corners, axis=0), axis=1)
        self.times = np.concatenate([[0.0], np.cumsum(lengths / speed)])
        self.speed = speed
        self.yaw_rate = yaw_rate
        self.yaw0 = yaw0
        self.yaw_ramp = yaw_ramp
        assert 2 * yaw_ramp <= self.duration

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def _yaw(self, t):
        w, r, end = self.yaw_rate, self.yaw_ramp, self.duration
        if r == 0:
            return w * t, np.full(t.size, w)
        up, down = t < r, t > end - r
        tail = t - (end - r)
        yaw = np.where(up, w * t * t / (2 * r),
                       np.where(down, w * r / 2 + w * (end - 2 * r) + w * tail - w * tail * tail / (2 * r),
                                w * r / 2 + w * (t - r)))
        rate = w * np.minimum(1.0, np.minimum(t / r, (end - t) / r))
        return yaw, rate

    def position(self, t):
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        xyz = np.stack([np.interp(t, self.times, self.corners[:, i]) for i in range(3)], axis=1)
        return np.column_stack([xyz, self.yaw0 + self._yaw(t)[0]])

    def velocity(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        seg = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        edge = np.diff(self.corners, axis=0)[seg]
        v = edge / np.linalg.norm(edge, axis=1, keepdims=True) * self.speed
        out = np.column_stack([v, self._yaw(np.clip(t, 0.0, self.duration))[1]])
        out[(t < 0) | (t > self.duration)] = 0.0
        return out


def square(start, side: float, speed: float, yaw_rate: float, yaw_ramp: float = 0.25) -> Polyline:
    """A square in the x-y plane, counter-clockwise from `start` [x, y, z, yaw]."""
    x, y, z, yaw = start
    corners = [(x, y, z), (x + side, y, z), (x + side, y + side, z), (x, y + side, z), (x, y, z)]
    return Polyline(corners, speed, yaw_rate, yaw, yaw_ramp)
