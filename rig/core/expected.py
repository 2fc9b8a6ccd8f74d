"""What each motion model should estimate, from the commanded trajectory and the calibration.

The marks' true image-plane positions and velocities follow from the commanded pose and its
velocity; the expected parameters are the least-squares fit of the model to exactly those
velocities. That gives the textbook answers (translation: b = A v; rigid: omega = yaw rate;
rotation about the origin: the circle's angular rate when the camera looks at its centre) and a
defined value for any model/motion pair.
"""
from __future__ import annotations

import numpy as np

from rig.core.calibration import Calibration


def marker_states(pose: np.ndarray, velocity: np.ndarray, markers: np.ndarray,
                  calibration: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """Image-plane positions and velocities (M, 2) of the marks for one pose and velocity (4,)."""
    c, s = np.cos(pose[3]), np.sin(pose[3])
    rotated = markers @ np.array([[c, s], [-s, c]])  # R(yaw) m, as rows
    world = pose[:2] + rotated
    world_v = velocity[:2] + velocity[3] * np.stack([-rotated[:, 1], rotated[:, 0]], axis=1)
    return calibration.to_image(world), calibration.velocity_to_image(world_v)


def expected_params(model, trajectory, t: np.ndarray, markers: np.ndarray,
                    calibration: Calibration) -> np.ndarray:
    """Expected parameter vectors (N, k) at run times t (s from the profile's start)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    poses, vels = trajectory.position(t), trajectory.velocity(t)
    out = np.empty((t.size, len(model.params)))
    for i in range(t.size):
        points, v = marker_states(poses[i], vels[i], markers, calibration)
        phi = model.regressor(points)
        out[i] = np.linalg.lstsq(phi, v.reshape(-1), rcond=None)[0]
    return out


def max_image_speed(trajectory, markers: np.ndarray, calibration: Calibration, dt: float = 0.01) -> float:
    """Largest image-plane speed (px/s) of any mark over the trajectory (sets the SMO gain M)."""
    t_all = np.arange(0.0, trajectory.duration + dt, dt)
    markers = np.asarray(markers, dtype=float).reshape(-1, 2)
    best = 0.0
    for first in range(0, t_all.size, 50_000):  # vectorised in bounded pieces: a long profile stays cheap
        t = t_all[first:first + 50_000]
        poses, vels = trajectory.position(t), trajectory.velocity(t)
        c, s = np.cos(poses[:, 3])[:, None], np.sin(poses[:, 3])[:, None]
        rx, ry = markers[:, 0] * c - markers[:, 1] * s, markers[:, 0] * s + markers[:, 1] * c  # R(yaw) m
        world_v = np.stack([vels[:, :1] - vels[:, 3:4] * ry, vels[:, 1:2] + vels[:, 3:4] * rx], axis=-1)
        best = max(best, float(np.max(np.abs(calibration.velocity_to_image(world_v)))))
    return best
