"""Extended Kalman filter on the motion model: state = points + params, params a random walk.

The prediction integrates dp/dt = Phi(p) theta exactly enough (RK4, `substeps` per frame) with
an analytic Jacobian (kernels.ekf_frame), so a frame costs far less than with a numeric
Jacobian (docs/findings.md). `q` (param variance growth per second) is the knob trading lag for noise
(larger q: less lag, more noise; docs/findings.md). Frames without points are
simply not measured: the next one predicts across the gap. Ill-conditioned point geometry (see
models.solve) holds the output, as for the other estimators, while the filter runs on.
"""
from __future__ import annotations

import numpy as np

from estimator import kernels
from estimator.base import BaseEstimator, require
from estimator.flags import ILL_CONDITIONED, WARMING_UP
from estimator.models import DEFAULT_COND_MAX, solve


class MotionKalman(BaseEstimator):
    name = "kalman"
    KNOB = ("q", (0.001, 0.01, 0.1, 1.0, 10.0, 100.0))
    DERIVED = {"q": "random_walk"}  # the expected motion's quadratic variation per second
    DEFAULTS = {
        "q": 0.1,  # param random-walk intensity ((unit/s)^2 per s)
        "q_points": 0.01,  # point process noise (px^2 per s): model mismatch
        "r": 0.01,  # measurement variance (px^2): feature noise
        "p0": 100.0,  # initial param variance
        "substeps": 4,  # RK4 steps per frame period in the prediction
        "cond_max": DEFAULT_COND_MAX,  # regressor condition number above which the output is held
    }
    restart_after_gap = False
    RANGES = {"substeps": (1, 10_000)}  # RK4 steps a frame in compiled code: capped, so a frame stays short

    def _check_settings(self) -> None:
        s = self.settings
        for key in ("q", "q_points"):
            require(s[key] >= 0, self.name, key, ">= 0", s[key])
        for key in ("r", "p0", "cond_max"):
            require(s[key] > 0, self.name, key, "> 0", s[key])
        require(s["substeps"] >= 1, self.name, "substeps", ">= 1", s["substeps"])

    def _start(self, flat: np.ndarray) -> tuple[str, ...]:
        s, n2 = self.settings, flat.size
        self._x = np.concatenate([flat, self._out])
        self._p = np.diag(np.r_[np.full(n2, s["r"]), np.full(len(self._out), s["p0"])])
        return (WARMING_UP,)

    def _step(self, dt: float, flat: np.ndarray) -> tuple[str, ...]:
        s, n2 = self.settings, flat.size
        kernels.ekf_frame(self._x, self._p, flat, dt, s["substeps"], self.model.basis, s["q"], s["q_points"], s["r"])
        # Conditioning of the measured geometry (the velocities do not matter), as for the others.
        _, _, ok = solve(self.model, flat.reshape(-1, 2), np.zeros(n2), cond_max=s["cond_max"])
        if not ok:
            return (ILL_CONDITIONED,)
        self._out = self._x[n2:].copy()
        return ()
