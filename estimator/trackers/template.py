"""A grey-level template located to a fraction of a pixel: correlation peak, then Gauss-Newton.

The integer position comes from normalised cross-correlation in a search window. The sub-pixel
part solves patch = gain * template(x - d) + offset by Gauss-Newton on the template's gradients
(fixed, so the normal equations are inverted once per template), sampling the frame bilinearly
with exact float weights, all in one compiled loop (estimator.kernels.template_refine). Gain and
offset make it indifferent to the illumination gradient the object moves through.
(cv2.findTransformECC and cv2.remap interpolate on a 1/32 px grid, which shows up as a staircase
in slow motion.)
"""
from __future__ import annotations

import cv2
import numpy as np

from estimator import kernels


REWEIGHT = 3  # robust fit: iterations that recompute the weights
TUKEY_C = 4.685  # Tukey's constant, in robust spreads of the residuals (95 % efficiency on Gaussian noise)


class Template:
    """A (2*half+1)^2 template cut from a frame at a (possibly fractional) pixel position."""

    def __init__(self, gray: np.ndarray, col: float, row: float, half: int, prior: np.ndarray | None = None):
        """prior: (2*half+1)^2 weights of the template's pixels in the sub-pixel fit (None: all 1),
        e.g. 0 on a static background the target moves over."""
        self.half = int(half)
        size = 2 * self.half + 3  # one extra pixel all round for the gradients
        ext = cv2.getRectSubPix(gray, (size, size), (float(col), float(row)), patchType=cv2.CV_32F)
        core = ext[1:-1, 1:-1]
        gx = 0.5 * (ext[1:-1, 2:] - ext[1:-1, :-2])
        gy = 0.5 * (ext[2:, 1:-1] - ext[:-2, 1:-1])
        self.image = np.ascontiguousarray(core)
        self.u8 = cv2.convertScaleAbs(core)
        ramp = np.linspace(-1.0, 1.0, 2 * self.half + 1, dtype=np.float32)
        xx, yy = np.meshgrid(ramp, ramp)
        t = core.ravel()
        # gain, offset, the two image shifts, then the illumination's gradient across the patch
        # (light times transmission: the object's contrast scales with it)
        jac = np.stack([t, np.ones(core.size, np.float32), -gx.ravel(), -gy.ravel(),
                        xx.ravel() * t, yy.ravel() * t], axis=1)
        self._jac_t = np.ascontiguousarray(jac.T, dtype=float)  # (6, n)
        self._prior = np.ones(core.size) if prior is None else np.ascontiguousarray(prior, dtype=float).ravel()
        self._jtj_inv = np.linalg.pinv((self._jac_t * self._prior) @ self._jac_t.T)  # (a flat template: rank-deficient)
        self.contrast = float(core.std())

    def match(self, gray: np.ndarray, col: float, row: float, search: int) -> tuple[float, float, float] | None:
        """(col, row, score) of the best correlation within `search` px of (col, row); None when the
        search window does not fit in the frame."""
        h, w = gray.shape
        half = self.half + int(search)
        c, r = int(round(col)), int(round(row))
        c0, r0, c1, r1 = c - half, r - half, c + half + 1, r + half + 1
        if c0 < 0 or r0 < 0 or c1 > w or r1 > h:
            return None
        res = cv2.matchTemplate(gray[r0:r1, c0:c1], self.u8, cv2.TM_CCOEFF_NORMED)
        _, score, _, (dc, dr) = cv2.minMaxLoc(res)
        return float(c0 + dc + self.half), float(r0 + dr + self.half), float(score)

    def refine(self, gray: np.ndarray, col: float, row: float, iterations: int = 8,
               tol: float = 1e-3, robust: bool = False, reweight: int = REWEIGHT) -> tuple[float, float, float] | None:
        """Sub-pixel (col, row, gain) from a start within about half a pixel; None if it wanders off.
        robust: the first `reweight` iterations reweight (Tukey) while the fit settles, then
        Gauss-Newton goes on with the last weights."""
        c, r, gain, status = kernels.template_refine(
            np.ascontiguousarray(gray), float(col), float(row), self.half, self._jac_t, self._jtj_inv,
            int(iterations), float(tol), int(reweight) if robust else 0, TUKEY_C, self._prior)
        return None if status else (float(c), float(r), float(gain))


def tukey_weights(resid: np.ndarray, c: float = TUKEY_C) -> np.ndarray:
    """Tukey biweights of residuals scaled by their robust spread: pixels that do not move with
    the template (static dust, a changing background) stop pulling the fit."""
    out = np.empty(np.size(resid))
    kernels.tukey_weights_into(np.ascontiguousarray(resid, dtype=float).ravel(), float(c), out)
    return out.reshape(np.shape(resid))
