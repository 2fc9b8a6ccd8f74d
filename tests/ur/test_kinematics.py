"""The simulated arm's kinematics: the Jacobian is the derivative of forward kinematics, and the
per-cycle IK lands on the target, so the vectorised forms the simulator runs each 2 ms are right."""
from __future__ import annotations

import numpy as np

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
