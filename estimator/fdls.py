"""Finite-difference least squares: the baseline with the least lag (half a frame).

Velocity = chord (p_k - p_{k-1}) / (t_k - t_{k-1}), fitted with the regressor at the chord
MIDPOINT, where the chord velocity is second-order accurate (at an endpoint the rotation term
biases b; docs/findings.md).
"""
from __future__ import annotations

import numpy as np

from estimator.base import BaseEstimator, require
from estimator.flags import ILL_CONDITIONED, WARMING_UP
from estimator.models import DEFAULT_COND_MAX, solve


class FiniteDifference(BaseEstimator):
    name = "fdls"
    DEFAULTS = {"cond_max": DEFAULT_COND_MAX}  # regressor condition number above which theta is held

    def _check_settings(self) -> None:
        require(self.settings["cond_max"] > 0, self.name, "cond_max", "> 0", self.settings["cond_max"])

    def _start(self, flat: np.ndarray) -> tuple[str, ...]:
        self._prev = flat
        return (WARMING_UP,)

    def _step(self, dt: float, flat: np.ndarray) -> tuple[str, ...]:
        mid = (0.5 * (flat + self._prev)).reshape(-1, 2)
        vel = (flat - self._prev) / dt
        self._prev = flat
        self._out, _, ok = solve(self.model, mid, vel, cond_max=self.settings["cond_max"], fallback=self._out)
        return () if ok else (ILL_CONDITIONED,)
