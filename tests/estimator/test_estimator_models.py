"""Motion models: the sign convention, regressor layout, conditioning (thesis 4.22-4.24), user models."""
import numpy as np
import pytest

from estimator.models import MODELS, get_model, solve, solve_regressor, user_model

RNG = np.random.default_rng(3)


def test_sign_convention_ccw_is_positive_omega():
    """Image plane y up: omega > 0 turns (1, 0) towards +y and (0, 1) towards -x (eq. 4.11)."""
    pts = np.array([[1.0, 0.0], [0.0, 1.0]])
    expected = np.array([[0.0, 1.0], [-1.0, 0.0]])
    np.testing.assert_array_equal(get_model("rigid").velocities(pts, [1.0, 0.0, 0.0]), expected)
    np.testing.assert_array_equal(get_model("rotation").velocities(pts, [1.0]), expected)
    np.testing.assert_array_equal(get_model("affine").velocities(pts, [0, -1, 1, 0, 0, 0]), expected)


def test_regressor_rows_x1_y1_x2_y2():
    phi = get_model("rigid").regressor(np.array([[1.0, 2.0], [3.0, 4.0]]))
    np.testing.assert_array_equal(phi, [[-2, 1, 0], [1, 0, 1], [-4, 1, 0], [3, 0, 1]])
    phi = get_model("affine").regressor(np.array([[1.0, 2.0]]))
    np.testing.assert_array_equal(phi, [[1, 2, 0, 0, 1, 0], [0, 0, 1, 2, 0, 1]])
    assert get_model("translation").regressor(RNG.normal(size=(3, 2))).tolist() == [[1, 0], [0, 1]] * 3


def test_params_and_min_points():
    assert {m.name: (m.params, m.min_points) for m in MODELS.values()} == {
        "translation": (("b1", "b2"), 1), "rotation": (("omega",), 1),
        "rigid": (("omega", "b1", "b2"), 2), "affine": (("a1", "a2", "a3", "a4", "b1", "b2"), 3)}


def test_unknown_model_message():
    with pytest.raises(ValueError, match=r"^unknown model 'xyz' \(known: translation, rotation, rigid, affine\)$"):
        get_model("xyz")


def test_rigid_gram_determinant_is_thesis_4_24():
    for _ in range(20):
        p = RNG.normal(scale=50, size=(2, 2))
        phi = get_model("rigid").regressor(p)
        want = 2 * ((p[0, 0] - p[1, 0]) ** 2 + (p[0, 1] - p[1, 1]) ** 2)
        assert np.linalg.det(phi.T @ phi) == pytest.approx(want, rel=1e-9)


def test_solve_recovers_parameters():
    for name in MODELS:
        model = get_model(name)
        theta = RNG.normal(size=len(model.params))
        pts = RNG.normal(scale=20, size=(4, 2))
        got, cond, ok = solve(model, pts, model.velocities(pts, theta))
        assert ok and cond < 100
        np.testing.assert_allclose(got, theta, rtol=1e-9, atol=1e-12)


def test_square_three_state_system_singular_when_x1_equals_x2():
    """Thesis eq. 4.22/4.23: rows x1, y1, y2 of the rigid regressor; det = x2 - x1."""
    rigid = get_model("rigid")
    good = np.array([[3.0, 1.0], [-4.0, 6.0]])
    phi3 = rigid.regressor(good)[[0, 1, 3]]
    assert np.linalg.det(phi3) == pytest.approx(good[1, 0] - good[0, 0])
    assert solve_regressor(phi3, np.ones(3))[2]
    bad = np.array([[3.0, 1.0], [3.0, 6.0]])
    fallback = np.array([0.5, 1.0, -1.0])
    theta, cond, ok = solve_regressor(rigid.regressor(bad)[[0, 1, 3]], np.ones(3), fallback=fallback)
    assert not ok and cond > 1e6
    np.testing.assert_array_equal(theta, fallback)
    # The same two points with all four states (pseudo-inverse, eq. 4.24) are fine.
    assert solve(rigid, bad, np.ones((2, 2)))[2]


@pytest.mark.parametrize("model,points", [
    ("rigid", [[5.0, 2.0], [5.0, 2.0]]),  # coincident points, 4-state system
    ("rigid", [[5.0, 2.0]]),  # one point: 2 equations, 3 unknowns
    ("affine", [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]),  # collinear
    ("rotation", [[0.0, 0.0]]),  # the centre does not move
])
def test_singular_configurations_are_flagged_and_finite(model, points):
    theta, cond, ok = solve(get_model(model), np.array(points), np.ones((len(points), 2)))
    assert not ok and cond > 1e6
    assert np.all(np.isfinite(theta))


def test_nearly_coincident_points_exceed_cond_max():
    rigid, pts = get_model("rigid"), np.array([[100.0, 0.0], [100.0, 1e-3]])
    assert solve(rigid, pts, np.zeros((2, 2)))[2] is False
    assert solve(rigid, pts, np.zeros((2, 2)), cond_max=1e7)[2] is True


def test_user_model_similarity_and_quadratic():
    sim = user_model("similarity", ("s", "omega", "b1", "b2"),
                     lambda p: np.stack([np.stack([p[:, 0], -p[:, 1], np.ones(len(p)), np.zeros(len(p))], 1),
                                         np.stack([p[:, 1], p[:, 0], np.zeros(len(p)), np.ones(len(p))], 1)],
                                        1).reshape(-1, 4))
    assert sim.min_points == 2
    pts, theta = RNG.normal(scale=10, size=(3, 2)), np.array([0.1, 2.0, 0.5, -0.3])
    v = sim.velocities(pts, theta)
    np.testing.assert_allclose(v[:, 0], 0.1 * pts[:, 0] - 2.0 * pts[:, 1] + 0.5)
    np.testing.assert_allclose(solve(sim, pts, v)[0], theta)

    def planar(p):  # 8-parameter planar-perspective flow: quadratic terms
        x, y, one, zero = p[:, 0], p[:, 1], np.ones(len(p)), np.zeros(len(p))
        rx = np.stack([one, x, y, zero, zero, zero, x * x, x * y], 1)
        ry = np.stack([zero, zero, zero, one, x, y, x * y, y * y], 1)
        return np.stack([rx, ry], 1).reshape(-1, 8)

    model = user_model("planar", [f"p{i}" for i in range(8)], planar)
    pts = RNG.normal(scale=10, size=(6, 2))
    np.testing.assert_allclose(model.regressor(pts), planar(pts), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("fn,match", [
    (lambda p: np.stack([np.sin(p[:, 0]), np.cos(p[:, 1])], 1).reshape(-1, 1), "polynomial"),
    (lambda p: np.ones((len(p), 1)), "shape"),
    # point-dependent rows (the x row of point 2 dropped, as in eq. 4.22) are not a velocity field
    (lambda p: np.where((np.arange(2 * len(p)) == 2)[:, None], 0.0, np.ones((2 * len(p), 1))), "polynomial"),
])
def test_user_model_refuses_non_fields(fn, match):
    with pytest.raises(ValueError, match=match):
        user_model("bad", ("k",), fn)
