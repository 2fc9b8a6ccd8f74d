"""estimator.photometric on a real image (scikit-image's camera) moved by known warps with the
simulated camera's noise: the right motion explains the frames, no motion and a 20 % short one
do not, ECC says how far off the short one is, and a static layer is named with the points on it."""
import cv2
import numpy as np
import pytest
import skimage.data

from drivers.sim.warp import warp_affine_exact
from estimator import photometric
from estimator.models import get_model

SIZE = (160, 120)


def _scene(shift: tuple[float, float], static: np.ndarray | None = None, seed: int = 0) -> np.ndarray:
    """The camera image, blurred as a microscope would see it, shifted by `shift` px, with noise;
    `static` (float transmission) multiplied in image coordinates (dirt that does not move)."""
    src = cv2.GaussianBlur(skimage.data.camera().astype(np.float32), (0, 0), 2.0)
    m = np.array([[0.5, 0.0, shift[0] - 80.0], [0.0, 0.5, shift[1] - 60.0]])
    img = warp_affine_exact(src, m, SIZE)
    if static is not None:
        img = img * static
    return img + np.random.default_rng(seed).normal(0.0, 2.0, img.shape).astype(np.float32)


def _shift(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])


def test_the_right_motion_explains_the_frames_and_a_short_one_is_measured():
    refs = [_scene((0.0, 0.0), seed=i) for i in range(4)]
    frames = [_scene((3.0, -2.0), seed=10 + i) for i in range(4)]
    right = photometric.explained(refs, frames, {"estimate": [_shift(3.0, -2.0)] * 4}, "translation")
    assert right.changed_pct > 30
    assert right.explained_pct["estimate"] > 90 and right.explained_pct["none"] < 10
    assert right.disagreement_pct < 1.0 and right.shift_px == pytest.approx(np.hypot(3, 2), abs=0.05)
    short = photometric.explained(refs, frames, {"estimate": [_shift(2.4, -1.6)] * 4}, "translation")
    assert short.residual["estimate"] > 2 * short.residual["aligned"]
    assert short.disagreement_pct == pytest.approx(20.0, abs=2.0)  # the estimate is 20 % short


def test_a_static_layer_is_named_and_the_points_on_it_counted():
    dirt = np.ones(SIZE[::-1], np.float32)
    dirt[:40, 100:] = 0.35 + 0.5 * (np.indices((40, 60)).sum(axis=0) % 7 < 3)  # a textured patch, 20 % of the field
    refs = [_scene((0.0, 0.0), dirt, seed=i) for i in range(4)]
    frames = [_scene((3.0, -2.0), dirt, seed=10 + i) for i in range(4)]
    ex = photometric.explained(refs, frames, {"estimate": [_shift(3.0, -2.0)] * 4}, "translation")
    assert 10 < ex.static_pct < 40
    assert ex.share_on_static(np.array([[130.0, 20.0], [110.0, 10.0]])) == 100.0  # on the dirt
    assert ex.share_on_static(np.array([[40.0, 80.0], [80.0, 60.0]])) == 0.0  # on the sample


def test_predicted_points_and_warp_kinds():
    rotation = get_model("rotation")
    t = np.arange(31) / 30.0
    theta = np.full((31, 1), np.pi / 2)  # a quarter turn a second: a quarter turn in 1 s
    p = photometric.predict(rotation, t, theta, np.array([[10.0, 0.0]]), 0, 30)
    assert p[0] == pytest.approx([0.0, 10.0], abs=1e-6)
    assert photometric.warp_kind("rotation", 1) == "translation"  # one point on a circle moves the view along it
    assert photometric.warp_kind("rigid", 40) == "euclidean" and photometric.warp_kind("affine", 40) == "affine"
    w = photometric.points_warp("translation", np.array([[1.0, 2.0], [np.nan, 0.0]]), np.array([[2.0, 4.0], [0.0, 0.0]]))
    assert w[:2, 2] == pytest.approx([1.0, 2.0])


def test_an_estimate_of_the_velocity_at_each_frame_is_integrated_without_lag():
    """A circle at pi rad/s sampled exactly at its frames (as a zero-lag estimate is) carries a point
    where the circle takes it over a pair's 15 frames; a frame's velocity held over the interval
    after it puts the motion half a frame late, 5 % of the shift off at 30 frames/s."""
    translation = get_model("translation")
    t = np.arange(16) / 30.0
    w, r = np.pi, 30.0
    theta = np.c_[-r * w * np.sin(w * t), r * w * np.cos(w * t)]
    p = photometric.predict(translation, t, theta, np.array([[0.0, 0.0]]), 0, 15)[0]
    truth = r * np.array([np.cos(w * t[-1]) - 1.0, np.sin(w * t[-1])])
    assert np.linalg.norm(p - truth) < 0.005 * np.linalg.norm(truth)
