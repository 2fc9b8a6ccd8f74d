"""The simulated arm's kinematics: the Jacobian is the derivative of forward kinematics, the
per-cycle IK lands on the target, and the compiled kernels the simulator runs each 2 ms agree with
the plain numpy implementation they replaced (kept here as the reference)."""
from __future__ import annotations

import numpy as np
import pytest

from simulators.ur_sim import kinematics as kin


def _numeric_jacobian(q: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """Central differences of position and of the rotation (as a rotation vector) per joint."""
    jac = np.empty((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        p_plus, r_plus, _ = kin.forward(q + dq)
        p_minus, r_minus, _ = kin.forward(q - dq)
        jac[:3, i] = (p_plus - p_minus) / (2 * h)
        jac[3:, i] = kin.matrix_to_rotvec(r_plus @ r_minus.T) / (2 * h)
    return jac


def test_jacobian_is_the_derivative_of_forward_kinematics_over_random_poses():
    rng = np.random.default_rng(7)
    for q in rng.uniform(-np.pi, np.pi, size=(20, 6)):
        analytic = kin.jacobian(kin.forward(q)[2])
        np.testing.assert_allclose(analytic, _numeric_jacobian(q), atol=1e-6)


def test_forward_kinematics_at_home_puts_the_tool_down_at_the_documented_point():
    p, r, frames = kin.forward(kin.HOME_Q)
    np.testing.assert_allclose(p, [0.4919, 0.1333, 0.4880], atol=1e-3)
    np.testing.assert_allclose(r[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
    assert len(frames) == 7 and np.allclose(frames[-1][:3, 3], p)


def test_track_reaches_a_target_one_cycle_of_motion_away():
    q0 = np.array(kin.HOME_Q) + 0.1
    p, r, _ = kin.forward(q0)
    p_target = p + [2e-5, -1e-5, 4e-6]
    r_target = kin.rotvec_to_matrix([0.0, 0.0, 4e-5]) @ r
    q, residual = kin.track(q0, p_target, r_target)
    p_reached, r_reached, _ = kin.forward(q)
    assert residual < 1e-9
    np.testing.assert_allclose(p_reached, p_target, atol=1e-9)
    assert np.linalg.norm(kin.matrix_to_rotvec(r_target @ r_reached.T)) < 1e-9


# -- the compiled kernels against the numpy implementation they replaced ---------------------------
# The reference below is that implementation, kept verbatim in spirit: full 4x4 DH products,
# np.linalg.solve, numpy's norm. The compiled code must agree to ~1e-12 everywhere the simulator
# goes, including the branch points of matrix_to_rotvec (angle near 0, pi/2 and pi).

TIGHT = 1e-12


def _ref_skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _ref_rotvec_to_matrix(rv):
    rv = np.asarray(rv, dtype=float)
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.eye(3) + _ref_skew(rv)
    k = _ref_skew(rv / angle)
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _ref_matrix_to_rotvec(r):
    cos = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    angle = np.arccos(cos)
    vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    if angle < np.pi / 2:
        s = float(np.linalg.norm(vee))
        if s < 1e-12:
            return vee
        return vee * (np.arcsin(min(1.0, s)) / s)
    kk = ((r + r.T) / 2.0 - cos * np.eye(3)) / (1.0 - cos)
    i = int(np.argmax(np.diag(kk)))
    axis = kk[:, i] / np.sqrt(max(kk[i, i], 1e-300))
    if float(axis @ vee) < 0:
        axis = -axis
    return axis * angle


def _ref_forward(q):
    frames = [np.eye(4)]
    for theta, d, a, alpha in zip(q, kin.D, kin.A, kin.ALPHA):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        step = np.array([[ct, -st * ca, st * sa, a * ct],
                         [st, ct * ca, -ct * sa, a * st],
                         [0.0, sa, ca, d],
                         [0.0, 0.0, 0.0, 1.0]])
        frames.append(frames[-1] @ step)
    return frames[-1][:3, 3].copy(), frames[-1][:3, :3].copy(), frames


def _ref_jacobian(frames):
    jac = np.empty((6, 6))
    for i in range(6):
        z = frames[i][:3, 2]
        jac[:3, i] = np.cross(z, frames[-1][:3, 3] - frames[i][:3, 3])
        jac[3:, i] = z
    return jac


def _ref_track(q, p_target, r_target, iterations=3, tolerance=1e-9):
    q = np.array(q, dtype=float)
    residual = np.inf
    for _ in range(iterations):
        p, r, frames = _ref_forward(q)
        err = np.concatenate([p_target - p, _ref_matrix_to_rotvec(r_target @ r.T)])
        residual = float(np.linalg.norm(err))
        if residual < tolerance:
            break
        jac = _ref_jacobian(frames)
        q += jac.T @ np.linalg.solve(jac @ jac.T + 1e-6 * np.eye(6), err)
    return q, residual


def _rotation(axis, angle):
    axis = np.asarray(axis, dtype=float)
    return _ref_rotvec_to_matrix(axis / np.linalg.norm(axis) * angle)


def test_forward_and_jacobian_match_the_numpy_reference():
    rng = np.random.default_rng(11)
    for q in [*rng.uniform(-2 * np.pi, 2 * np.pi, size=(200, 6)), np.array(kin.HOME_Q), np.zeros(6)]:
        p, r, frames = kin.forward(q)
        p_ref, r_ref, frames_ref = _ref_forward(q)
        np.testing.assert_allclose(p, p_ref, rtol=0, atol=TIGHT)
        np.testing.assert_allclose(r, r_ref, rtol=0, atol=TIGHT)
        assert isinstance(frames, list) and len(frames) == 7
        np.testing.assert_allclose(np.array(frames), np.array(frames_ref), rtol=0, atol=TIGHT)
        np.testing.assert_allclose(kin.jacobian(frames), _ref_jacobian(frames_ref), rtol=0, atol=TIGHT)
    assert kin.forward(list(kin.HOME_Q))[0] == pytest.approx(kin.forward(kin.HOME_Q)[0], abs=0)


def test_rotvec_to_matrix_matches_the_numpy_reference_from_zero_to_pi():
    rng = np.random.default_rng(12)
    axes = rng.normal(size=(60, 3))
    angles = [0.0, 1e-15, 1e-13, 1e-12, 2e-12, 1e-9, 1e-4, 0.3, np.pi / 2, 2.0, np.pi - 1e-9, np.pi]
    cases = [axis / np.linalg.norm(axis) * angle for axis in axes for angle in angles]
    cases += [rng.uniform(-np.pi, np.pi, 3) for _ in range(200)] + [[0.0, 0.0, -0.1], (0, 0, 0)]
    for rv in cases:
        np.testing.assert_allclose(kin.rotvec_to_matrix(rv), _ref_rotvec_to_matrix(rv), rtol=0, atol=TIGHT)


def test_matrix_to_rotvec_matches_the_numpy_reference_near_zero_half_turn_and_pi():
    rng = np.random.default_rng(13)
    tool_down = kin.forward(kin.HOME_Q)[1]
    matrices = [np.eye(3), tool_down, tool_down.T, np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for axis in rng.normal(size=(60, 3)):
        for angle in [1e-15, 1e-13, 1e-12, 1e-9, 1e-6, 0.4, np.pi / 2 - 1e-12, np.pi / 2 + 1e-12, 2.5,
                      np.pi - 1e-6, np.pi - 1e-9, np.pi - 1e-12]:
            matrices.append(_rotation(axis, angle))
    for q in rng.uniform(-np.pi, np.pi, size=(100, 6)):  # tool-down neighbourhood: home turned a little
        matrices.append(kin.forward(np.array(kin.HOME_Q) + q * 1e-3)[1])
        matrices.append(kin.forward(q)[1])
    for r in matrices:
        rv, rv_ref = kin.matrix_to_rotvec(r), _ref_matrix_to_rotvec(r)
        np.testing.assert_allclose(rv, rv_ref, rtol=0, atol=TIGHT)
        # the round trip is as good as the reference's: within 1e-9 except just below pi, where
        # acos(cos) near -1 loses up to ~4e-8 rad of the angle in both
        round_trip = np.abs(kin.rotvec_to_matrix(rv) - r).max()
        assert round_trip <= np.abs(_ref_rotvec_to_matrix(rv_ref) - r).max() + TIGHT
    # non-contiguous input (a transpose) gives the same as its contiguous copy
    r = kin.forward(rng.uniform(-np.pi, np.pi, 6))[1]
    assert np.array_equal(kin.matrix_to_rotvec(r.T), kin.matrix_to_rotvec(np.ascontiguousarray(r.T)))


def test_tool_down_home_is_a_half_turn_whose_rotation_vector_is_exact():
    rv = kin.matrix_to_rotvec(kin.forward(kin.HOME_Q)[1])
    assert np.linalg.norm(rv) == pytest.approx(np.pi, abs=1e-12)
    np.testing.assert_allclose(kin.rotvec_to_matrix(rv), kin.forward(kin.HOME_Q)[1], rtol=0, atol=1e-12)


def test_track_matches_the_numpy_reference_near_and_far_targets():
    """1e-12 on what the simulator asks (a target <= 1 mm / 1 mrad away, joints away from a
    singularity); 1e-8 where the damped steps are large and near-singular (a target 3 steps cannot
    reach), since there both solves' roundoff is amplified, and neither answer is the better one."""
    rng = np.random.default_rng(14)
    strict = 0
    for q in rng.uniform(-np.pi, np.pi, size=(100, 6)):
        p, r, frames = kin.forward(q)
        smallest = np.linalg.svd(_ref_jacobian(frames), compute_uv=False)[-1]
        for step in (1e-5, 1e-3, 2e-2):  # one cycle of motion, a fast one, and beyond what 3 steps reach
            p_target = p + rng.normal(size=3) * step
            r_target = _ref_rotvec_to_matrix(rng.normal(size=3) * step) @ r
            q_new, residual = kin.track(q, p_target, r_target)
            q_ref, residual_ref = _ref_track(q, p_target, r_target)
            assert isinstance(residual, float)
            assert residual == pytest.approx(residual_ref, rel=1e-8, abs=TIGHT)
            if step <= 1e-3 and smallest > 1e-2:
                strict += 1
                np.testing.assert_allclose(q_new, q_ref, rtol=0, atol=TIGHT)
            else:
                np.testing.assert_allclose(q_new, q_ref, rtol=0, atol=1e-8)
    assert strict > 150

    q = np.array(kin.HOME_Q)
    p, r, _ = kin.forward(q)
    q_new, residual = kin.track(q, p, r)  # already there: no step, q returned as a copy
    assert residual < 1e-9 and np.array_equal(q_new, q) and q_new is not q
    assert kin.track(q, p, r, iterations=0)[1] == np.inf


def test_track_of_a_non_finite_target_says_so_in_its_residual():
    q = np.array(kin.HOME_Q)
    p, r, _ = kin.forward(q)
    _, residual = kin.track(q, p + [np.nan, 0.0, 0.0], r)
    _, residual_ref = _ref_track(q, p + [np.nan, 0.0, 0.0], r)
    assert np.isnan(residual) and np.isnan(residual_ref)
