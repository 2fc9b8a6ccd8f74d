"""The simulated camera's scenes: default unchanged, tip apex where the pose says, exact warping."""
import numpy as np
import pytest
from tests.helpers.known_motion import CALIBRATION

from drivers.interfaces import Frame  # noqa: F401  (the camera's contract)
from drivers.sim.camera import SimCamera, SimCameraSettings
from drivers.sim.optics import NoisePool
from drivers.sim.scenes import TextureScene, TipScene, make_scene, tip_transmission
from drivers.sim.warp import warp_affine_exact
from estimator.trackers.registry import make_tracker


class _Clock:
    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t

    def sleep_until(self, t):
        self.t = max(self.t, t)


def _camera(scene):
    pose = lambda t: np.array([50e-6 + 6e-6 * t, 50e-6, 0.0, 0.0])  # noqa: E731
    return SimCamera(_Clock(), pose, CALIBRATION, (159.5, 119.5), np.zeros((1, 2)),
                     SimCameraSettings(scene=scene), seed=3)


def test_default_scene_is_the_marks():
    assert SimCameraSettings().scene == "marks"
    assert make_scene("marks", SimCameraSettings(), CALIBRATION, (0, 0), np.zeros((1, 2))) is None
    a, b = _camera("marks").grab().image, _camera("marks").grab().image
    np.testing.assert_array_equal(a, b)
    assert _camera("marks").describe()["scene"] == "marks"
    with pytest.raises(ValueError, match=r"unknown scene 'moon' \(known: marks, tip, texture\)"):
        _camera("moon")


@pytest.mark.parametrize("scene", ["tip", "texture"])
def test_scenes_render_frames_deterministically(scene):
    frames = [_camera(scene).grab() for _ in range(2)]
    assert frames[0].image.shape == (240, 320) and frames[0].image.dtype == np.uint8
    np.testing.assert_array_equal(frames[0].image, frames[1].image)


def test_tip_apex_tracked_where_the_pose_puts_it():
    s = SimCameraSettings(scene="tip")
    scene = TipScene(s, CALIBRATION, (159.5, 119.5), np.array([[4e-6, -3e-6]]), seed=0)  # (seed 1: dust on the apex)
    tr = make_tracker("tip")
    errors = []
    for x in np.linspace(45e-6, 55e-6, 6):
        pose = np.array([x, 52e-6, 0.0, 0.0])
        got = tr.extract(scene.render(pose, 0.0))[0]
        col, row = scene.truth_pixels(pose)[0]
        errors.append(got - [col - 159.5, 119.5 - row])
        assert tr.state.status == "locked" and tr.state.score > 0.9
    # the outline's apex itself, not the half-level crossing a blurred rounded end puts ~0.4 px inside
    assert np.abs(np.mean(errors, axis=0)).max() < 0.06 and np.hypot(*np.transpose(errors)).max() < 0.12


SEED = 5  # one noise draw; at apex radius 1 px about 1 draw in 8 puts the fit just over 0.1 px


@pytest.mark.parametrize("blur,radius,yaw", [(0.6, 2.5, 0.0), (2.0, 2.5, 1.0), (1.2, 1.0, 2.5), (1.2, 6.0, -0.7)])
def test_tip_apex_is_found_on_the_outline_whatever_the_blur(monkeypatch, blur, radius, yaw):
    from drivers.sim import scenes
    from estimator.trackers.apex import find_apex, half_level_apex, subpixel_apex

    import cv2

    monkeypatch.setattr(scenes, "TIP_APEX_RADIUS", radius)
    scene = TipScene(SimCameraSettings(scene="tip", blur_sigma=blur), CALIBRATION, (159.5, 119.5),
                     np.zeros((1, 2)), seed=2)
    cv2.setRNGSeed(SEED)  # the frame's noise (cv2.randn) is OpenCV's global RNG: not left to test order
    pose = np.array([50e-6, 50e-6, 0.0, yaw])
    img = scene.render(pose, 0.0)
    truth = scene.truth_pixels(pose)[0]
    apex = find_apex(img)
    half, _, _ = half_level_apex(img.astype(float), apex)
    assert np.hypot(*(half - truth)) > 0.1  # the blur pulls the half-level crossing inside
    assert np.hypot(*(np.array(subpixel_apex(img, apex)) - truth)) < 0.1


def test_the_tip_worked_out_near_it_only_is_the_tip_worked_out_everywhere():
    """Bit for bit, whatever the pose: in view, turned, half out of the image, gone from it."""
    rng = np.random.default_rng(2)
    for width, height in ((320, 240), (97, 61)):
        scene = TipScene(SimCameraSettings(width=width, height=height, scene="tip"), CALIBRATION,
                         ((width - 1) / 2, (height - 1) / 2), np.zeros((1, 2)))
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        for k in range(40):
            span = np.array([width, height]) / CALIBRATION[0, 0] * 0.7
            pose = np.array([*(50e-6 + rng.uniform(-span, span)), 0.0, rng.uniform(-np.pi, np.pi) if k % 2 else 0.0])
            centre, d = scene._outline(pose)
            everywhere = tip_transmission(xx - np.float32(centre[0]), yy - np.float32(centre[1]), d, height)
            np.testing.assert_array_equal(scene.transmission(pose), everywhere)


@pytest.mark.parametrize("scene", ["marks", "tip"])
def test_a_real_time_camera_takes_its_noise_from_a_pool_of_the_same_statistics(scene):
    """Same pose, two frames: the difference is noise of the camera's sigma either way (tip: plus
    shot noise), fresh per frame, whether seeded (virtual clock) or from the pool (real time)."""

    class RealTime(_Clock):
        is_virtual = False

    spreads = {}
    for clock in (_Clock(), RealTime()):
        camera = SimCamera(clock, lambda t: np.array([50e-6, 50e-6, 0.0, 0.0]), CALIBRATION, (159.5, 119.5),
                           np.zeros((1, 2)), SimCameraSettings(scene=scene, noise_sigma=3.0), seed=3)
        a, b = (camera.grab().image.astype(float) for _ in range(2))
        pooled = isinstance(clock, RealTime)
        spreads[pooled] = np.std((a - b)[:60, 200:]) / np.sqrt(2)  # a bright corner, away from the marks
        assert (camera._noise is not None) == pooled
    assert spreads[True] == pytest.approx(spreads[False], rel=0.05) and 2.8 < spreads[False] < 5.0
    window = NoisePool(320, 240).window()
    assert window.shape == (240, 320) and not window.flags.writeable
    assert abs(window.mean()) < 0.01 and window.std() == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("size,blur,noise,seed,pose", [
    ((320, 240), 1.2, 4.0, 1977, (7.9784628390701e-05, 7.895837474053453e-05, 0.0, -0.266510844657334)),
    ((640, 480), 0.8, 1.0, 2226, (1.8076628414909127e-05, 2.389853591909771e-05, 0.0, -0.14514696681871825)),
])
def test_tip_lock_ignores_a_dust_speck_just_ahead_of_the_apex(size, blur, noise, seed, pose):
    # scenes in which the pixel-level search used to take a speck 5-10 px ahead of the apex for
    # its end (the lock 8.2 and 11.8 px off)
    import cv2

    w, h = size
    scene = TipScene(SimCameraSettings(width=w, height=h, scene="tip", blur_sigma=blur, noise_sigma=noise),
                     CALIBRATION, ((w - 1) / 2, (h - 1) / 2), np.zeros((1, 2)), seed)
    cv2.setRNGSeed(seed + 3)
    pose = np.array(pose)
    got = make_tracker("tip").extract(scene.render(pose, 0.0))[0]
    col, row = scene.truth_pixels(pose)[0]
    assert np.hypot(*(got - [col - (w - 1) / 2, (h - 1) / 2 - row])) < 0.15


def test_tip_lock_with_dust_on_the_apex_stays_near_it():
    # a faint speck over the apex: the model fit, robust only after a least-squares start, went
    # 1.57 px into it; with outliers down-weighted from the start it stays within about half a pixel
    import cv2

    scene = TipScene(SimCameraSettings(scene="tip", blur_sigma=0.8, noise_sigma=1.0), CALIBRATION, (159.5, 119.5),
                     np.zeros((1, 2)), 665)
    cv2.setRNGSeed(668)
    pose = np.array([9.540794319426899e-05, 6.262362281995518e-05, 0.0, -2.2259716190281496])
    got = make_tracker("tip").extract(scene.render(pose, 12.123))[0]
    col, row = scene.truth_pixels(pose)[0]
    assert np.hypot(*(got - [col - 159.5, 119.5 - row])) < 0.8


def test_exact_warp_moves_by_fractions_of_a_pixel():
    rng = np.random.default_rng(0)
    src = rng.uniform(0, 255, (40, 50)).astype(np.float32)
    shifted = warp_affine_exact(src, np.array([[1.0, 0, 3.0], [0, 1.0, 2.0]]), (50, 40))
    np.testing.assert_allclose(shifted[2:, 3:], src[:-2, :-3], atol=1e-4)  # whole pixels: exact copy
    ramp = np.tile(np.arange(60, dtype=np.float32), (30, 1))
    out = warp_affine_exact(ramp, np.array([[1.0, 0, 0.013], [0, 1.0, 0.0]]), (60, 30))
    np.testing.assert_allclose(out[:, 1:-1], ramp[:, 1:-1] - 0.013, atol=1e-4)  # no 1/32 px grid


def test_texture_scene_follows_the_pose():
    s = SimCameraSettings(scene="texture")
    scene = TextureScene(s, CALIBRATION, (159.5, 119.5), np.zeros((1, 2)))
    pose = np.array([50e-6, 50e-6, 0.0, 0.1])
    a = scene.sample_to_pixels(pose)
    assert np.isclose(np.sqrt(abs(np.linalg.det(a[:, :2]))), 1.25)  # TEXTURE_ZOOM camera px per sample px
    np.testing.assert_allclose(scene.truth_pixels(pose), [[159.5, 119.5]])
