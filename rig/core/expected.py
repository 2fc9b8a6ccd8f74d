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
    t = np.arange(0.0, trajectory.duration + dt, dt)
    poses, vels = trajectory.position(t), trajectory.velocity(t)
    best = 0.0
    for pose, vel in zip(poses, vels):
        _, v = marker_states(pose, vel, markers, calibration)
        best = max(best, float(np.max(np.abs(v))))
    return best
