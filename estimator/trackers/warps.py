"""Robust frame-to-keyframe warps from matched features (3x3 homogeneous, pixel coordinates).

RANSAC rejects outliers (mismatches, static dust, anything not moving with the sample), then
OpenCV refines on the inliers (Levenberg-Marquardt). A similarity (rotation, scale, translation)
serves translation, rotation and rigid motion; an affine warp also serves the affine model.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

KINDS = ("similarity", "affine")


def fit(kind: str, src: np.ndarray, dst: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(3x3 warp mapping src to dst, inlier mask) or None when no warp could be fitted."""
    if len(src) < 3:
        return None
    est = cv2.estimateAffinePartial2D if kind == "similarity" else cv2.estimateAffine2D
    m, inliers = est(src, dst, method=cv2.RANSAC, ransacReprojThreshold=threshold, maxIters=500,
                     confidence=0.995, refineIters=20)
    if m is None or inliers is None:
        return None
    return np.vstack([m, [0.0, 0.0, 1.0]]), inliers.ravel().astype(bool)


def apply(warp: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) mapped by a 3x3 affine warp."""
    return np.asarray(pts, dtype=float).reshape(-1, 2) @ warp[:2, :2].T + warp[:2, 2]


def deformation(warp: np.ndarray) -> float:
    """How far the linear part is from the identity (rotation angle, log scale, shear: the largest),
    i.e. how much a square patch around a feature has changed shape."""
    a = warp[:2, :2]
    angle = math.atan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1])
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[-1] <= 0:
        return math.inf
    return max(abs(angle), abs(math.log(sv[0])), abs(math.log(sv[-1])))
