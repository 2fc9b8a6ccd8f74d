"""Zero-lag smoothing of a causal estimate, for offline re-analysis only.

A causal estimator delays what it sees by its filter (the SMO's tau_p, the Kalman's q). Run the
same estimator once forward and once over the time-reversed frames, where the same delay becomes
a lead, and average the two: the phases cancel and the lag goes to about zero, at the price of
using frames after each instant, which a run cannot. Velocities of the reversed run are negated
(time runs the other way).
"""
from __future__ import annotations

import numpy as np

SMOOTHERS = ("causal", "zero-lag")


def reversed_times(t: np.ndarray) -> np.ndarray:
    """Times of the frames in reverse order, increasing, starting where t starts."""
    t = np.asarray(t, dtype=float)
    return t[0] + (t[-1] - t[::-1])


def forward_backward(forward: np.ndarray, backward: np.ndarray) -> np.ndarray:
    """The zero-lag estimate (N, k) from the forward run's and the reversed run's (both (N, k), the
    reversed one in its own frame order)."""
    return 0.5 * (np.asarray(forward, dtype=float) - np.asarray(backward, dtype=float)[::-1])


def check_smoother(name: str) -> str:
    if name not in SMOOTHERS:
        raise ValueError(f"unknown smoother '{name}' (known: {', '.join(SMOOTHERS)})")
    return name
