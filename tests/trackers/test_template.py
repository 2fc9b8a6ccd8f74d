"""The tip tracker's sub-pixel template fit: known shifts recovered, with gain and an illumination
gradient, inside the frame and with the patch over its edge; robust to a speck that does not move."""
import numpy as np
import pytest

from drivers.sim.warp import warp_affine_exact
from estimator.trackers.template import Template, tukey_weights


def _blob(shift=(0.0, 0.0), gain=1.0, ramp=0.0, size=(60, 80)):
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    base = 200.0 - 150.0 * np.exp(-((xx - 40.0) ** 2 + (yy - 30.0) ** 2) / (2 * 5.0 ** 2))
    moved = warp_affine_exact(base.astype(np.float32), np.array([[1.0, 0, shift[0]], [0, 1.0, shift[1]]]), (w, h))
    return np.clip(gain * moved * (1.0 + ramp * (xx - 40.0) / 40.0), 0, 255).astype(np.float32)


@pytest.mark.parametrize("shift", [(0.37, -0.21), (-0.45, 0.48), (0.05, 0.0)])
def test_refine_recovers_a_subpixel_shift_under_gain_and_gradient(shift):
    tmpl = Template(_blob().round().astype(np.uint8), 40.0, 30.0, 12)
    frame = _blob(shift, gain=0.9, ramp=0.05).round().astype(np.uint8)
    for robust in (False, True):
        c, r, gain = tmpl.refine(frame, 40.0, 30.0, robust=robust)
        assert abs(c - 40.0 - shift[0]) < 0.02 and abs(r - 30.0 - shift[1]) < 0.02 and 0.8 < gain < 1.0


def test_refine_with_the_patch_over_the_frame_edge():
    # the blob's centre 9 px from the left edge: a 12 px patch sticks out, sampled with the edge
    # pixels replicated (as cv2.getRectSubPix cut the template)
    crop = lambda img: np.ascontiguousarray(img[:, 31:])  # noqa: E731
    tmpl = Template(crop(_blob().round().astype(np.uint8)), 9.0, 30.0, 12)
    frame = crop(_blob((0.3, 0.2)).round().astype(np.uint8))
    for robust in (False, True):
        c, r, _ = tmpl.refine(frame, 9.0, 30.0, robust=robust)
        assert abs(c - 9.3) < 0.05 and abs(r - 30.2) < 0.05


def test_robust_refine_ignores_a_static_speck():
    tmpl = Template(_blob().round().astype(np.uint8), 40.0, 30.0, 12)
    frame = _blob((0.4, -0.3))
    frame[22:27, 46:51] *= 0.4  # dust that stayed put while the object moved
    frame = frame.round().astype(np.uint8)
    plain = tmpl.refine(frame, 40.0, 30.0)
    robust = tmpl.refine(frame, 40.0, 30.0, robust=True)
    err = lambda p: np.hypot(p[0] - 40.4, p[1] - 29.7)  # noqa: E731
    assert err(robust) < 0.03 < err(plain)


def test_tukey_weights_zero_the_outliers_only():
    resid = np.r_[np.random.default_rng(0).normal(0, 1.0, 300), 30.0, -40.0]
    w = tukey_weights(resid)
    assert w.shape == resid.shape and w[-2:].tolist() == [0.0, 0.0] and np.mean(w[:-2] > 0.5) > 0.95
