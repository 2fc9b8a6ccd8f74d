"""Finding the apex of a dark elongated object (a tip) that may enter from the image border.

Against a smooth background estimate (a quadratic surface fitted robustly to a downsampled frame,
so gradients and vignetting do not matter and the object itself is left out), the object is the
largest region darker than the background by `contrast`; if it touches the border, the apex is
its point farthest from where it enters, else the narrower end of its long axis. find_apex is
pixel-level; subpixel_apex takes it to a fraction of a pixel (half-level crossings, then a model of
the blurred tip), and the tracker follows that point by template matching.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ground.errors import SettingError

from estimator.trackers.tip_model import fit_apex

SMALL = 96  # px: the downsampled frame's shorter side, plenty for a smooth background
BACK = 3  # the full-resolution apex search reaches this many of its radii behind the coarse apex


@dataclass(frozen=True)
class Apex:
    col: float
    row: float
    direction: tuple[float, float]  # unit (col, row) from the object's body towards the apex
    area: float  # object area, px (full resolution)
    touches_border: bool
    bright: bool = False  # brighter than the background (dark-field), not darker


def background(small: np.ndarray, invert: bool = False, rounds: int = 4) -> np.ndarray:
    """Quadratic surface fitted to `small`, pixels far on the object's side left out iteratively."""
    def keep(resid: np.ndarray, kept: np.ndarray) -> np.ndarray:
        side = -resid if not invert else resid  # > 0 on the object's side
        spread = 1.4826 * np.median(np.abs(side[kept] - np.median(side[kept]))) + 0.5
        return side < 3.0 * spread
    return _surface(small.astype(float), keep, rounds)


def log_background(small: np.ndarray, rounds: int = 6) -> np.ndarray:
    """Quadratic surface fitted to log(1 + small), pixels far on either side left out iteratively:
    the illumination multiplies the object's transmission (vignetting, gradients: a dark or a bright
    object keeps its ratio to the field wherever it lies), and an object of either polarity is an
    outlier of the surface."""
    def keep(resid: np.ndarray, kept: np.ndarray) -> np.ndarray:
        centre = np.median(resid[kept])
        spread = 1.4826 * np.median(np.abs(resid[kept] - centre)) + 0.01
        return np.abs(resid - centre) < 3.0 * spread
    return _surface(np.log1p(small.astype(float)), keep, rounds)


def _surface(values: np.ndarray, keep_of, rounds: int) -> np.ndarray:
    """Quadratic surface over `values` (h, w), refitted `rounds` times to the pixels
    keep_of(residual, kept) keeps (residual: values - fit, flat)."""
    h, w = values.shape
    yy, xx = np.mgrid[0:h, 0:w]
    x, y = (xx.ravel() / max(w - 1, 1)) * 2 - 1, (yy.ravel() / max(h - 1, 1)) * 2 - 1
    a = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)
    v = values.ravel()
    keep = np.ones(v.size, dtype=bool)
    fit = np.full(v.size, np.median(v))
    for _ in range(rounds):
        if keep.sum() < 12:
            break
        ak = a[keep]
        coef = np.linalg.solve(ak.T @ ak + 1e-9 * np.eye(6), ak.T @ v[keep])  # normal equations: well scaled
        fit = a @ coef
        keep = keep_of(v - fit, keep)
    return fit.reshape(h, w)


def find_apex(gray: np.ndarray, contrast: float = 0.3, invert: bool = False,
              min_length: float = 12.0) -> Apex | None:
    """The apex of the largest object `contrast` darker (invert: brighter by 1 / (1 - contrast))
    than the background (log_background)."""
    h, w = gray.shape
    f = max(1, min(h, w) // SMALL)
    small = cv2.resize(gray, (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else gray
    log_bg = log_background(small)
    resid = np.log1p(small.astype(float)) - log_bg
    step = -math.log1p(-contrast)  # the object's ratio to the field, in log
    mask = ((resid > step) if invert else (resid < -step)).astype(np.uint8)
    bg = np.expm1(log_bg)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    sh, sw = small.shape
    best, best_key = None, None
    for i in range(1, n):
        x0, y0, bw, bh, area = stats[i]
        if max(bw, bh) * f < min_length:
            continue
        touches = x0 == 0 or y0 == 0 or x0 + bw == sw or y0 + bh == sh
        key = (touches, area)
        if best_key is None or key > best_key:
            best, best_key = i, key
    if best is None:
        return None
    rows, cols = np.nonzero(labels == best)
    pts = np.stack([cols, rows], axis=1).astype(float)
    touches = bool(best_key[0])
    if touches:
        edge = (cols == 0) | (rows == 0) | (cols == sw - 1) | (rows == sh - 1)
        entry = pts[edge].mean(axis=0)
        far = pts[np.argmax(np.hypot(*(pts - entry).T))]
        direction = far - entry
    else:
        centre = pts.mean(axis=0)
        evals, evecs = np.linalg.eigh(np.cov((pts - centre).T))
        axis = evecs[:, np.argmax(evals)]
        proj = (pts - centre) @ axis
        span = np.ptp(proj)
        if span * f < min_length:
            return None
        lo, hi = proj < proj.min() + 0.15 * span, proj > proj.max() - 0.15 * span
        axis = axis if hi.sum() <= lo.sum() else -axis  # the apex is the narrower end
        far = pts[np.argmax((pts - centre) @ axis)]
        direction = axis
    norm = float(np.hypot(*direction))
    if norm == 0:
        return None
    d = direction / norm
    col, row = _refine(gray, (far + 0.5) * f - 0.5, d, float(bg[int(far[1]), int(far[0])]), contrast, invert, f)
    return Apex(col, row, (float(d[0]), float(d[1])), float(len(pts) * f * f), touches, invert)


SIDES = ("right", "bottom-right", "bottom", "bottom-left", "left", "top-left", "top", "top-right")  # by angle


def entry_side(direction: tuple[float, float]) -> str:
    """The border (or corner) a tip whose apex points along `direction` (col, row) enters from."""
    angle = math.atan2(-direction[1], -direction[0])  # towards the body: rows grow downwards
    return SIDES[int(round(angle / (math.pi / 4))) % 8]


POLARITIES = ("auto", "dark", "bright")  # a tip darker than its field, brighter (dark-field), or whichever is there


def find_tip(gray: np.ndarray, contrast: float = 0.3, polarity: str = "auto",
             min_length: float = 12.0) -> Apex | None:
    """find_apex of the given polarity; `auto`: of both, the one entering from the border, then
    the larger (a bright tip's own frame has no dark object as large, and the other way round)."""
    if polarity not in POLARITIES:
        raise SettingError(f"polarity must be one of {', '.join(POLARITIES)}, got {polarity!r}")
    found = [a for invert in ((False, True) if polarity == "auto" else (polarity == "bright",))
             if (a := find_apex(gray, contrast, invert, min_length)) is not None]
    return max(found, key=lambda a: (a.touches_border, a.area), default=None)


def _refine(gray: np.ndarray, guess: np.ndarray, d: np.ndarray, bg: float, contrast: float, invert: bool,
            f: int) -> tuple[float, float]:
    """At full resolution near guess: the object pixel farthest along d (the downsampled apex is
    only good to the downsampling factor). Only the object's own pixels count: the window reaches
    BACK times its radius behind the guess so that the body is the largest dark region in it, and
    that region alone is searched (a dust speck just ahead of the apex is a region of its own)."""
    h, w = gray.shape
    r = 2 * f + 2
    back = guess - BACK * r * d
    c0, r0 = max(int(min(guess[0], back[0])) - r, 0), max(int(min(guess[1], back[1])) - r, 0)
    c1, r1 = min(int(max(guess[0], back[0])) + r + 1, w), min(int(max(guess[1], back[1])) + r + 1, h)
    win = gray[r0:r1, c0:c1].astype(float)
    obj = (win < bg * (1 - contrast)) if not invert else (win > bg / (1 - contrast))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(obj.astype(np.uint8), connectivity=8)
    if n < 2:
        return float(guess[0]), float(guess[1])
    body = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    rows, cols = np.nonzero(labels == body)
    k = np.argmax(cols * d[0] + rows * d[1])
    return float(c0 + cols[k]), float(r0 + rows[k])


def _bilinear(gray: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Grey levels at fractional (col, row) points (clamped to the frame)."""
    h, w = gray.shape
    c = np.clip(cols, 0, w - 1.001)
    r = np.clip(rows, 0, h - 1.001)
    c0, r0 = np.floor(c).astype(int), np.floor(r).astype(int)
    fc, fr = c - c0, r - r0
    g = gray.astype(float)
    top = g[r0, c0] * (1 - fc) + g[r0, c0 + 1] * fc
    bottom = g[r0 + 1, c0] * (1 - fc) + g[r0 + 1, c0 + 1] * fc
    return top * (1 - fr) + bottom * fr


def _crossing(profile: np.ndarray, level: float) -> float | None:
    """Fractional index where `profile` first rises through `level` (None if it never does)."""
    above = profile > level
    idx = np.flatnonzero(above[1:] & ~above[:-1])
    if idx.size == 0:
        return None
    i = int(idx[0])
    return i + (level - profile[i]) / (profile[i + 1] - profile[i])


def subpixel_apex(gray: np.ndarray, apex: Apex, invert: bool = False) -> tuple[float, float]:
    """The apex to a fraction of a pixel: the outline's own apex from a model of the blurred tip
    (estimator.trackers.tip_model), which the blur does not pull inwards, started from the
    half-level estimate (half_level_apex) or, where that finds no clear flanks (dust on them),
    from the pixel-level apex; where the fit fails, the best of those two."""
    p, fit = _apex_fit(gray, apex, invert)
    return (float(p[0]), float(p[1])) if fit is None else fit[:2]


def tip_misfit(gray: np.ndarray, apex: Apex) -> float | None:
    """How little the object at `apex` looks like a tip: the tip model's misfit (fit_apex), None
    where the model does not fit at all or the object has no clear flanks."""
    g = gray.astype(float) if not apex.bright else 255.0 - gray.astype(float)
    if half_level_apex(g, apex) is None:
        return None
    fit = _apex_fit(gray, apex, apex.bright)[1]
    return None if fit is None else fit[2]


def _apex_fit(gray: np.ndarray, apex: Apex, invert: bool) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """The model fit's start (half-level or pixel-level apex) and its result (None: failed)."""
    g = gray.astype(float) if not invert else 255.0 - gray.astype(float)
    half = half_level_apex(g, apex)
    p, d, half_angle = half if half is not None else (np.array([apex.col, apex.row]), np.array(apex.direction), 0.2)
    return p, fit_apex(g, p[0], p[1], (d[0], d[1]), half_angle=half_angle)


def half_level_apex(g: np.ndarray, apex: Apex) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Point, axis (unit, towards the apex) and half-angle of a dark object in `g` from half-level
    crossings: the axis from the midpoints of its two flanks (across it, behind the apex), the
    half-angle from their spread, the point where the profile along that axis crosses the level.
    Half-level: midway between the background ahead of the apex and the object's body. Blur
    pulls this point inside a rounded apex. None where the object has no clear flanks or end."""
    p = np.array([apex.col, apex.row])
    d = np.array(apex.direction)  # towards the apex
    ahead = _bilinear(g, *(p[:, None] + d[:, None] * np.arange(4, 12)))
    body = _bilinear(g, *(p[:, None] - d[:, None] * np.arange(16, 26)))
    if np.median(ahead) - np.median(body) < 10:
        return None
    level = 0.5 * (np.median(ahead) + np.median(body))
    slope_w = 0.0
    for _ in range(2):  # the second pass along the refined axis
        n = np.array([-d[1], d[0]])
        centres, widths, offsets = [], [], []
        for s in np.arange(5.0, 21.0, 1.5):
            base = p - s * d
            t = np.arange(-30.0, 30.25, 0.25)
            prof = _bilinear(g, base[0] + t * n[0], base[1] + t * n[1])
            mid = len(t) // 2
            right = _crossing(prof[mid:], level)
            left = _crossing(prof[mid::-1], level)
            if right is None or left is None:
                continue
            centres.append((right - left) * 0.25 / 2)  # lateral offset of the middle, px
            widths.append((right + left) * 0.25)
            offsets.append(s)
        if len(centres) < 3:
            return None
        slope, intercept = np.polyfit(offsets, centres, 1)
        slope_w = float(np.polyfit(offsets, widths, 1)[0])
        p = p + intercept * n  # onto the axis
        d = d + slope * -n  # the axis leans by the slope: centres move by slope per px behind
        d = d / np.hypot(*d)
        t = np.arange(-12.0, 12.25, 0.25)
        prof = _bilinear(g, p[0] + t * d[0], p[1] + t * d[1])
        cross = _crossing(prof, level)
        if cross is None:
            return None
        p = p + (t[0] + cross * 0.25) * d
    return p, d, float(np.clip(np.arctan(max(slope_w, 0.0) / 2), 0.05, 1.2))
