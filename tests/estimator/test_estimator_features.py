"""Feature extraction on rendered frames (320x240, dark anti-aliased discs r = 5 px, noise 2 grey levels)."""
import numpy as np
import pytest
from tests.helpers.est_synth import render_discs, trajectory

from estimator.features import FeatureExtractor, to_pixels
from estimator.models import get_model
from estimator.registry import ESTIMATORS, make_estimator, run_batch

H, W = 240, 320
CENTRE = ((W - 1) / 2, (H - 1) / 2)
RNG = np.random.default_rng(11)


def frames_of(points_seq):
    """Rendered frames for a sequence of image-plane point sets (y up)."""
    return [render_discs(to_pixels(p, CENTRE), rng=RNG) for p in points_seq]


def circle(n_markers, radius, turns, n_frames, centre=(3.3, -2.7), phase=0.3):
    """Markers evenly spaced on a circle, turning counter-clockwise (y up) by `turns`."""
    ang = phase + 2 * np.pi * (turns * np.arange(n_frames)[:, None] / n_frames + np.arange(n_markers)[None, :] / n_markers)
    return np.stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)], axis=2)


@pytest.mark.parametrize("method,bound", [("roi_centroid", 0.015),  # measured RMS 0.007 px
                                          ("thesis", 0.08)])  # measured 0.042 px
def test_subpixel_accuracy(method, bound):
    truth = np.array([[[x, y]] for x, y in RNG.uniform(-100, 100, size=(100, 2)) * [1.0, 0.8]])
    truth = np.cumsum(np.r_[truth[:1], RNG.normal(0, 1.5, size=(99, 1, 2))], axis=0)  # a random walk
    fx = FeatureExtractor(method)
    got = np.array([fx.extract(img) for img in frames_of(truth)])
    err = np.sqrt(np.mean((got - truth) ** 2))
    assert err < bound, err


@pytest.mark.parametrize("method", ["roi_centroid", "thesis"])
def test_correspondence_stable_through_a_full_turn(method):
    truth = circle(3, 40.0, 1.0, 120)
    fx = FeatureExtractor(method, n_markers=3)
    got = np.array([fx.extract(img) for img in frames_of(truth)])
    # first detection: numbered by angle about the centroid, counter-clockwise from +x
    rel = truth[0] - truth[0].mean(axis=0)
    order = np.argsort(np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * np.pi))
    np.testing.assert_allclose(got, truth[:, order], atol=0.3)


def test_marker_leaving_the_frame_is_nan_and_comes_back():
    xs = np.r_[np.arange(130.0, 175.0, 3.0), np.arange(175.0, 130.0, -3.0)]  # out past x = 159.5 and back
    truth = np.stack([np.stack([xs, np.full_like(xs, 20.0)], 1), np.tile([[-50.0, -30.0]], (len(xs), 1))], axis=1)
    fx = FeatureExtractor(n_markers=2)
    got = np.array([fx.extract(img) for img in frames_of(truth)])
    edge = W - 0.5 - CENTRE[0]  # the image's right edge in image-plane x (160)
    cut = truth[:, 0, 0] + 5 > edge  # part of the disc outside the frame: its centroid would be biased
    inside = truth[:, 0, 0] + 5 <= edge - 1
    assert cut.sum() == 13 and inside.sum() == 17
    assert np.isnan(got[cut, 0]).all()
    np.testing.assert_allclose(got[inside, 0], truth[inside, 0], atol=0.05)  # incl. after coming back
    np.testing.assert_allclose(got[:, 1], truth[:, 1], atol=0.05)  # the other marker never lost


def test_image_plane_coordinates_are_y_up():
    img = render_discs(np.array([[200.0, 50.0]]), rng=RNG)  # pixel column 200, row 50: above centre
    np.testing.assert_allclose(FeatureExtractor().extract(img), [[200 - 159.5, 119.5 - 50]], atol=0.02)
    np.testing.assert_allclose(FeatureExtractor(principal_point=(100.0, 60.0)).extract(img), [[100.0, 10.0]], atol=0.02)
    np.testing.assert_allclose(to_pixels(FeatureExtractor().extract(img), CENTRE), [[200.0, 50.0]], atol=0.02)
    rgb = np.repeat(img[:, :, None], 3, axis=2)
    np.testing.assert_allclose(FeatureExtractor().extract(rgb), [[40.5, 69.5]], atol=0.02)


def test_bright_markers_with_invert():
    img = 255 - render_discs(np.array([[80.3, 170.6]]), rng=RNG)
    got = FeatureExtractor(invert=True).extract(img)
    np.testing.assert_allclose(got, [[80.3 - 159.5, 119.5 - 170.6]], atol=0.02)
    assert np.isnan(FeatureExtractor().extract(img)).all()  # dark-marker mode sees nothing there


def test_empty_frame_and_bad_input():
    fx = FeatureExtractor(n_markers=2)
    assert np.isnan(fx.extract(np.full((H, W), 215, np.uint8))).all()
    with pytest.raises(ValueError, match=r"unknown feature method 'sift' \(known: roi_centroid, thesis\)"):
        FeatureExtractor("sift")
    with pytest.raises(ValueError, match="uint8"):
        fx.extract(np.zeros((H, W), np.float32))


def test_rendered_counter_clockwise_rotation_gives_positive_omega():
    """Discs turning counter-clockwise on screen (rows down in the pixels) -> omega > 0."""
    fps, omega = 30.0, 2.0
    n = 60
    times = np.arange(n) / fps
    ang = omega * times[:, None] + np.array([0.3, 0.3 + np.pi])[None, :]
    pixels = np.stack([CENTRE[0] + 30 * np.cos(ang), CENTRE[1] - 30 * np.sin(ang)], axis=2)  # row = cy - y
    fx = FeatureExtractor(n_markers=2)
    points = [fx.extract(render_discs(p, rng=RNG)) for p in pixels]
    for name in ESTIMATORS:
        settings = {"M": 100.0} if name == "smo" else {}  # markers move at 60 px/s
        out = run_batch(make_estimator(name, "rigid", **settings), times, points)
        assert out[-1].params["omega"] == pytest.approx(omega, abs=0.05), name


def test_rendered_rigid_motion_end_to_end():
    """The thesis-simulation findings' second scenario (docs/findings.md): two r = 4 px marks at ~30 px, omega 2, b (1.5, -0.9),
    30 fps, frames rendered with noise, features by roi_centroid; RMSE of omega after 1 s.

    Measured (findings in brackets): smo M = 100 boxcar 0.0029 (0.0056), the thesis output 0.095
    (0.091), M = 40 below the marks' 60 px/s: 0.43 and flagged (0.35), fdls 0.0085 (0.0157),
    kalman q = 0.1 0.0028 (0.0077), stsmo 0.0029. Feature RMS error 0.008 px.
    """
    times = np.arange(301) / 30.0
    theta = np.array([2.0, 1.5, -0.9])
    truth = trajectory(get_model("rigid"), lambda t: theta, np.array([[30.0, 0.0], [-20.0, 22.0]]), times)
    fx = FeatureExtractor(n_markers=2)
    points = np.array([fx.extract(render_discs(to_pixels(p, CENTRE), radius=4.0, rng=RNG)) for p in truth])
    if np.linalg.norm(points[0, 0] - truth[0, 0]) > 1:
        points = points[:, ::-1]  # numbering by angle: compare like with like
    assert np.sqrt(np.mean((points - truth) ** 2)) < 0.015
    after = times >= 1.0
    for name, settings, bound, flagged in [("smo", {"M": 100.0}, 0.006, False),
                                           ("smo", {"M": 100.0, "boxcar": False}, 0.14, False),
                                           ("smo", {"M": 40.0}, None, True), ("fdls", {}, 0.014, False),
                                           ("kalman", {}, 0.005, False), ("stsmo", {}, 0.006, False)]:
        out = run_batch(make_estimator(name, "rigid", **settings), times, list(points))
        omega = np.array([e.params["omega"] for e in out])
        lost = any("sliding_lost" in e.flags for e in out[30:])
        assert lost == flagged, (name, settings)
        if bound is not None:
            assert np.sqrt(np.mean((omega[after] - 2.0) ** 2)) < bound, (name, settings)
