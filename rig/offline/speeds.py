"""How fast the tracked points move, robust to the frames a tracker gets wrong.

A foreign log has no profile to size the SMO's switching gain from, only its track; a raw high
percentile of frame-to-frame speeds is set by the worst frames (a re-lock that jumps, a mismatch,
a lost point found again elsewhere) rather than by the motion. Here speeds count only between
consecutive frames tracked in one lock, and a running median over a few frames removes what is
left of single-frame jumps, so the result follows the motion.
"""
from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

CLEAN = ("locked",)  # statuses whose points continue the frame before's
WINDOW = 5  # frames in the running median


def robust_speed(t: np.ndarray, points: np.ndarray, statuses: Sequence[str] = (), window: int = WINDOW) -> float:
    """The fastest point's speed (px/s) over the track: frame-to-frame speeds within one lock,
    median-filtered over `window` frames, the largest over points and time; 0 when none."""
    t = np.asarray(t, dtype=float)
    pts = np.asarray(points, dtype=float)
    if len(t) < 2:
        return 0.0
    dt = np.diff(t)
    speed = np.linalg.norm(np.diff(pts, axis=0), axis=2) / np.where(dt > 0, dt, np.nan)[:, None]
    if len(statuses) == len(t):
        ok = np.array([s in CLEAN for s in statuses[1:]])  # the later frame continues the earlier one
        speed[~ok] = np.nan
    if len(speed) >= window:
        pad = np.pad(speed, ((window // 2, window - 1 - window // 2), (0, 0)), constant_values=np.nan)
        windows = np.lib.stride_tricks.sliding_window_view(pad, window, axis=0)  # (N-1, M, window)
        enough = np.sum(np.isfinite(windows), axis=2) > window // 2  # a majority of real speeds
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows
            speed = np.where(enough, np.nanmedian(windows, axis=2), np.nan)
    finite = speed[np.isfinite(speed)]
    return float(finite.max()) if finite.size else 0.0
