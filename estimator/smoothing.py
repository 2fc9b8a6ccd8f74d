"""Zero-lag smoothing of a causal estimate, for offline re-analysis only.

A causal estimator delays what it sees by its filter (the SMO's tau_p, the Kalman's q). Run the
same estimator once forward and once over the time-reversed frames, where the same delay becomes
a lead; take each back by the estimator's delay (its group delay, known from its settings) and
average the two. What the delay does not describe exactly (a filter is not a pure delay) has
opposite signs in the two runs and cancels to first order, and their noise averages down; the
price is using frames after each instant, which a run cannot. Velocities of the reversed run
are negated (time runs the other way).
"""
from __future__ import annotations

import numpy as np

from ground.errors import SettingError

SMOOTHERS = ("causal", "zero-lag")


def reversed_times(t: np.ndarray) -> np.ndarray:
    """Times of the frames in reverse order, increasing, starting where t starts."""
    t = np.asarray(t, dtype=float)
    return t[0] + (t[-1] - t[::-1])


def forward_backward(t: np.ndarray, forward: np.ndarray, backward: np.ndarray, delay: float) -> np.ndarray:
    """The zero-lag estimate (N, k) at frame times t from the forward run's and the reversed run's
    (both (N, k), the reversed one in its own frame order), each taken back by `delay` (s)."""
    t = np.asarray(t, dtype=float)
    fwd = np.asarray(forward, dtype=float).reshape(len(t), -1)
    bwd = -np.asarray(backward, dtype=float).reshape(len(t), -1)[::-1]
    out = np.empty_like(fwd)
    for j in range(fwd.shape[1]):
        out[:, j] = 0.5 * (_shifted(t, fwd[:, j], delay) + _shifted(t, bwd[:, j], -delay))
    return out


def _shifted(t: np.ndarray, values: np.ndarray, by: float) -> np.ndarray:
    """values(t + by), linear between frames, held at the ends; NaN frames left out."""
    ok = np.isfinite(values)
    if ok.sum() < 2:
        return values.copy()
    return np.interp(t + by, t[ok], values[ok])


def check_smoother(name: str) -> str:
    if name not in SMOOTHERS:
        raise SettingError(f"unknown smoother '{name}' (known: {', '.join(SMOOTHERS)})")
    return name
