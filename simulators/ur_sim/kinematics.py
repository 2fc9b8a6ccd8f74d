"""UR5e kinematics and rotation-vector maths for the simulated arm.

The simulated controller keeps joint angles and the TCP pose consistent: Cartesian commands move
the TCP and the joints follow by differential inverse kinematics, joint commands move the joints
and the TCP follows by forward kinematics. Denavit-Hartenberg parameters are Universal Robots'
published UR5e values (m, rad); the TCP is the tool flange (no TCP offset).

Poses are UR style [x, y, z, rx, ry, rz]: position in the base frame and a rotation vector (axis
times angle, angle in [0, pi]).
"""
from __future__ import annotations

import math

import numpy as np

D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)

# A "tool pointing down" home: TCP at about (0.49, 0.13, 0.49) m, tool z along -base z.
HOME_Q = (math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotvec_to_matrix(rv) -> np.ndarray:
    """Rodrigues' formula."""
    rv = np.asarray(rv, dtype=float)
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.eye(3) + skew(rv)
    k = skew(rv / angle)
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector with angle in [0, pi]; exact near pi too (the tool-down case)."""
    cos = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    angle = math.acos(cos)
    vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0  # sin(angle) * axis
    if angle < math.pi / 2:
        s = float(np.linalg.norm(vee))
        if s < 1e-12:
            return vee
        return vee * (math.asin(min(1.0, s)) / s)
    # k k^T = (sym(R) - cos I) / (1 - cos): take the best-conditioned column, sign from vee
    kk = ((r + r.T) / 2.0 - cos * np.eye(3)) / (1.0 - cos)
    i = int(np.argmax(np.diag(kk)))
    axis = kk[:, i] / math.sqrt(max(kk[i, i], 1e-300))
    if float(axis @ vee) < 0:
        axis = -axis
    return axis * angle


_D = np.array(D)
_A = np.array(A)
_COS_ALPHA = np.cos(ALPHA)
_SIN_ALPHA = np.sin(ALPHA)


def forward(q) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """TCP position, rotation matrix, and the 7 joint frames (base .. flange) as 4x4 transforms.

    The six Denavit-Hartenberg steps are filled in one vectorised pass: this runs several times
    per 2 ms simulator cycle, where building each step from nested lists cost most of the cycle."""
    q = np.asarray(q, dtype=float)
    ct, st = np.cos(q), np.sin(q)
    steps = np.zeros((6, 4, 4))
    steps[:, 0, 0] = ct
    steps[:, 0, 1] = -st * _COS_ALPHA
    steps[:, 0, 2] = st * _SIN_ALPHA
    steps[:, 0, 3] = _A * ct
    steps[:, 1, 0] = st
    steps[:, 1, 1] = ct * _COS_ALPHA
    steps[:, 1, 2] = -ct * _SIN_ALPHA
    steps[:, 1, 3] = _A * st
    steps[:, 2, 1] = _SIN_ALPHA
    steps[:, 2, 2] = _COS_ALPHA
    steps[:, 2, 3] = _D
    steps[:, 3, 3] = 1.0
    t = np.eye(4)
    frames = [t]
    for step in steps:
        t = t.dot(step)  # ndarray.dot: half the overhead of @ on 4x4
        frames.append(t)
    return t[:3, 3].copy(), t[:3, :3].copy(), frames


def jacobian(frames: list[np.ndarray]) -> np.ndarray:
    """Geometric Jacobian (6x6, rows vx vy vz wx wy wz) in the base frame.

    The six cross products are written out over stacked axes: np.cross per joint was most of
    the simulator's cycle."""
    stacked = np.array(frames[:6])
    z = stacked[:, :3, 2]
    lever = frames[-1][:3, 3] - stacked[:, :3, 3]
    jac = np.empty((6, 6))
    jac[0] = z[:, 1] * lever[:, 2] - z[:, 2] * lever[:, 1]
    jac[1] = z[:, 2] * lever[:, 0] - z[:, 0] * lever[:, 2]
    jac[2] = z[:, 0] * lever[:, 1] - z[:, 1] * lever[:, 0]
    jac[3:] = z.T
    return jac


_DAMPING = 1e-6 * np.eye(6)


def track(q: np.ndarray, p_target: np.ndarray, r_target: np.ndarray, iterations: int = 3,
          tolerance: float = 1e-9) -> tuple[np.ndarray, float]:
    """Joint angles near q that put the TCP at the target (damped least squares), and the residual.

    Called every controller cycle with a target a few mm away at most, so a couple of Newton steps
    from the previous joint angles converge; the residual (m + rad) tells an unreachable target.
    """
    q = np.array(q, dtype=float)
    residual = math.inf
    for _ in range(iterations):
        p, r, frames = forward(q)
        err = np.concatenate([p_target - p, matrix_to_rotvec(r_target @ r.T)])
        residual = float(np.linalg.norm(err))
        if residual < tolerance:
            break
        jac = jacobian(frames)
        q += jac.T @ np.linalg.solve(jac @ jac.T + _DAMPING, err)
    return q, residual
