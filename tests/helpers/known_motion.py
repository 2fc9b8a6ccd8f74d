"""Frame sequences with exactly known motion, and scoring of a tracker + estimator chain on them.

Motion: a piecewise-constant velocity field theta of a model (image plane, y up, origin at the
principal point): at rest, then +theta, then -theta (PROFILE). The warp of the scene is the
matrix exponential of the field's generator over each piece, so points follow the model exactly.
Scenes: a real image (scikit-image's public-domain sample data, or the rig's own gravel sample) as
the sample, under the simulated optics (drivers.sim.optics: illumination gradient, vignetting,
static dust, drift, defocus, shot and read noise), optionally JPEG-compressed; the simulated
camera's tip scene; its dark marks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.linalg import expm

from drivers.sim import optics
from drivers.sim.camera import SimCamera, SimCameraSettings
from drivers.sim.scenes import SAMPLE, TipScene
from drivers.sim.warp import warp_affine_exact
from estimator.models import get_model
from estimator.registry import make_estimator, run_batch
from estimator.trackers.registry import make_tracker

FPS = 30.0
PROFILE = ((0.5, 0.0), (2.5, 1.0), (2.0, -1.0))  # (duration s, multiple of theta)
TRANSIENT = 0.5  # s after each change left out of the score, as the rig does
DEG = math.pi / 180

# image-plane velocity fields at 640x480 (halved translations at 320x240)
MOTIONS = {
    "translation": {"b1": 12.0, "b2": -7.0},
    "rotation": {"omega": 0.15},
    "rigid": {"omega": 0.1, "b1": 10.0, "b2": 6.0},
    "affine": {"a1": 0.02, "a2": -0.08, "a3": 0.08, "a4": 0.02, "b1": 10.0, "b2": -8.0},
}
# marks: a pair about 50 px apart turning as in the rig's rendered rigid-motion test
MARK_MOTIONS = {"translation": {"b1": 12.0, "b2": -5.0}, "rigid": {"omega": 0.6, "b1": 8.0, "b2": -5.0}}


def times() -> np.ndarray:
    return np.arange(int(round(sum(d for d, _ in PROFILE) * FPS))) / FPS


def boundaries() -> list[float]:
    return list(np.cumsum([0.0] + [d for d, _ in PROFILE[:-1]]))


def multiple(t: float) -> float:
    for start, (dur, k) in zip(boundaries(), PROFILE):
        if t < start + dur:
            return k
    return PROFILE[-1][1]


def generator(theta: dict[str, float]) -> np.ndarray:
    """3x3 generator of the velocity field v = [[a1 a2] [a3 a4]] p + b (rotation: a2 = -omega, a3 = omega)."""
    g = np.zeros((3, 3))
    w = theta.get("omega", 0.0)
    g[0, 0], g[0, 1] = theta.get("a1", 0.0), theta.get("a2", -w)
    g[1, 0], g[1, 1] = theta.get("a3", w), theta.get("a4", 0.0)
    g[0, 2], g[1, 2] = theta.get("b1", 0.0), theta.get("b2", 0.0)
    return g


def plane_warps(theta: dict[str, float], t: np.ndarray) -> list[np.ndarray]:
    """3x3 image-plane warps from t = 0 to each time of t (piecewise exponentials of PROFILE)."""
    g = generator(theta)
    out = []
    for ti in t:
        a, left = np.eye(3), ti
        for dur, k in PROFILE:
            step = min(left, dur)
            if step <= 0:
                break
            a = expm(g * k * step) @ a
            left -= step
        out.append(a)
    return out


def expected(model: str, theta: dict[str, float], t: np.ndarray) -> np.ndarray:
    params = get_model(model).params
    return np.array([[theta.get(p, 0.0) * multiple(ti) for p in params] for ti in t])


def pixel_to_plane(w: int, h: int) -> np.ndarray:
    cx, cy = (w - 1) / 2, (h - 1) / 2
    return np.array([[1.0, 0.0, -cx], [0.0, -1.0, cy], [0.0, 0.0, 1.0]])


@dataclass
class Look:
    """The camera and sample effects of a textured scene."""

    width: int = 640
    height: int = 480
    zoom: float = 1.4  # camera px per sample px at 640 px wide
    blur: float = 1.0  # px, defocus
    read_noise: float = 2.0
    electrons_per_level: float = 20.0  # shot noise
    vignetting: float = 0.15
    gradient: float = 0.2
    dust: int = 12
    drift: float = 0.05  # relative illumination change over the sequence
    jpeg: int = 0  # quality, 0: raw
    seed: int = 0
    blank: tuple[int, int] | None = None  # frames [i, j) where the view goes dark (lens cap)


def sample_image(name: str) -> np.ndarray:
    if name == "gravel_rig":
        return cv2.imread(str(SAMPLE), cv2.IMREAD_GRAYSCALE)
    import skimage.data
    img = getattr(skimage.data, name)()
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img


def texture_frames(image: str, theta: dict[str, float], look: Look, t: np.ndarray,
                   plane: list[np.ndarray] | None = None) -> list[np.ndarray]:
    """Frames of the sample moving by theta's piecewise flow (or by `plane`, the 3x3 image-plane
    warp of each frame from the first), with look's effects."""
    src = sample_image(image).astype(np.float32) / 255.0 * 0.85 + 0.12
    w, h = look.width, look.height
    z = look.zoom * w / 640.0
    if z < 1:  # the camera samples the sample more coarsely than its pixels: filter, or it aliases
        src = cv2.GaussianBlur(src, (0, 0), 0.7 / z)
    sh, sw = src.shape
    s0 = np.array([[z, 0, (w - 1) / 2 - z * (sw - 1) / 2], [0, z, (h - 1) / 2 - z * (sh - 1) / 2], [0, 0, 1]])
    f = pixel_to_plane(w, h)
    rng = np.random.default_rng(look.seed)
    field = optics.illumination(w, h, 215.0, look.vignetting, look.gradient, 0.04, rng)
    field *= optics.dust(w, h, look.dust, rng)
    cv2.setRNGSeed(look.seed + 1)
    frames = []
    for i, a in enumerate(plane_warps(theta, t) if plane is None else plane):
        m = np.linalg.inv(f) @ a @ f @ s0
        light = warp_affine_exact(src, m[:2], (w, h)) * field * (1.0 + look.drift * t[i] / max(t[-1], 1e-9))
        if look.blank and look.blank[0] <= i < look.blank[1]:
            light = np.full_like(light, 3.0)
        img = optics.expose(light, look.blur, look.read_noise, look.electrons_per_level)
        if look.jpeg:
            img = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, look.jpeg])[1], cv2.IMREAD_GRAYSCALE)
        frames.append(img)
    return frames


CALIBRATION = np.array([[2.0e6, 0.0, -100.0], [0.0, 2.0e6, -100.0]])  # 2 px/um, looking at (50, 50) um


def tip_frames(kind: str, t: np.ndarray, width: int = 320, height: int = 240, seed: int = 0) -> tuple[list, str, dict]:
    """The simulated camera's tip scene under the thesis's motions: ("x") 6 um/s along x, on and
    back (translation, b1 = 12 px/s), or ("circle") r = 10 um at pi rad/s around the view's centre
    (rotation, omega = pi). Returns frames, the model and theta."""
    settings = SimCameraSettings(width=width, height=height, scene="tip")
    pp = ((width - 1) / 2, (height - 1) / 2)
    scene = TipScene(settings, CALIBRATION, pp, np.zeros((1, 2)), seed)
    cv2.setRNGSeed(seed + 3)
    frames = []
    for ti in t:
        if kind == "x":
            x = 6e-6 * sum(k * min(max(ti - s, 0.0), d) for s, (d, k) in zip(boundaries(), PROFILE))
            pose = np.array([50e-6 + x, 50e-6, 0.0, 0.0])
        else:
            phase = math.pi * max(ti - PROFILE[0][0], 0.0)
            pose = np.array([50e-6 + 10e-6 * math.cos(phase), 50e-6 + 10e-6 * math.sin(phase), 0.0, 0.0])
        frames.append(scene.render(pose, float(ti)))
    if kind == "x":
        return frames, "translation", {"b1": 12.0}
    return frames, "rotation", {"omega": math.pi}


def circle_multiple(t: np.ndarray) -> np.ndarray:
    return (t >= PROFILE[0][0]).astype(float)


def mark_frames(model: str, theta: dict[str, float], marks: np.ndarray, t: np.ndarray,
                width: int = 320, height: int = 240) -> list[np.ndarray]:
    """The simulated camera's own dark marks (image-plane positions at t = 0) moved by theta."""
    cam = SimCamera(None, None, np.eye(2, 3), ((width - 1) / 2, (height - 1) / 2), np.zeros((1, 2)),
                    SimCameraSettings(width=width, height=height))
    cv2.setRNGSeed(5)
    f = pixel_to_plane(width, height)
    out = []
    for a in plane_warps(theta, t):
        p = np.c_[marks, np.ones(len(marks))] @ a.T
        px = np.c_[p[:, :2], np.ones(len(p))] @ np.linalg.inv(f).T
        out.append(cam.render(px[:, :2]))
    return out


# ---- the chain and its score ----------------------------------------------------------------

@dataclass
class Outcome:
    tracker: str  # the tracker that ran (auto: the one it chose)
    why: str
    rmse_pct: dict[str, float]
    lag_s: float | None
    statuses: list[str] = field(default_factory=list)
    points: np.ndarray | None = None

    @property
    def worst(self) -> float:
        return max(self.rmse_pct.values())


def track(frames: list[np.ndarray], tracker: str, model: str, n_points: int | None = None, **settings):
    tr = make_tracker(tracker, n_points=n_points, model=model, **settings)
    pts, states = [], []
    for img in frames:
        pts.append(tr.extract(img))
        states.append(tr.state)
    chosen = getattr(tr, "chosen", None)
    return tr, (chosen.name if chosen is not None else tr.name), getattr(tr, "why", ""), pts, states


def smo_settings(pts: list[np.ndarray]) -> dict:
    """The rig's SMO settings: the demo's tau_p, the interpolator ramp, and the gain 1.5x the
    fastest tracked point's speed (robust: the 99th percentile of frame-to-frame speeds)."""
    arr = np.array([p for p in pts if p is not None and len(p) == len(pts[0])])
    speed = np.nanpercentile(np.hypot(*np.diff(arr, axis=0).T) * FPS, 99) if len(arr) > 2 else 0.0
    return {"tau_p": 0.1, "ramp": True, "M": max(40.0, round(1.5 * float(speed), 3))}


def score(t: np.ndarray, exp: np.ndarray, est: np.ndarray, params: tuple[str, ...]) -> tuple[dict, float | None]:
    """RMSE % of each parameter (of its unit group's peak, as rig.metrics) outside the transients,
    and the lag (s) best aligning the moving parameters."""
    keep = t >= 0
    for b in boundaries():
        keep &= ~((t >= b) & (t < b + TRANSIENT))
    groups: dict[str, float] = {}
    for j, p in enumerate(params):
        g = p.rstrip("0123456789")
        groups[g] = max(groups.get(g, 0.0), float(np.max(np.abs(exp[:, j]))))
    pct = {}
    for j, p in enumerate(params):
        scale = groups[p.rstrip("0123456789")]
        err = est[keep, j] - exp[keep, j]
        pct[p] = 100.0 * float(np.sqrt(np.mean(err ** 2))) / scale if scale > 0 else 0.0
    moving = [j for j in range(len(params)) if np.ptp(exp[:, j]) > 0]
    if not moving:
        return pct, None
    best, best_err = 0.0, math.inf
    for lag in np.arange(0.0, 0.5, 1.0 / (4 * FPS)):
        sel = t + lag <= t[-1]
        err = sum(np.mean((np.interp(t[sel] + lag, t, est[:, j]) - exp[sel, j]) ** 2) / max(np.ptp(exp[:, j]), 1e-12) ** 2
                  for j in moving)
        if err < best_err:
            best, best_err = float(lag), err
    return pct, best


def run_chain(frames, tracker: str, model: str, theta: dict[str, float], estimator: str = "smo",
              n_points: int | None = None, exp: np.ndarray | None = None, **settings) -> Outcome:
    """Tracker then estimator over the frames, scored against the known motion."""
    t = times()[:len(frames)]
    _, name, why, pts, states = track(frames, tracker, model, n_points, **settings)
    est_settings = smo_settings(pts) if estimator == "smo" else {}
    out = run_batch(make_estimator(estimator, model, **est_settings), t, pts)
    params = get_model(model).params
    est = np.array([[e.params[p] for p in params] for e in out])
    exp = expected(model, theta, t) if exp is None else exp
    pct, lag = score(t, exp, est, params)
    return Outcome(name, why, pct, lag, [s.status for s in states], np.array(pts))


# ---- tips from any border, either polarity, over a static background -------------------------

SIDES = {  # unit (col, row) from the apex into the shank: the border (or corner) the tip enters from
    "top": (0.0, -1.0), "bottom": (0.0, 1.0), "left": (-1.0, 0.0), "right": (1.0, 0.0),
    "top-left": (-0.8, -0.6), "top-right": (0.8, -0.6), "bottom-left": (-0.8, 0.6), "bottom-right": (0.8, 0.6),
}
TIP_MOTION = {"b1": 8.0, "b2": -5.0}  # px/s, image plane (y up), at 320x240


@dataclass
class TipLook:
    """A foreign tip scene: where the tip enters, its polarity and what lies behind it."""

    side: str = "top"
    bright: bool = False  # dark-field: the tip scatters light into a dark field
    vignetting: float = 0.15
    unevenness: float = 0.04
    background: str | None = None  # a scikit-image sample, static and out of focus behind the tip
    background_blur: float = 3.0  # px: the background's defocus
    background_depth: float = 0.35  # the background's contrast (relative modulation of the light)
    width: int = 320
    height: int = 240
    seed: int = 0


def true_apex(look: TipLook, t: np.ndarray) -> np.ndarray:
    """(n, 2) pixel (col, row) of the apex (the outline's end) at each time: it starts 15 % of the
    frame from the centre towards the side it enters from, and moves by TIP_MOTION's profile."""
    d = np.array(SIDES[look.side]) / np.hypot(*SIDES[look.side])
    start = np.array([(look.width - 1) / 2, (look.height - 1) / 2]) + 0.15 * min(look.width, look.height) * d
    shift = np.array([[sum(k * min(max(ti - s, 0.0), dur) for s, (dur, k) in zip(boundaries(), PROFILE))] for ti in t])
    return start + shift * np.array([TIP_MOTION["b1"], -TIP_MOTION["b2"]])


def border_tip_frames(look: TipLook, t: np.ndarray) -> list[np.ndarray]:
    """Frames of the rig's tip outline (drivers.sim.scenes.tip_transmission) entering from
    look.side, dark on a bright field or bright on a dark one, over an optional static defocused
    texture, under vignetting, static dust, drift, blur, shot and read noise."""
    from drivers.sim.scenes import TIP_APEX_RADIUS, tip_transmission
    w, h = look.width, look.height
    rng = np.random.default_rng(look.seed)
    field = optics.illumination(w, h, 215.0, look.vignetting, 0.2, look.unevenness, rng)
    field *= optics.dust(w, h, 8, rng)
    behind = np.ones((h, w), np.float32)
    if look.background:
        tex = cv2.resize(sample_image(look.background), (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
        tex = cv2.GaussianBlur(tex, (0, 0), look.background_blur)
        tex = (tex - tex.mean()) / max(float(tex.std()), 1e-6)
        behind = np.clip(1.0 + look.background_depth * tex / 2.0, 0.2, 2.0).astype(np.float32)
    d = np.array(SIDES[look.side]) / np.hypot(*SIDES[look.side])
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cv2.setRNGSeed(look.seed + 7)
    frames = []
    for ti, apex in zip(t, true_apex(look, t)):
        centre = apex + TIP_APEX_RADIUS * d
        trans = tip_transmission(xx - np.float32(centre[0]), yy - np.float32(centre[1]), d, h)
        gain = np.float32(1.0 + 0.05 * ti / max(t[-1], 1e-9))
        if look.bright:
            light = field * gain * (0.1 * behind + 0.85 * (1.0 - trans))
        else:
            light = field * gain * behind * trans
        frames.append(optics.expose(light, 1.0, 2.0, 20.0))
    return frames
