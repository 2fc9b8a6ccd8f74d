"""The thesis's sliding mode observer with equivalent control (chapter 4, appendix A).

Per frame the compiled loop (kernels.observer_frame) runs `substeps` sub-steps of length
h = (t_k - t_{k-1}) / substeps from the actual timestamps (a dropped frame makes a longer step):
interpolator -> observer with switching control -> low-pass u_eq (tau_c) -> least squares
u_eq = Phi(x_int) theta (conditioning checked; held when ill-conditioned) -> low-pass (tau_p).

Defaults are the thesis simulation's (tau_c 1 ms, tau_p 10 ms, 200 sub-steps, wn 50, zeta 1,
bias 0.001; M = 40), with two deliberate departures:
- boxcar = True: the output is averaged over the last frame period. Sampled once per frame the
  filtered estimate carries the interpolator's frame-rate ripple at a fixed phase, which shows up
  as a bias; averaging removes most of it for about half a frame more lag (docs/findings.md).
  boxcar = False gives the thesis's plain sampled output.
- The appendix code overwrites u_prev before its Tustin filter (so u_eq = u); the filter here is
  the intended one.
The interpolator is driven by the latest frame's points (a step each frame, as in the appendix).
With dropped frames that step input lets the interpolator catch up during the longer period, so
the frame-averaged speed swings around every drop; ramp = True drives it instead by a ramp from
the previous frame's points to the latest (the thesis's "linear interpolation block"), which
removes both that and the frame-rate ripple for about the same lag (docs/findings.md).
M must exceed the fastest tracked point's image speed (px/s) or the observer cannot follow: that
is detected (|sigma| beyond lost_ratio * M * h for lost_frames frames in a row) and flagged
SLIDING_LOST. With the combined control (D > 0) the linear term can carry the rest of the speed
(see _band). The initial state is the appendix's: observer at the first measurement + bias.
"""
from __future__ import annotations

import numpy as np

from estimator import kernels
from estimator.base import BaseEstimator, require
from estimator.flags import ILL_CONDITIONED, SLIDING_LOST, WARMING_UP
from estimator.models import DEFAULT_COND_MAX

COMMON = {
    "tau_c": 0.001,  # s, equivalent-control low-pass (0 = none)
    "tau_p": 0.01,  # s, output low-pass (0 = none)
    "substeps": 200,  # sub-steps per frame period
    "wn": 50.0,  # rad/s, interpolator natural frequency
    "zeta": 1.0,  # interpolator damping
    "bias": 0.001,  # px, initial observer offset from the first measurement (appendix)
    "cond_max": DEFAULT_COND_MAX,  # regressor condition number above which theta is held
    "boxcar": True,  # average the output over the last frame period (see module docstring)
    "ramp": False,  # drive the interpolator by a ramp from the previous frame's points, not a step
    "lost_ratio": 10.0,  # sliding band, in units of the ideal chattering amplitude
    "lost_frames": 3,  # consecutive frames outside the band before SLIDING_LOST
}


class SlidingModeObserver(BaseEstimator):
    """First-order sliding mode observer: u = M sgn(sigma) + D sigma (D = 0: pure switching)."""

    name = "smo"
    DEFAULTS = {"M": 40.0, "D": 0.0, **COMMON}
    ALIASES = {"gain": "M", "rho": "M"}  # the switching gain, by the names papers give it
    KNOB = ("tau_p", (0.005, 0.01, 0.02, 0.05, 0.1, 0.2))
    DERIVED = {"M": "gain"}  # below the fastest mark's image speed the sliding mode is lost

    NON_NEGATIVE = ("tau_c", "tau_p", "bias", "D")
    POSITIVE = ("M", "wn", "zeta", "cond_max", "lost_ratio")
    # the compiled frame loop runs substeps steps: capped, so one frame (and Ctrl-C's wait) stays short
    RANGES = {"substeps": (1, 10_000), "tau_c": (0.0, 10.0), "tau_p": (0.0, 10.0), "lost_frames": (1, 100_000)}

    def _check_settings(self) -> None:
        s = self.settings
        for key in self.NON_NEGATIVE:
            require(s[key] >= 0, self.name, key, ">= 0", s[key])
        for key in self.POSITIVE:
            require(s[key] > 0, self.name, key, "> 0", s[key])
        for key in ("substeps", "lost_frames"):
            require(s[key] >= 1, self.name, key, ">= 1", s[key])

    def _gains(self) -> tuple[bool, float, float]:
        """(super-twisting?, g1, g2) for kernels.observer_frame."""
        return False, self.settings["M"], self.settings["D"]

    def _band(self, h: float) -> float:
        """|sigma| expected while sliding; far beyond it means the sliding mode is lost.

        Switching alone chatters within ~M h. With D > 0 the linear term may carry the speed
        the switching gain lacks, from a boundary layer |sigma| = (speed - M) / D: that is
        still tracking, so the layer is allowed for (speed from the observer's own u_eq).
        """
        s = self.settings
        layer = max(float(np.max(np.abs(self._ueq))) - s["M"], 0.0) / s["D"] if s["D"] > 0 else 0.0
        return s["lost_ratio"] * (s["M"] * h + layer)

    def _start(self, flat: np.ndarray) -> tuple[str, ...]:
        """Observer on the measurement + bias, already moving as the held output says."""
        s, k = self.settings, len(self.model.params)
        self._theta, self._theta_f = self._out.copy(), self._out.copy()
        vel = self.model.regressor(flat.reshape(-1, 2)) @ self._out
        self._z, self._v, self._meas_prev = flat.copy(), vel.copy(), flat
        self._xhat = flat + s["bias"]
        self._w, self._u_prev, self._ueq = vel.copy(), vel.copy(), vel.copy()
        self._scratch = (np.empty((flat.size, k)), np.empty((k, k)), np.empty((k, k)), np.empty(k), np.empty(k))
        self._elapsed, self._reached, self._outside = 0.0, False, 0
        self._settle = 4.0 * (2.0 * s["zeta"] / s["wn"] + s["tau_c"] + s["tau_p"])
        return (WARMING_UP,)

    def _step(self, dt: float, flat: np.ndarray) -> tuple[str, ...]:
        s = self.settings
        n_sub = s["substeps"]
        h = dt / n_sub
        twisting, g1, g2 = self._gains()
        sigma_max, n_ill = kernels.observer_frame(
            flat, self._meas_prev, s["ramp"], h, n_sub, self.model.basis, twisting, g1, g2, s["tau_c"],
            s["tau_p"], s["wn"], s["zeta"], s["cond_max"], s["boxcar"], self._z, self._v, self._xhat, self._w,
            self._u_prev, self._ueq, self._theta, self._theta_f, self._out, *self._scratch)
        self._meas_prev = flat
        self._elapsed += dt
        outside = sigma_max > self._band(h)
        self._outside = self._outside + 1 if outside else 0
        self._reached = self._reached or not outside
        flags = []
        if not self._reached or self._elapsed < self._settle:
            flags.append(WARMING_UP)
        if n_ill:
            flags.append(ILL_CONDITIONED)
        if self._outside >= s["lost_frames"]:
            flags.append(SLIDING_LOST)
        return tuple(flags)
