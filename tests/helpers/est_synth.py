"""Exact synthetic data for the estimator tests: model ODE integrated finely (RK4), rendered discs."""
from __future__ import annotations

from typing import Callable

import numpy as np

from estimator.models import MotionModel


def trajectory(model: MotionModel, theta: Callable[[float], np.ndarray], p0: np.ndarray,
               times: np.ndarray, fine: float = 1e-3) -> np.ndarray:
    """Points (F, N, 2) at `times` (starting at 0) integrating dp/dt = Phi(p) theta(t) by RK4."""
    p = np.array(p0, dtype=float)
    out = [p.copy()]
    for t0, t1 in zip(times[:-1], times[1:]):
        m = int(np.ceil((t1 - t0) / fine))
        h = (t1 - t0) / m
        for i in range(m):
            t = t0 + i * h
            k1 = model.velocities(p, theta(t))
            k2 = model.velocities(p + h / 2 * k1, theta(t + h / 2))
            k3 = model.velocities(p + h / 2 * k2, theta(t + h / 2))
            k4 = model.velocities(p + h * k3, theta(t + h))
            p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(p.copy())
    return np.array(out)


def rmse(estimates, truth: np.ndarray, times: np.ndarray, params: tuple[str, ...], after: float) -> np.ndarray:
    """RMSE per parameter of estimates against truth (F, k), over frames with t >= after."""
    est = np.array([[e.params[p] for p in params] for e in estimates])
    sel = times >= after
    return np.sqrt(np.mean((est[sel] - truth[sel]) ** 2, axis=0))


def render_discs(centres_px: np.ndarray, shape=(240, 320), radius: float = 5.0, background: float = 215.0,
                 level: float = 40.0, noise: float = 2.0, rng: np.random.Generator | None = None,
                 supersample: int = 8) -> np.ndarray:
    """uint8 image of dark anti-aliased discs at pixel (col, row) centres (pixel centres at integers)."""
    img = np.full(shape, background, dtype=float)
    s = supersample
    offs = (np.arange(s) + 0.5) / s - 0.5
    for col, row in np.asarray(centres_px, dtype=float).reshape(-1, 2):
        c0, c1 = max(int(col - radius) - 1, 0), min(int(col + radius) + 2, shape[1])
        r0, r1 = max(int(row - radius) - 1, 0), min(int(row + radius) + 2, shape[0])
        if c0 >= c1 or r0 >= r1:
            continue
        yy = (np.arange(r0, r1)[:, None] + offs[None, :]).reshape(-1)
        xx = (np.arange(c0, c1)[:, None] + offs[None, :]).reshape(-1)
        inside = ((xx[None, :] - col) ** 2 + (yy[:, None] - row) ** 2) <= radius ** 2
        cover = inside.reshape(r1 - r0, s, c1 - c0, s).mean(axis=(1, 3))
        img[r0:r1, c0:c1] -= cover * (img[r0:r1, c0:c1] - level)
    if noise > 0:
        img += (rng or np.random.default_rng(0)).normal(0.0, noise, shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
