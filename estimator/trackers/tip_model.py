"""The apex of a defocused tip from a model of its blurred image, not from a grey-level crossing.

Blur pulls the half-level contour of a convex outline inwards, the more the sharper its end (by
about sigma^2 / (2 * radius) when the radius is large against the blur), so the half-level crossing
along the axis lies inside a rounded apex. Here the frame near the apex is fitted with an opaque
wedge whose end is rounded (a sphere-capped cone seen from the side: radius, half-angle,
direction, apex), blurred by a Gaussian of fitted width, on an illumination that is a plane
times the object's transmission. The outline's own apex comes out, whatever the blur: the flanks,
straight edges whose half-level lies on the outline, fix the blur; the rounded end then fixes the
radius and where the apex is.

Levenberg-Marquardt over the six shape parameters; the six illumination ones (plane of light,
plane of light times opacity) are solved linearly at every step (variable projection). Run once
per lock, not per frame.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from estimator.trackers.template import tukey_weights

HALF = 11  # px: half-size of the fitted window
BEHIND = 6.0  # px: the window's centre lies this far behind the apex, so it holds the flanks
PAD = 7  # px: model rendered this far past the window so the blur sees beyond its edge
MAX_SIGMA = 2.0 * PAD / 6.0  # px: the widest blur the padded rendering can hold
ITERATIONS = 30
MAX_SHIFT = 3.0  # px: farther from the start and the fit is taken as failed
ROUNDS = 3  # robust refits (Tukey weights from the last fit) when some pixels do not fit


def _coverage(cols: np.ndarray, rows: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Sharp, anti-aliased (one-pixel ramp) coverage of the rounded wedge with parameters
    p = (apex col, apex row, direction angle towards the apex, radius, half-angle)."""
    ac, ar, theta, radius, alpha = (float(v) for v in p[:5])
    uc, ur = np.float32(math.cos(theta)), np.float32(math.sin(theta))
    qc = cols - np.float32(ac - radius * math.cos(theta))  # from the centre of the rounded end
    qr = rows - np.float32(ar - radius * math.sin(theta))
    s = -(qc * uc + qr * ur)  # into the body
    t = np.abs(qr * uc - qc * ur)
    ca, sa = np.float32(math.cos(alpha)), np.float32(math.sin(alpha))
    # distance to the sharp wedge whose apex is the centre, minus the radius: the wedge dilated
    # by a disc, flanks tangent to the rounded end
    dist = np.where(s * ca + t * sa < 0, np.sqrt(qc * qc + qr * qr), t * ca - s * sa)
    return np.clip(np.float32(0.5 + radius) - dist, 0.0, 1.0)


class _Window:
    """The frame's pixels near the apex, and the model's image of them."""

    def __init__(self, g: np.ndarray, centre: np.ndarray):
        h, w = g.shape
        c, r = int(round(centre[0])), int(round(centre[1]))
        self.c0, self.r0 = max(c - HALF, 0), max(r - HALF, 0)
        c1, r1 = min(c + HALF + 1, w), min(r + HALF + 1, h)
        self.values = g[self.r0:r1, self.c0:c1].astype(float).ravel()
        self.shape = (r1 - self.r0, c1 - self.c0)
        rows, cols = np.mgrid[self.r0 - PAD:r1 + PAD, self.c0 - PAD:c1 + PAD].astype(np.float32)
        self.cols, self.rows = cols, rows
        self.x = (cols[PAD:-PAD, PAD:-PAD].ravel().astype(float) - c) / HALF
        self.y = (rows[PAD:-PAD, PAD:-PAD].ravel().astype(float) - r) / HALF

    def blurred(self, p: np.ndarray) -> np.ndarray:
        cover = _coverage(self.cols, self.rows, p)
        sigma = float(p[5])
        k = 2 * int(math.ceil(3 * sigma)) + 1
        out = cv2.GaussianBlur(cover, (k, k), sigma, borderType=cv2.BORDER_REPLICATE) if sigma > 0.05 else cover
        return out[PAD:-PAD, PAD:-PAD].ravel().astype(float)

    def residual(self, p: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Frame minus model with the best illumination for this shape; and that illumination."""
        cov = self.blurred(p)
        a = np.stack([np.ones_like(cov), self.x, self.y, -cov, -cov * self.x, -cov * self.y], axis=1)
        wa, wv = (a, self.values) if weights is None else (a * weights[:, None], self.values * weights)
        lin = np.linalg.solve(wa.T @ wa + 1e-9 * np.eye(6), wa.T @ wv)  # (x, y scaled to +-1: well posed)
        res = self.values - a @ lin
        return (res if weights is None else res * weights), lin


def fit_apex(g: np.ndarray, col: float, row: float, direction: tuple[float, float],
             half_angle: float = 0.2, radius: float = 2.0, sigma: float = 1.0) -> tuple[float, float, float] | None:
    """The outline's apex (col, row) of a dark tip in `g` (a bright one: invert before), from a
    start within a pixel or so (`direction`: unit (col, row) from the body towards the apex), and
    the misfit: the residual's RMS over the window as a part of the tip's fitted contrast (how
    much of what is there the model of a tip does not explain). None when the fit fails (too far
    from the start, a shape that is no tip)."""
    d = np.asarray(direction, dtype=float)
    start = np.array([col, row])
    win = _Window(g, start - BEHIND * d)
    if min(win.shape) < HALF:
        return None
    p = np.array([col, row, math.atan2(d[1], d[0]), radius, half_angle, sigma])
    lo = np.array([-np.inf, -np.inf, -np.inf, 0.3, 0.02, 0.05])
    hi = np.array([np.inf, np.inf, np.inf, 4.0 * HALF, 1.3, MAX_SIGMA])
    steps = np.array([1e-3, 1e-3, 1e-4, 1e-3, 1e-4, 1e-3])
    weights = _biweights(win, p)  # robust from the start: dust on the apex lets go before it pulls the fit
    for stage in range(ROUNDS + 1):  # then reweighted from each fit: pixels that do not fit let go
        p = _levenberg_marquardt(win, p, lo, hi, steps, weights)
        if p is None:
            return None
        if stage == ROUNDS:
            break
        reweighted = _biweights(win, p)
        if np.all(reweighted > 0):
            break  # nothing stands out
        weights = reweighted
    if np.hypot(*(p[:2] - start)) > MAX_SHIFT:
        return None
    res, lin = win.residual(p)
    return float(p[0]), float(p[1]), float(np.sqrt(np.mean(res * res)) / max(abs(lin[3]), 1e-9))


def _biweights(win: _Window, p: np.ndarray) -> np.ndarray:
    """Weights of the window's pixels against the model `p`: Tukey biweights, as square roots
    (they weight squared residuals)."""
    return np.sqrt(tukey_weights(win.residual(p)[0]))


def _levenberg_marquardt(win: _Window, p: np.ndarray, lo: np.ndarray, hi: np.ndarray, steps: np.ndarray,
                         weights: np.ndarray | None) -> np.ndarray | None:
    res, _ = win.residual(p, weights)
    cost = float(res @ res)
    lam = 1e-3
    for _ in range(ITERATIONS):
        jac = np.empty((res.size, p.size))
        for i in range(p.size):  # forward differences: the coverage is piecewise linear
            q = p.copy()
            q[i] += steps[i]
            jac[:, i] = (win.residual(q, weights)[0] - res) / steps[i]
        jtj, jtr = jac.T @ jac, jac.T @ res
        improved = False
        for _ in range(6):
            delta = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-9), -jtr)
            q = np.clip(p + delta, lo, hi)
            r2, _ = win.residual(q, weights)
            c2 = float(r2 @ r2)
            if c2 < cost:
                p, res, improved = q, r2, True
                done = cost - c2 < 1e-9 * cost or np.max(np.abs(delta[:2])) < 2e-3
                cost, lam = c2, max(lam / 3, 1e-7)
                break
            lam *= 10
        if not improved or done:
            break
    return p if np.all(np.isfinite(p)) else None
