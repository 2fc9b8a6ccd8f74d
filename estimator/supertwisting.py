"""Super-twisting variant of the thesis observer (same compiled loop, second-order sliding mode).

u = k1 sqrt(L) sqrt|sigma| sgn(sigma) + w, dw/dt = k2 L sgn(sigma) (Levant's gains for a
disturbance-derivative bound L). u is continuous and converges to the equivalent control itself,
so no u_eq filter is needed (tau_c = 0). L must bound the interpolated points' acceleration;
each new frame kicks it by about wn^2 times the inter-frame step, hence the large default
(docs/findings.md).
"""
from __future__ import annotations

import math

from estimator.smo import COMMON, SlidingModeObserver


class SuperTwistingObserver(SlidingModeObserver):
    name = "stsmo"
    DEFAULTS = {"L": 5000.0, "k1": 1.5, "k2": 1.1, **COMMON, "tau_c": 0.0}
    DERIVED: dict[str, str] = {}
    NON_NEGATIVE = ("tau_c", "tau_p", "bias")
    POSITIVE = ("L", "k1", "k2", "wn", "zeta", "cond_max", "lost_ratio")

    def _gains(self) -> tuple[bool, float, float]:
        s = self.settings
        return True, s["k1"] * math.sqrt(s["L"]), s["k2"] * s["L"]

    def _band(self, h: float) -> float:
        # Second-order sliding keeps |sigma| ~ L h^2; allow the frame kicks a generous margin.
        return self.settings["lost_ratio"] * self.settings["L"] * h * h
