"""Rotation vectors (UR's pose orientation) <-> matrices, and the yaw about base z the rig uses.

Pure maths, no driver state: URStage maps the TCP orientation to a stage yaw with these.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def rotvec_to_matrix(rv: Sequence[float]) -> np.ndarray:
    """Rodrigues' formula; a zero vector is the identity."""
    rv = np.asarray(rv, dtype=float)
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.eye(3)
    x, y, z = rv / angle
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def matrix_to_rotvec(r: np.ndarray) -> list[float]:
    """Angle in [0, pi]; near pi (tool pointing down) the axis comes from the symmetric part."""
    cos = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    angle = math.acos(cos)
    vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    if angle < math.pi / 2:
        s = float(np.linalg.norm(vee))
        return (vee * (math.asin(min(1.0, s)) / s)).tolist() if s > 1e-12 else vee.tolist()
    kk = ((r + r.T) / 2.0 - cos * np.eye(3)) / (1.0 - cos)
    i = int(np.argmax(np.diag(kk)))
    axis = kk[:, i] / math.sqrt(max(kk[i, i], 1e-300))
    if float(axis @ vee) < 0:
        axis = -axis
    return (axis * angle).tolist()


def rot_z(yaw: float) -> np.ndarray:
    """The rotation by yaw rad about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap(angle: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
