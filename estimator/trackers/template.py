"""A grey-level template located to a fraction of a pixel: correlation peak, then Gauss-Newton.

The integer position comes from normalised cross-correlation in a search window. The sub-pixel
part solves patch = gain * template(x - d) + offset by Gauss-Newton on the template's gradients
(fixed, so the normal equations are inverted once), sampling the frame with cv2.getRectSubPix,
whose bilinear weights are exact floats. Gain and offset make it indifferent to the illumination
gradient the object moves through. (cv2.findTransformECC and cv2.remap interpolate on a 1/32 px
grid, which shows up as a staircase in slow motion.)
"""
from __future__ import annotations

import cv2
import numpy as np


REWEIGHT = 3  # robust fit: iterations that recompute the weights


class Template:
    """A (2*half+1)^2 template cut from a frame at a (possibly fractional) pixel position."""

    def __init__(self, gray: np.ndarray, col: float, row: float, half: int):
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
        self._jac = jac
        self._solve = np.linalg.pinv(jac.astype(float)).astype(np.float32)  # (4, n)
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
               tol: float = 1e-3, robust: bool = False) -> tuple[float, float, float] | None:
        """Sub-pixel (col, row, gain) from a start within about half a pixel; None if it wanders off."""
        size = 2 * self.half + 1
        c, r = float(col), float(row)
        gain = 1.0
        solve = self._solve
        for i in range(iterations):
            patch = cv2.getRectSubPix(gray, (size, size), (c, r), patchType=cv2.CV_32F).ravel()
            x = solve @ patch
            gain, _, u, v = x[:4]
            if robust and i < REWEIGHT:  # reweight while the fit settles, then Gauss-Newton as is
                jw = self._jac * tukey_weights(patch - self._jac @ x)[:, None]
                solve = np.linalg.inv((jw.T @ self._jac).astype(float)).astype(np.float32) @ jw.T
            if not gain > 0.2:
                return None
            dc, dr = u / gain, v / gain
            c, r = c + dc, r + dr
            if abs(c - col) > 2 or abs(r - row) > 2:
                return None
            if dc * dc + dr * dr < tol * tol:
                break
        return c, r, float(gain)


def tukey_weights(resid: np.ndarray, c: float = 4.685) -> np.ndarray:
    """Tukey biweights of residuals scaled by their robust spread: pixels that do not move with
    the template (static dust, a changing background) stop pulling the fit."""
    sigma = 1.4826 * float(np.median(np.abs(resid[::3]))) + 1e-3  # (a third of the pixels: plenty for a spread)
    z = resid / (c * sigma)
    return np.where(np.abs(z) < 1, (1 - z * z) ** 2, 0.0).astype(np.float32)
