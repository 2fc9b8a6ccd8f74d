"""Robust frame-to-keyframe warps from matched features (3x3 homogeneous, pixel coordinates).

RANSAC rejects outliers (mismatches, static dust, anything not moving with the sample), then a
least-squares fit on the inliers within 3 sigma of their own residual spread. The warp has the
freedom of the model and no more (translation; euclidean: rotation + translation; similarity adds
scale; affine), since every extra degree of freedom adds noise to points away from the centre.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

KINDS = ("translation", "euclidean", "similarity", "affine")
MODELS = {"translation": ("translation",), "euclidean": ("translation", "rotation", "rigid"),
          "similarity": ("translation", "rotation", "rigid"), "affine": ("translation", "rotation", "rigid", "affine")}


def fit(kind: str, src: np.ndarray, dst: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(3x3 warp mapping src to dst, inlier mask) or None when no warp could be fitted."""
    if len(src) < 3:
        return None
    est = cv2.estimateAffine2D if kind == "affine" else cv2.estimateAffinePartial2D
    # only RANSAC's inliers are used (the warp is solved below): no Levenberg-Marquardt refinement
    m, inliers = est(src, dst, method=cv2.RANSAC, ransacReprojThreshold=threshold, maxIters=500,
                     confidence=0.995, refineIters=0)
    if m is None or inliers is None:
        return None
    keep = inliers.ravel().astype(bool)
    n = int(keep.sum())
    if n < 3:
        return None
    src, dst = np.asarray(src, dtype=float).reshape(-1, 2), np.asarray(dst, dtype=float).reshape(-1, 2)
    warp = least_squares(kind, src[keep], dst[keep])
    # RANSAC's threshold must allow for the worst honest feature; the spread of the residuals
    # says how good the good ones are: keep those within 3 sigma of it and solve again
    resid = np.hypot(*(apply(warp, src) - dst).T)
    inside = np.sort(resid[keep])
    sigma = 1.4826 * 0.5 * float(inside[(n - 1) // 2] + inside[n // 2])  # (the median)
    tight = keep & (resid <= max(3.0 * sigma, 0.02))
    if tight.sum() >= max(3, n // 2):
        warp, keep = least_squares(kind, src[tight], dst[tight]), tight
    return warp, keep


def least_squares(kind: str, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """3x3 warp minimising the squared distances from the mapped src to dst (closed forms about
    the centroids: the translation maps centroid to centroid)."""
    src, dst = np.asarray(src, dtype=float), np.asarray(dst, dtype=float)
    cs, cd = src.sum(axis=0) / len(src), dst.sum(axis=0) / len(dst)
    if kind == "translation":
        return np.array([[1.0, 0.0, cd[0] - cs[0]], [0.0, 1.0, cd[1] - cs[1]], [0.0, 0.0, 1.0]])
    a, b = src - cs, dst - cd
    if kind == "affine":  # the linear part solves (a^T a) L^T = a^T b
        lin = np.linalg.solve(a.T @ a, a.T @ b).T
    else:
        dot = float(np.sum(a * b))
        cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
        if kind == "euclidean":  # the rotation best aligning the centred sets (2-D Kabsch)
            angle = math.atan2(cross, dot)
            c, s = math.cos(angle), math.sin(angle)
        else:  # similarity [c -s; s c]
            norm = float(np.sum(a * a))
            c, s = dot / norm, cross / norm
        lin = np.array([[c, -s], [s, c]])
    return np.array([[lin[0, 0], lin[0, 1], cd[0] - lin[0] @ cs],
                     [lin[1, 0], lin[1, 1], cd[1] - lin[1] @ cs], [0.0, 0.0, 1.0]])


def apply(warp: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) mapped by a 3x3 affine warp."""
    return np.asarray(pts, dtype=float).reshape(-1, 2) @ warp[:2, :2].T + warp[:2, 2]


def deformation(warp: np.ndarray) -> float:
    """How far the linear part is from the identity (rotation angle, log scale, shear: the largest),
    i.e. how much a square patch around a feature has changed shape."""
    (a, b), (c, d) = warp[0, :2].tolist(), warp[1, :2].tolist()
    angle = math.atan2(c - b, a + d)
    # the singular values of [[a b] [c d]] in closed form
    q, r = math.hypot((a + d) / 2, (c - b) / 2), math.hypot((a - d) / 2, (c + b) / 2)
    small, large = abs(q - r), q + r
    if small <= 0:
        return math.inf
    return max(abs(angle), abs(math.log(large)), abs(math.log(small)))
