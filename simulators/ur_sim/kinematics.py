"""UR5e kinematics and rotation-vector maths for the simulated arm.

The simulated controller keeps joint angles and the TCP pose consistent: Cartesian commands move
the TCP and the joints follow by differential inverse kinematics, joint commands move the joints
and the TCP follows by forward kinematics. Denavit-Hartenberg parameters are Universal Robots'
published UR5e values (m, rad); the TCP is the tool flange (no TCP offset).

Poses are UR style [x, y, z, rx, ry, rz]: position in the base frame and a rotation vector (axis
times angle, angle in [0, pi]).

This runs several times per 2 ms controller cycle in a SCHED_FIFO thread that shares the host with
rig's capture loop, so the maths is numba-compiled (the house style of estimator/kernels.py: small
kernels, no scipy, 3x3/4x4/6x6 algebra written out) and `track` is one compiled call per cycle.
The public functions are thin wrappers that take lists, tuples or arrays and hand the kernels
C-contiguous float64 arrays, so each kernel has one specialisation, warmed up at import.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)

# A "tool pointing down" home: TCP at about (0.49, 0.13, 0.49) m, tool z along -base z.
HOME_Q = (math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)

_D = np.array(D)
_A = np.array(A)
_COS_ALPHA = np.cos(ALPHA)
_SIN_ALPHA = np.sin(ALPHA)
_DAMPING = 1e-6  # added to the diagonal of J J^T: keeps the step finite at a singularity


# -- compiled kernels (write into caller-owned arrays; _track allocates its scratch once) -------

@njit(cache=True)
def _rotvec_to_matrix_into(rv: np.ndarray, out: np.ndarray) -> None:
    """out (3, 3) <- Rodrigues' formula; I + skew(rv) below 1e-12 rad, where rv / angle is noise."""
    angle = np.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2])
    if angle < 1e-12:
        out[0, 0], out[0, 1], out[0, 2] = 1.0, -rv[2], rv[1]
        out[1, 0], out[1, 1], out[1, 2] = rv[2], 1.0, -rv[0]
        out[2, 0], out[2, 1], out[2, 2] = -rv[1], rv[0], 1.0
        return
    x, y, z = rv[0] / angle, rv[1] / angle, rv[2] / angle
    s = np.sin(angle)
    c = 1.0 - np.cos(angle)
    # I + s K + c K^2 with K = skew(axis); K^2 = axis axis^T - |axis|^2 I written out
    out[0, 0] = 1.0 + c * (-(z * z) - y * y)
    out[1, 1] = 1.0 + c * (-(z * z) - x * x)
    out[2, 2] = 1.0 + c * (-(y * y) - x * x)
    out[0, 1] = -s * z + c * (y * x)
    out[1, 0] = s * z + c * (x * y)
    out[0, 2] = s * y + c * (z * x)
    out[2, 0] = -s * y + c * (x * z)
    out[1, 2] = -s * x + c * (z * y)
    out[2, 1] = s * x + c * (y * z)


@njit(cache=True)
def _matrix_to_rotvec_into(r: np.ndarray, out: np.ndarray) -> None:
    """out (3,) <- the rotation vector of r, angle in [0, pi].

    Below pi/2 the axis comes from the skew part (sin(angle) * axis) and asin; near pi that part
    vanishes, so the axis comes from the symmetric part k k^T = (sym(R) - cos I) / (1 - cos),
    its best-conditioned column, with the sign from the skew part (exact for the tool-down pose).
    The angle is acos of the trace, so just below pi it carries ~eps / (pi - angle) of roundoff
    (at most a few 1e-8 rad), as the numpy version it replaced did.
    """
    cos = (r[0, 0] + r[1, 1] + r[2, 2] - 1.0) / 2.0
    if cos > 1.0:
        cos = 1.0
    elif cos < -1.0:
        cos = -1.0
    angle = np.arccos(cos)
    v0 = (r[2, 1] - r[1, 2]) / 2.0
    v1 = (r[0, 2] - r[2, 0]) / 2.0
    v2 = (r[1, 0] - r[0, 1]) / 2.0
    if angle < np.pi / 2:
        s = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if s < 1e-12:
            out[0], out[1], out[2] = v0, v1, v2
            return
        f = np.arcsin(min(1.0, s)) / s
        out[0], out[1], out[2] = v0 * f, v1 * f, v2 * f
        return
    den = 1.0 - cos
    i = 0
    best = (r[0, 0] - cos) / den
    for j in range(1, 3):
        d = (r[j, j] - cos) / den
        if d > best:
            i, best = j, d
    scale = 1.0 / np.sqrt(max(best, 1e-300))
    for j in range(3):
        kk = (r[j, i] + r[i, j]) / 2.0
        if j == i:
            kk -= cos
        out[j] = kk / den * scale
    if out[0] * v0 + out[1] * v1 + out[2] * v2 < 0.0:
        angle = -angle
    for j in range(3):
        out[j] *= angle


@njit(cache=True)
def _frames_into(q: np.ndarray, frames: np.ndarray) -> None:
    """frames (7, 4, 4) <- base .. flange: frames[i + 1] = frames[i] @ the i-th DH step.

    A DH step's third row is (0, sin alpha, cos alpha, d) and its fourth (0, 0, 0, 1), so each
    product is 12 three- or four-term sums instead of a full 4x4 product."""
    for r in range(4):
        for c in range(4):
            frames[0, r, c] = 1.0 if r == c else 0.0
    for i in range(6):
        ct = np.cos(q[i])
        st = np.sin(q[i])
        ca, sa = _COS_ALPHA[i], _SIN_ALPHA[i]
        s01, s02, s03 = -st * ca, st * sa, _A[i] * ct
        s11, s12, s13 = ct * ca, -ct * sa, _A[i] * st
        s21, s22, s23 = sa, ca, _D[i]
        t = frames[i]
        n = frames[i + 1]
        for r in range(3):
            t0, t1, t2 = t[r, 0], t[r, 1], t[r, 2]
            n[r, 0] = t0 * ct + t1 * st
            n[r, 1] = t0 * s01 + t1 * s11 + t2 * s21
            n[r, 2] = t0 * s02 + t1 * s12 + t2 * s22
            n[r, 3] = t0 * s03 + t1 * s13 + t2 * s23 + t[r, 3]
        n[3, 0], n[3, 1], n[3, 2], n[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True)
def _jacobian_into(frames: np.ndarray, jac: np.ndarray) -> None:
    """jac (6, 6) <- geometric Jacobian: column i is (z_i x (p_tcp - o_i), z_i)."""
    for i in range(6):
        zx, zy, zz = frames[i, 0, 2], frames[i, 1, 2], frames[i, 2, 2]
        lx = frames[6, 0, 3] - frames[i, 0, 3]
        ly = frames[6, 1, 3] - frames[i, 1, 3]
        lz = frames[6, 2, 3] - frames[i, 2, 3]
        jac[0, i] = zy * lz - zz * ly
        jac[1, i] = zz * lx - zx * lz
        jac[2, i] = zx * ly - zy * lx
        jac[3, i] = zx
        jac[4, i] = zy
        jac[5, i] = zz


@njit(cache=True)
def _spd_solve_into(m: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """x <- m^-1 b by Cholesky for symmetric positive definite m; m's lower triangle is destroyed.

    No pivoting or check: J J^T + damping I is positive definite for any finite J, and NaN in
    m or b comes out as NaN in x (the caller's residual then says the target was not met)."""
    k = m.shape[0]
    for j in range(k):
        s = m[j, j]
        for p in range(j):
            s -= m[j, p] * m[j, p]
        inv = 1.0 / np.sqrt(s)
        m[j, j] = inv  # the factor's diagonal kept as reciprocals
        for i in range(j + 1, k):
            e = m[i, j]
            for p in range(j):
                e -= m[i, p] * m[j, p]
            m[i, j] = e * inv
    for i in range(k):  # L y = b
        e = b[i]
        for p in range(i):
            e -= m[i, p] * x[p]
        x[i] = e * m[i, i]
    for i in range(k - 1, -1, -1):  # L^T x = y
        e = x[i]
        for p in range(i + 1, k):
            e -= m[p, i] * x[p]
        x[i] = e * m[i, i]


@njit(cache=True)
def _track(q: np.ndarray, p_target: np.ndarray, r_target: np.ndarray, iterations: int,
           tolerance: float) -> float:
    """Damped least-squares Newton steps q += J^T (J J^T + damping I)^-1 err, err = (dp, drot), in
    place on q; returns the last residual |err| (inf if no iteration ran)."""
    frames = np.empty((7, 4, 4))
    jac = np.empty((6, 6))
    m = np.empty((6, 6))
    err = np.empty(6)
    x = np.empty(6)
    rel = np.empty((3, 3))
    rot = np.empty(3)
    residual = np.inf
    for _ in range(iterations):
        _frames_into(q, frames)
        tcp = frames[6]
        for i in range(3):
            err[i] = p_target[i] - tcp[i, 3]
        for i in range(3):  # rel <- r_target @ r^T
            for j in range(3):
                rel[i, j] = (r_target[i, 0] * tcp[j, 0] + r_target[i, 1] * tcp[j, 1]
                             + r_target[i, 2] * tcp[j, 2])
        _matrix_to_rotvec_into(rel, rot)
        err[3], err[4], err[5] = rot[0], rot[1], rot[2]
        acc = 0.0
        for i in range(6):
            acc += err[i] * err[i]
        residual = np.sqrt(acc)
        if residual < tolerance:
            break
        _jacobian_into(frames, jac)
        for i in range(6):  # lower triangle of J J^T + damping I is all the solve reads
            for j in range(i + 1):
                acc = 0.0
                for p in range(6):
                    acc += jac[i, p] * jac[j, p]
                m[i, j] = acc + _DAMPING if i == j else acc
        _spd_solve_into(m, err, x)
        for j in range(6):
            acc = 0.0
            for i in range(6):
                acc += jac[i, j] * x[i]
            q[j] += acc
    return residual


# -- public interface ----------------------------------------------------------------------------

def _floats(x) -> np.ndarray:
    """The kernels' one argument type: C-contiguous float64 (no copy when x already is)."""
    return np.ascontiguousarray(x, dtype=np.float64)


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotvec_to_matrix(rv) -> np.ndarray:
    """Rodrigues' formula: 3x3 rotation matrix of a rotation vector."""
    out = np.empty((3, 3))
    _rotvec_to_matrix_into(_floats(rv), out)
    return out


def matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector with angle in [0, pi]; exact near pi too (the tool-down case)."""
    out = np.empty(3)
    _matrix_to_rotvec_into(_floats(r), out)
    return out


def forward(q) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """TCP position, rotation matrix, and the 7 joint frames (base .. flange) as 4x4 transforms."""
    frames = np.empty((7, 4, 4))
    _frames_into(_floats(q), frames)
    return frames[6, :3, 3].copy(), frames[6, :3, :3].copy(), list(frames)


def jacobian(frames) -> np.ndarray:
    """Geometric Jacobian (6x6, rows vx vy vz wx wy wz) in the base frame, from forward's frames."""
    jac = np.empty((6, 6))
    _jacobian_into(_floats(np.asarray(frames)), jac)
    return jac


def track(q: np.ndarray, p_target: np.ndarray, r_target: np.ndarray, iterations: int = 3,
          tolerance: float = 1e-9) -> tuple[np.ndarray, float]:
    """Joint angles near q that put the TCP at the target (damped least squares), and the residual.

    Called every controller cycle with a target a few mm away at most, so a couple of Newton steps
    from the previous joint angles converge; the residual (m + rad) tells an unreachable target.
    """
    q = np.array(q, dtype=np.float64, order="C")  # a copy: the caller's q stays as it was
    residual = _track(q, _floats(p_target), _floats(r_target), int(iterations), float(tolerance))
    return q, residual


def _warm_up() -> None:
    """Compile (or load from numba's cache) every kernel now, at import: not in the first cycle."""
    p, r, frames = forward(HOME_Q)
    jacobian(frames)
    matrix_to_rotvec(rotvec_to_matrix(np.array([0.0, 0.0, 0.1])) @ r)
    track(np.array(HOME_Q), p, r)


_warm_up()
