"""Three standard OpenCV methods on the same frames, fitted to the same motion model: the
yardstick rig is measured against.

- phase correlation between frames 10 apart (cv2.phaseCorrelate with a Hann window; the whole
  frame for a translation, a 4 x 3 grid of tiles for the other models);
- GFTT corners tracked by pyramidal LK frame to frame, RANSAC (cv2.estimateAffine2D) inliers;
- cv2.findTransformECC frame to frame (translation, Euclidean or affine warp by the model).

Each gives displacements of image points between two frames; the model's velocity field is fitted
to them by least squares (estimator.models.solve) at their midpoint positions. Like rig, each is
causal: an estimate belongs to the later frame of its pair (phase correlation lags by half its
span, the frame-to-frame methods by half a frame, unsmoothed), so the same half second after each
change leaves their transients out of the score as it does rig's.
"""
from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

from estimator.models import get_model, solve

PHASE_SPAN = 10  # frames between the two images phase correlation compares
ECC_MAX_WIDTH = 400  # wider frames are aligned at half resolution

Estimates = np.ndarray  # (N, k) on the frame times, NaN where a method had no answer


def eight_bit(frames: list[np.ndarray]) -> list[np.ndarray]:
    """mono16 frames to mono8 by one stream-wide map (the depth from the first frame's brightest pixel)."""
    if frames[0].dtype == np.uint8:
        return frames
    full = 2 ** max(int(frames[0].max()).bit_length(), 8) - 1
    return [cv2.convertScaleAbs(f, alpha=255.0 / full) for f in frames]


def _plane(px: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    w, h = size
    return np.c_[px[:, 0] - (w - 1) / 2, (h - 1) / 2 - px[:, 1]]


def fit(model: str, before: np.ndarray, after: np.ndarray, dt: float, size: tuple[int, int]) -> np.ndarray:
    """Model parameters from pixel positions of the same points dt s apart (NaN if too few)."""
    m = get_model(model)
    if len(before) < m.min_points:
        return np.full(len(m.params), np.nan)
    p0, p1 = _plane(before, size), _plane(after, size)
    theta, _, ok = solve(m, (p0 + p1) / 2, (p1 - p0) / dt)
    return theta if ok else np.full(len(m.params), np.nan)


def _on_frames(t: np.ndarray, at: list[float], est: list[np.ndarray], k: int) -> Estimates:
    """Estimates made at the times `at` on the frame times t (each frame: its own or the last one)."""
    out = np.full((len(t), k), np.nan)
    if not at:
        return out
    est_a, at_a = np.array(est), np.array(at)
    for j in range(k):
        ok = np.isfinite(est_a[:, j])
        if ok.sum() >= 2:
            out[:, j] = np.interp(t, at_a[ok], est_a[ok, j])
    return out


def phase_correlation(frames: list[np.ndarray], t: np.ndarray, model: str) -> Estimates:
    frames = [f.astype(np.float32) for f in eight_bit(frames)]
    h, w = frames[0].shape
    k = len(get_model(model).params)
    tiles = [(0, 0, w, h)] if model == "translation" else [
        (c * w // 4, r * h // 3, w // 4, h // 3) for r in range(3) for c in range(4)]
    windows = {(tw, th): cv2.createHanningWindow((tw, th), cv2.CV_32F) for _, _, tw, th in tiles}
    at, est = [], []
    for i in range(PHASE_SPAN, len(frames)):
        a, b = frames[i - PHASE_SPAN], frames[i]
        before, after = [], []
        for x, y, tw, th in tiles:
            (dx, dy), response = cv2.phaseCorrelate(a[y:y + th, x:x + tw], b[y:y + th, x:x + tw], windows[(tw, th)])
            if response > 0.02:
                c = np.array([x + (tw - 1) / 2, y + (th - 1) / 2])
                before.append(c)
                after.append(c + (dx, dy))
        at.append(t[i])
        est.append(fit(model, np.array(before).reshape(-1, 2), np.array(after).reshape(-1, 2),
                       t[i] - t[i - PHASE_SPAN], (w, h)))
    return _on_frames(t, at, est, k)


def lk_ransac(frames: list[np.ndarray], t: np.ndarray, model: str) -> Estimates:
    frames = eight_bit(frames)
    h, w = frames[0].shape
    k = len(get_model(model).params)
    at, est = [], []
    for i in range(1, len(frames)):
        prev, cur = frames[i - 1], frames[i]
        corners = cv2.goodFeaturesToTrack(prev, 300, 0.01, 7, blockSize=7)
        theta = np.full(k, np.nan)
        if corners is not None and len(corners) >= 3:
            nxt, status, _ = cv2.calcOpticalFlowPyrLK(prev, cur, corners, None, winSize=(21, 21), maxLevel=3)
            ok = status.reshape(-1) == 1
            p0, p1 = corners.reshape(-1, 2)[ok], nxt.reshape(-1, 2)[ok]
            if len(p0) >= 3:
                _, inliers = cv2.estimateAffine2D(p0, p1, ransacReprojThreshold=1.0)
                if inliers is not None:
                    keep = inliers.reshape(-1) == 1
                    theta = fit(model, p0[keep], p1[keep], t[i] - t[i - 1], (w, h))
        at.append(t[i])
        est.append(theta)
    return _on_frames(t, at, est, k)


ECC_MOTION = {"translation": cv2.MOTION_TRANSLATION, "rotation": cv2.MOTION_EUCLIDEAN,
              "rigid": cv2.MOTION_EUCLIDEAN, "affine": cv2.MOTION_AFFINE}


def ecc(frames: list[np.ndarray], t: np.ndarray, model: str) -> Estimates:
    frames = eight_bit(frames)
    h, w = frames[0].shape
    half = w > ECC_MAX_WIDTH
    imgs = [(cv2.pyrDown(f) if half else f).astype(np.float32) for f in frames]
    s = 2.0 if half else 1.0
    k = len(get_model(model).params)
    grid = np.stack(np.meshgrid(np.linspace(0.1, 0.9, 5) * (w - 1), np.linspace(0.1, 0.9, 5) * (h - 1)), -1).reshape(-1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-5)
    warp = np.eye(2, 3, dtype=np.float32)
    at, est = [], []
    for i in range(1, len(imgs)):
        theta = np.full(k, np.nan)
        try:
            _, found = cv2.findTransformECC(imgs[i - 1], imgs[i], warp.copy(), ECC_MOTION[model], criteria, None, 5)
            warp = found
            m = found.astype(float).copy()
            m[:, 2] *= s  # the translation back at full resolution
            theta = fit(model, grid, grid @ m[:, :2].T + m[:, 2], t[i] - t[i - 1], (w, h))
        except cv2.error:  # no convergence: no answer for this pair; start the next from rest
            warp = np.eye(2, 3, dtype=np.float32)
        at.append(t[i])
        est.append(theta)
    return _on_frames(t, at, est, k)


PEERS: dict[str, Callable[[list[np.ndarray], np.ndarray, str], Estimates]] = {
    "phase corr": phase_correlation, "LK+RANSAC": lk_ransac, "ECC": ecc,
}
