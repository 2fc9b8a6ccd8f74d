"""An estimator's delay from its settings alone, for a verdict without expectations.

With expected values the lag is measured (rig.core.metrics). Without, the estimator is asked
what it would do: the same estimator with the same settings is fed points whose velocity ramps
up at a constant rate, and the delay is how far its estimate trails the ramp at the end: the
group delay a slowly varying motion sees, whatever the filter inside.
"""
from __future__ import annotations

import numpy as np

from estimator import photometric
from estimator.models import get_model
from estimator.registry import make_estimator

RAMP_S = 3.0  # s of ramp (after REST_S at rest) before the delay is read
REST_S = 0.5
SPEED_PX_S = 4.0  # the points' top speed, well under any sensible switching gain
_GRID = np.array([[-60.0, -40.0], [60.0, -40.0], [60.0, 40.0], [-60.0, 40.0], [0.0, 10.0]])


def settings_delay(name: str, model: str, settings: dict, fps: float, n_points: int | None = None) -> float | None:
    """The delay (s) of estimator `name` with `settings` on `model` at `fps` frames/s; None when the
    model's first parameter moves no point (or the estimator does not follow the ramp)."""
    m = get_model(model)
    points0 = _GRID[:max(m.min_points, min(n_points or len(_GRID), len(_GRID)))]
    unit = np.zeros(len(m.params))
    unit[0] = 1.0
    speed = float(np.max(np.hypot(*m.velocities(points0, unit).T)))
    if speed <= 0:
        return None
    rate = SPEED_PX_S / speed / RAMP_S  # param per s^2
    est = make_estimator(name, model, **settings)
    dt = 1.0 / fps
    pts, out = points0.copy(), None
    times = np.array([0.0, dt])
    for i in range(int(round((REST_S + RAMP_S) * fps)) + 1):
        t = i * dt
        out = est.update(t, pts, i).params[m.params[0]]
        value = rate * max(t + 0.5 * dt - REST_S, 0.0)  # the mean over the next frame interval
        pts = photometric.predict(m, times, (unit * value)[None, :], pts, 0, 1)
    truth = rate * (REST_S + RAMP_S - REST_S)
    delay = (truth - out) / rate
    return float(delay) if np.isfinite(delay) and -dt < delay < RAMP_S / 2 else None


def result_lag(metrics: dict[str, dict], estimator: str, model: str, settings: dict,
               fps: float | None) -> tuple[float | None, str]:
    """(lag s, "measured" | "settings") of one result: the metrics' lag where the expectations
    move, else settings_delay (None, "" when neither can say)."""
    measured = [m["lag_s"] for m in metrics.values() if m.get("lag_s") is not None]
    if measured:
        return float(max(measured)), "measured"
    if not fps:
        return None, ""
    delay = settings_delay(estimator, model, settings, fps)
    return (delay, "settings") if delay is not None else (None, "")
