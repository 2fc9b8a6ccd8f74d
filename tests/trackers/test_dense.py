"""The dense tracker on frames of exactly known motion: real public-domain images (scikit-image's
sample data, the rig's gravel sample) under sub-pixel translation, rotation and affine motion,
with noise, flicker (a gain and offset per frame), defocus blur, static dirt on the optics, low
light, sparse fluorescent beads and a 60 px jump; its virtual points must follow the truth within
a small fraction of a pixel and at least as well as OpenCV's findTransformECC on the same frames
(or within 1.5x of it). A blank field and a grating moving along its stripes must be lost, saying
why."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from tests.helpers.known_motion import Look, generator, pixel_to_plane, texture_frames
from scipy.linalg import expm

from estimator.trackers.registry import make_tracker
from simulators.foreign import motions as mo
from simulators.foreign.cases import Case, _photo
from simulators.foreign.conditions import Conditions, render

W, H = 320, 240
N = 30  # frames
TT = np.arange(N) / 30.0  # s
ECC_MOTION = {"translation": cv2.MOTION_TRANSLATION, "rigid": cv2.MOTION_EUCLIDEAN, "affine": cv2.MOTION_AFFINE}
# image-plane velocity per frame (px, rad; y up, about the principal point): sub-pixel steps
STEPS = {"translation": {"b1": 0.37, "b2": -0.23},
         "rigid": {"omega": 0.0021, "b1": 0.29, "b2": 0.17},
         "affine": {"a1": 0.0011, "a2": -0.0017, "a3": 0.0019, "a4": -0.0008, "b1": 0.31, "b2": -0.19}}


def plane_warps(model: str, n: int = N, jump: tuple[int, float, float] | None = None) -> list[np.ndarray]:
    """3x3 image-plane warps from frame 0 to each frame: STEPS[model] per frame; jump: (frame,
    dx, dy) px added to the translation from that frame on."""
    g = generator(STEPS[model])
    out = []
    for i in range(n):
        a = expm(g * i)
        if jump is not None and i >= jump[0]:
            a = np.array([[1.0, 0.0, jump[1]], [0.0, 1.0, jump[2]], [0.0, 0.0, 1.0]]) @ a
        out.append(a)
    return out


def flicker(frames: list[np.ndarray], seed: int = 3) -> list[np.ndarray]:
    """A random gain (0.7..1.3) and offset (-25..25 grey levels) per frame: lamp flicker, exposure steps."""
    rng = np.random.default_rng(seed)
    return [np.clip(f * rng.uniform(0.7, 1.3) + rng.uniform(-25, 25), 0, 255).astype(np.uint8) for f in frames]


def dirt(frames: list[np.ndarray], seed: int = 4) -> list[np.ndarray]:
    """Static dark specks over about 15 % of the field and a few saturated specular spots, fixed in the image."""
    rng = np.random.default_rng(seed)
    h, w = frames[0].shape
    mask = np.ones((h, w), np.float32)
    spots = np.zeros((h, w), np.uint8)
    while (mask < 1).mean() < 0.15:
        cv2.circle(mask, (int(rng.integers(w)), int(rng.integers(h))), int(rng.integers(4, 14)),
                   float(rng.uniform(0.1, 0.4)), -1)
    for _ in range(6):
        cv2.circle(spots, (int(rng.integers(w)), int(rng.integers(h))), int(rng.integers(2, 5)), 255, -1)
    mask = cv2.GaussianBlur(mask, (0, 0), 1.5)
    return [np.maximum(f * mask, spots).astype(np.uint8) for f in frames]


def low_light(frames: list[np.ndarray], seed: int = 5) -> list[np.ndarray]:
    """A tenth of the light: shot noise on few photons and a read noise floor."""
    rng = np.random.default_rng(seed)
    return [np.clip(rng.poisson(f * 0.1 * 2.0) / 2.0 + rng.normal(2.0, 1.0, f.shape), 0, 255).astype(np.uint8)
            for f in frames]


def bead_frames(plane: list[np.ndarray], n_beads: int = 45, seed: int = 6) -> list[np.ndarray]:
    """Sparse bright fluorescent beads (Gaussian spots, sigma 1.3 px) on a dark field with noise."""
    rng = np.random.default_rng(seed)
    beads = rng.uniform([-0.7 * W, -0.7 * H], [0.7 * W, 0.7 * H], (n_beads, 2))
    amp = rng.uniform(60, 200, n_beads)
    f_inv = np.linalg.inv(pixel_to_plane(W, H))
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    out = []
    for a in plane:
        p = np.c_[beads, np.ones(n_beads)] @ a.T
        px = np.c_[p[:, :2], np.ones(n_beads)] @ f_inv.T
        img = np.full((H, W), 12.0, np.float32)
        for (c, r), k in zip(px[:, :2], amp):
            if -10 < c < W + 10 and -10 < r < H + 10:
                r0, r1, c0, c1 = max(int(r) - 6, 0), min(int(r) + 7, H), max(int(c) - 6, 0), min(int(c) + 7, W)
                img[r0:r1, c0:c1] += k * np.exp(-((xx[r0:r1, c0:c1] - c) ** 2 + (yy[r0:r1, c0:c1] - r) ** 2)
                                                / (2 * 1.3 ** 2))
        out.append(np.clip(rng.poisson(img) + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8))
    return out


def truth(tracker, plane: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """Where the tracker's virtual points are in each frame (image plane)."""
    p0 = np.c_[tracker.virtual_points(shape), np.ones(tracker.n_points)]
    return np.array([(p0 @ a.T)[:, :2] for a in plane])


def dense_track(frames: list[np.ndarray], model: str, **settings):
    tr = make_tracker("dense", model=model, **settings)
    pts, states = [], []
    for f in frames:
        pts.append(tr.extract(f))
        states.append(tr.state)
    return tr, np.array(pts), states


def ecc_track(frames: list[np.ndarray], model: str, ref_px: np.ndarray) -> np.ndarray:
    """The virtual points (pixels of frame 0) carried by cv2.findTransformECC from frame 0 to each
    frame, each started from the previous frame's warp; image-plane output."""
    h, w = frames[0].shape
    warp = np.eye(2, 3, dtype=np.float32)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-6)
    out = []
    for f in frames:
        try:
            _, warp = cv2.findTransformECC(frames[0], f, warp, ECC_MOTION[model], crit, None, 5)
        except cv2.error:
            out.append(np.full((len(ref_px), 2), np.nan))
            continue
        px = ref_px @ warp[:, :2].T.astype(float) + warp[:, 2]
        out.append(np.stack([px[:, 0] - (w - 1) / 2, (h - 1) / 2 - px[:, 1]], axis=1))
    return np.array(out)


def rms(points: np.ndarray, want: np.ndarray) -> float:
    """RMS point error (px) over frames and points; a lost point counts as its whole displacement."""
    err = np.where(np.isfinite(points), points - want, 1e3)
    return float(np.sqrt(np.mean(np.sum(err ** 2, axis=2))))


def compare(frames: list[np.ndarray], model: str, plane: list[np.ndarray], **settings) -> tuple[float, float, list]:
    """(dense RMS px, findTransformECC RMS px, dense states) on the same frames."""
    tr, pts, states = dense_track(frames, model, **settings)
    want = truth(tr, plane, frames[0].shape)
    f_inv = np.linalg.inv(pixel_to_plane(W, H))
    ref_px = (np.c_[want[0], np.ones(len(want[0]))] @ f_inv.T)[:, :2]
    return rms(pts, want), rms(ecc_track(frames, model, ref_px), want), states


SCENES = {  # name: (image, model, frames from the image-plane warps)
    "noise": ("camera", "translation", lambda p: texture_frames("camera", {}, Look(W, H, read_noise=6.0), TT, p)),
    "flicker": ("brick", "rigid", lambda p: flicker(texture_frames("brick", {}, Look(W, H), TT, p))),
    "blur": ("immunohistochemistry", "affine",
             lambda p: texture_frames("immunohistochemistry", {}, Look(W, H, blur=3.0), TT, p)),
    "dirt": ("gravel_rig", "rigid", lambda p: dirt(texture_frames("gravel_rig", {}, Look(W, H), TT, p))),
    "low_light": ("camera", "affine", lambda p: low_light(texture_frames("camera", {}, Look(W, H), TT, p))),
    "beads": (None, "translation", bead_frames),
}


@pytest.mark.slow
@pytest.mark.parametrize("scene", list(SCENES))
def test_known_motion_under_microscope_conditions(scene):
    _, model, make = SCENES[scene]
    plane = plane_warps(model)
    frames = make(plane)
    ours, ecc, states = compare(frames, model, plane)
    assert {s.status for s in states} == {"locked"}, [s.reason for s in states if s.status != "locked"][:3]
    assert ours <= 0.2, (ours, ecc)
    assert ours <= max(1.5 * ecc, 0.02), (ours, ecc)


@pytest.mark.slow
def test_more_key_pixels_than_opencv_remap_takes_in_a_column():
    """pixels over 32767 (the rows cv2.remap takes): the retries' cost samples them as a block,
    so the setting's whole range tracks (it was an internal error)."""
    plane = plane_warps("translation", 6)
    frames = texture_frames("camera", {}, Look(640, 480), np.arange(6) / 30.0, plane)
    tr, pts, states = dense_track(frames, "translation", pixels=60000)
    assert states[-1].found > 32767 and {s.status for s in states} == {"locked"}, [s.reason for s in states]
    assert rms(pts, truth(tr, plane, (480, 640))) <= 0.05


def test_a_60_px_jump_is_caught():
    """640x480: sub-pixel steps, then the sample jumps 60 px (a bumped stage) and goes on: the
    phase correlation at the pyramid's top finds it and the track stays on the truth; the jump's
    frame has its points withheld, saying so (an estimator restarts after it rather than taking a
    60 px step for motion), and the next frame is reacquired where the truth is."""
    w, h = 640, 480
    plane = plane_warps("translation", 24, jump=(12, 60.0, -8.0))
    frames = texture_frames("camera", {}, Look(w, h), np.arange(24) / 30.0, plane)
    tr, pts, states = dense_track(frames, "translation")
    assert [s.status for s in states] == ["locked"] * 12 + ["lost", "reacquired"] + ["locked"] * 10, \
        [s.reason for s in states]
    assert "jumped 60 px from the prediction" in states[12].reason
    want = truth(tr, plane, (h, w))
    tracked = [i for i in range(24) if i != 12]
    assert rms(pts[tracked], want[tracked]) <= 0.1
    _, pts_off, states_off = dense_track(frames, "translation", jump_px=0)  # off: the jump is a frame like any
    assert {s.status for s in states_off} == {"locked"} and rms(pts_off, want) <= 0.1


def test_shading_on_the_camera_does_not_hold_the_fit_back():
    """Strong vignetting and a lamp gradient, static on the camera, under a sample of broad shapes
    (the moon): the shading does not move with the sample and pulled the fit towards no motion (it
    followed 80 % of it); auto takes each frame's background off, so the fit follows the sample.
    An evenly lit frame is aligned as it was."""
    plane = plane_warps("translation")
    frames = texture_frames("moon", {}, Look(W, H, vignetting=0.7, gradient=0.4), TT, plane)
    tr, pts, states = dense_track(frames, "translation")
    want = truth(tr, plane, (H, W))
    moved, true = (pts - pts[0]).ravel(), (want - want[0]).ravel()
    assert {s.status for s in states} == {"locked"}, [s.reason for s in states]
    assert abs(np.dot(moved, true) / np.dot(true, true) - 1.0) <= 0.01
    assert rms(pts, want) <= 0.1
    even = texture_frames("camera", {}, Look(W, H), TT[:10], plane[:10])
    assert np.array_equal(dense_track(even, "translation")[1], dense_track(even, "translation", flatten=0)[1])


def test_without_the_search_a_jump_is_lost_not_locked_wrong():
    """The same jump with the phase correlation off: the fine levels alone fall into a wrong
    minimum; the drop in agreeing pixels says so (lost), and the next frame starts afresh."""
    plane = plane_warps("translation", 12, jump=(8, 60.0, -8.0))
    frames = texture_frames("camera", {}, Look(640, 480), np.arange(12) / 30.0, plane)
    tr, pts, states = dense_track(frames, "translation", jump_search=False)
    assert [s.status for s in states[7:10]] == ["locked", "lost", "reacquired"], [s.reason for s in states]
    assert "fell from" in states[8].reason


def test_a_blank_field_is_lost_saying_why():
    rng = np.random.default_rng(1)
    frames = [np.clip(rng.normal(120, 3, (H, W)), 0, 255).astype(np.uint8) for _ in range(8)]
    _, pts, states = dense_track(frames, "translation")
    assert {s.status for s in states} == {"lost"}
    assert np.isnan(pts).all()
    assert "does not fix the translation warp" in states[0].reason


@pytest.mark.parametrize("model", ["translation", "rigid"])
def test_a_grating_moving_along_its_stripes_is_lost(model):
    """Vertical stripes moving vertically: nothing in the frames says how far; across them it would be plain."""
    rng = np.random.default_rng(2)
    x = np.arange(W)
    stripes = 120 + 60 * np.sin(2 * np.pi * x / 16.0)
    frames = [np.clip(np.tile(stripes, (H, 1)) + rng.normal(0, 2, (H, W)), 0, 255).astype(np.uint8) for _ in range(8)]
    _, pts, states = dense_track(frames, model)
    assert {s.status for s in states} == {"lost"}, [s.reason for s in states]
    assert "weakest direction" in states[0].reason


def test_a_dark_frame_is_lost_then_reacquired():
    plane = plane_warps("translation", 20)
    frames = texture_frames("camera", {}, Look(W, H, blank=(8, 12)), TT[:20], plane)
    _, pts, states = dense_track(frames, "translation")
    statuses = [s.status for s in states]
    assert set(statuses[:8]) == {"locked"} and set(statuses[8:12]) == {"lost"}, statuses
    assert statuses[12] == "reacquired"


def test_settings_are_checked():
    with pytest.raises(ValueError, match="setting 'roi_height' of dense must be 0 \\(no roi\\) or at least 16 px"):
        make_tracker("dense", roi_width=100, roi_height=3)
    with pytest.raises(ValueError, match="bad value 'x' for setting 'weights' of dense"):
        make_tracker("dense", weights="x")
    with pytest.raises(ValueError, match="setting 'pixels' of dense must be in 100..200000"):
        make_tracker("dense", pixels=10)
    with pytest.raises(ValueError, match="setting 'flatten' of dense must be -1 \\(auto\\), 0 \\(off\\)"):
        make_tracker("dense", flatten=0.7)
    tr = make_tracker("dense", model="translation", roi_x=20, roi_y=20, roi_width=200, roi_height=150)
    frames = texture_frames("camera", {}, Look(W, H), TT[:6], plane_warps("translation", 6))
    for f in frames:
        tr.extract(f)
    assert tr.state.status == "locked"
    with pytest.raises(ValueError, match="does not fit a 160x120 frame"):
        make_tracker("dense", roi_x=20, roi_y=20, roi_width=200, roi_height=150).extract(np.zeros((120, 160), np.uint8))


def test_a_track_on_the_optics_dust_after_the_sample_slid_out_of_view_is_lost():
    """The deep field (black sky, the sample's edge hidden in it) slides out of view and back under
    the optics' dust and shading: once it has gone, the track aligns what stays put and would read
    the sample at rest. While it is away (frames 69-115 of this run hold none of it) every frame
    must be lost, saying why; before, every tracked frame moves with it."""
    size = (320, 240)
    case = Case("slide", "unrecoverable", "translation", size, _photo("hubble_deep_field", pad=2000),
                mo.translation(205.0, 55.0), Conditions(seed=11))
    frames = list(render(case.layer(size, case.reach), case.motion, case.conditions, size, case.times))
    _, pts, states = dense_track(frames, "translation")
    locked = np.array([s.status == "locked" for s in states])
    assert not locked[69:116].any(), np.flatnonzero(locked[69:116]) + 69
    assert "stayed put" in states[80].reason
    truth = case.truth()[:, :2] / 30.0  # px per frame
    step = pts[1:] - pts[:-1]
    both = locked[1:] & locked[:-1]
    before = np.flatnonzero(both[:60] & np.all(truth[1:61] == truth[:60], axis=1))  # not the motion's onset
    assert len(before) > 50 and np.allclose(np.nanmean(step[before], axis=1), truth[before + 1], atol=0.3)
