"""Sub-pixel exact affine warping of a sample image (bilinear, float weights).

cv2.warpAffine and cv2.remap quantise the source coordinates to 1/32 px, so a slowly translated
image moves in steps; tracker tests at a hundredth of a pixel need the motion the pose says. The
sample is taken to be the bilinear interpolant of its pixels (reflected at its edges), sampled at
each camera pixel centre: exact by construction.
"""
from __future__ import annotations

import numpy as np


def _reflect(i: np.ndarray, n: int) -> np.ndarray:
    """Indices reflected into 0..n-1 without repeating the edge (OpenCV's BORDER_REFLECT_101)."""
    if n == 1:
        return np.zeros_like(i)
    period = 2 * (n - 1)
    m = np.mod(i, period)
    return np.where(m >= n, period - m, m)


def warp_affine_exact(src: np.ndarray, matrix: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """float32 (h, w) = src sampled at matrix^-1 (col, row, 1) for every output pixel.

    matrix (2, 3) maps source pixel (col, row) to output pixel (col, row), as cv2.warpAffine's M.
    """
    w, h = size
    m = np.vstack([np.asarray(matrix, dtype=float).reshape(2, 3), [0.0, 0.0, 1.0]])
    inv = np.linalg.inv(m)
    cols = np.arange(w, dtype=float)
    rows = np.arange(h, dtype=float)[:, None]
    sx = inv[0, 0] * cols + inv[0, 1] * rows + inv[0, 2]
    sy = inv[1, 0] * cols + inv[1, 1] * rows + inv[1, 2]
    x0, y0 = np.floor(sx), np.floor(sy)
    fx, fy = (sx - x0).astype(np.float32), (sy - y0).astype(np.float32)
    sh, sw = src.shape
    xi0, yi0 = x0.astype(np.int64), y0.astype(np.int64)
    xa, xb = _reflect(xi0, sw), _reflect(xi0 + 1, sw)
    ya, yb = _reflect(yi0, sh), _reflect(yi0 + 1, sh)
    s = np.asarray(src, dtype=np.float32)
    top = s[ya, xa] * (1 - fx) + s[ya, xb] * fx
    bottom = s[yb, xa] * (1 - fx) + s[yb, xb] * fx
    return top * (1 - fy) + bottom * fy
