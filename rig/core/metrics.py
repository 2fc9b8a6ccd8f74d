"""Expected vs estimated, on the same timestamps: RMSE, bias, lag and convergence time; and the
estimate's own scatter (its uncertainty), which needs no expectation."""
from __future__ import annotations

import math

import numpy as np

CONVERGED_BAND = 0.05  # |error| within 5 % of the parameter group's peak expected value
ZERO_SCALE = 1e-9  # a group whose expected values never exceed this is "expected zero": no % figures
CONVERGED_HOLD = 1.0  # ... and staying there for this long (s)
MAX_LAG = 0.5  # s, largest lag searched
SCATTER_WINDOW = 0.5  # s, the running median an estimate's scatter is measured about


def _window_frames(t: np.ndarray, window_s: float) -> int:
    """Samples (odd, at least 3) in window_s at the series' median interval."""
    dt = np.diff(t)
    step = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 1.0
    return max(3, int(round(window_s / step)) | 1)


def _running_median(t: np.ndarray, values: np.ndarray, window_s: float):
    """(times, values, their running median over window_s) of the finite values; None under 5."""
    from scipy.ndimage import median_filter

    ok = np.isfinite(values)
    if ok.sum() < 5:
        return None
    tt = np.asarray(t, dtype=float)[ok]
    v = np.asarray(values, dtype=float)[ok]
    return tt, v, median_filter(v, size=_window_frames(tt, window_s), mode="nearest")


def scatter(t: np.ndarray, values: np.ndarray, window_s: float = SCATTER_WINDOW) -> float:
    """An estimate's uncertainty, truth-free: 1.4826 x the median absolute deviation of the values
    about their running median over window_s (the noise no RMSE can go below; steps stay out)."""
    run = _running_median(t, values, window_s)
    if run is None:
        return math.nan
    dev = run[1] - run[2]
    return float(1.4826 * np.median(np.abs(dev - np.median(dev))))


TWICING_ORDER = 2  # the local polynomial the running median's residual is smoothed by (excursion)
TWICING_SPAN = 2.0  # ... over this many of the median's windows: a bump as wide as one comes back, a shorter one stays


def excursion(t: np.ndarray, values: np.ndarray, window_s: float = SCATTER_WINDOW,
              keep: np.ndarray | None = None) -> float:
    """The RMS of the values about a reference that any piecewise smooth motion could be: brief
    excursions (a spike at an exposure step, a slip) that scatter()'s median leaves out. The
    reference is the running median over window_s, which keeps a step or a ramp, plus the smooth
    part of what it leaves (Tukey's twicing: that residual's local quadratic over TWICING_SPAN
    windows), which gives back the peak of a curve the median flattens (a bump as wide as the
    window: a circle is no excursion) and leaves what lasts under half the window (what the median
    leaves out). Scaled by 1 / sqrt(1 - the quadratic's own weight on a sample), so that white noise
    reads as its RMS. keep: the samples that count (not those beside a known step of the motion,
    where an estimator's own transient is)."""
    from scipy.ndimage import correlate1d
    from scipy.signal import savgol_coeffs

    run = _running_median(t, values, window_s)
    if run is None:
        return math.nan
    tt, v, m = run
    dev = v - m
    span = int(round(TWICING_SPAN * _window_frames(tt, window_s))) | 1
    weights = savgol_coeffs(span, TWICING_ORDER)
    dev = (dev - correlate1d(dev, weights, mode="nearest")) / math.sqrt(1.0 - weights[span // 2])
    if keep is not None:
        counted = np.interp(tt, t, keep.astype(float)) > 0.5
        if not counted.any():
            return math.nan
        dev = dev[counted]
    return float(np.sqrt(np.mean(dev ** 2)))


def median_steps(t: np.ndarray, values: np.ndarray, size: float, window_s: float = SCATTER_WINDOW) -> np.ndarray:
    """Times where the values and their running median over window_s both change by over `size`
    from one sample to the next: a step of the series itself. A spike or a slip shorter than half
    the window moves the values but not the median there; a curve moves neither by a jump."""
    run = _running_median(t, values, window_s)
    if run is None:
        return np.zeros(0)
    tt, v, m = run
    return tt[1:][(np.abs(np.diff(m)) > size) & (np.abs(np.diff(v)) > size)]


def lag_drift(t: np.ndarray, values: np.ndarray, lag: float, window_s: float = SCATTER_WINDOW,
              keep: np.ndarray | None = None) -> float:
    """How far a causal estimate delayed by `lag` (s) trails its own motion, truth-free: the median
    of |m(t) - m(t - lag)| of the running median m over window_s. Zero on steps and constants (the
    median ignores the brief changes); on a circle or sine, about the error the lag alone makes."""
    run = _running_median(t, values, window_s)
    if run is None or not lag > 0:
        return math.nan
    tt, _, m = run
    later = tt >= tt[0] + lag
    if keep is not None:  # not beside a known step: a step's own transient is not a trailing motion
        later &= np.interp(tt, t, keep.astype(float)) > 0.5
    if not later.any():
        return math.nan
    return float(np.median(np.abs(m[later] - np.interp(tt[later] - lag, tt, m))))


def unit_group(param: str) -> str:
    """Parameters sharing a unit share a scale: b1/b2 in px/s, a1..a4 in 1/s, omega in rad/s."""
    return param.rstrip("0123456789")


def transient_mask(t: np.ndarray, boundaries: list[float], transient: float, warmup: float = 0.0) -> np.ndarray:
    """True where a sample counts: not within `transient` s after a segment change or the start."""
    keep = t >= warmup
    for b in boundaries:
        keep &= ~((t >= b) & (t < b + transient))
    return keep


def _lag(t: np.ndarray, expected: np.ndarray, estimated: np.ndarray, keep: np.ndarray) -> float | None:
    """Delay (s) that best aligns estimate with expectation over `keep` (which should include the
    changes: that is where a lag shows); None when the expectation is flat."""
    if keep.sum() < 10 or np.ptp(expected[keep]) < 1e-9 * max(1.0, np.max(np.abs(expected))):
        return None
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if dt <= 0:
        return None
    best, best_err = 0.0, math.inf
    for lag in np.arange(0.0, MAX_LAG + dt / 2, dt / 4):
        shifted = np.interp(t[keep] + lag, t, estimated)
        valid = t[keep] + lag <= t[-1]
        if valid.sum() < 10:
            break
        err = float(np.mean((shifted[valid] - expected[keep][valid]) ** 2))
        if err < best_err - 1e-15:
            best, best_err = float(lag), err
    return best


def _aligned_rmse(t: np.ndarray, expected: np.ndarray, estimated: np.ndarray, keep: np.ndarray,
                  lag: float | None) -> float:
    """RMSE once the estimate is shifted back by its lag: accuracy apart from delay. Only samples
    counted at both t and t + lag enter, so a shifted step transient does not."""
    if not lag:
        sel = (estimated - expected)[keep]
        return float(np.sqrt(np.mean(sel**2))) if sel.size else math.nan
    valid = keep & (t + lag <= t[-1]) & (np.interp(t + lag, t, keep.astype(float)) > 0.999)
    shifted = np.interp(t[valid] + lag, t, estimated)
    return float(np.sqrt(np.mean((shifted - expected[valid]) ** 2))) if valid.any() else math.nan


def _converged(t: np.ndarray, expected: np.ndarray, err: np.ndarray, tol: float) -> float | None:
    """Seconds from the onset of motion (the expectation first leaving its initial value by more
    than tol; the first sample if it starts moving) until |err| <= tol for CONVERGED_HOLD s while
    the parameter is still moving (|expected| > tol somewhere in that window). None if it never
    does: a lagging estimate of a sine does not "converge" once the motion has stopped."""
    if t.size == 0:
        return None
    moved = np.nonzero(np.abs(expected - expected[0]) > tol)[0]
    if abs(expected[0]) <= tol and moved.size == 0:
        return None  # never moves: nothing to converge to
    onset_i = 0 if abs(expected[0]) > tol else int(moved[0])
    ok = np.abs(err) <= tol
    ok[:onset_i] = False
    for i in np.nonzero(ok)[0]:
        window = (t >= t[i]) & (t <= t[i] + CONVERGED_HOLD)
        if np.all(ok[window]) and np.any(np.abs(expected[window]) > tol):
            return float(t[i] - t[onset_i])
    return None


def compare(t: np.ndarray, expected: np.ndarray, estimated: np.ndarray, params: tuple[str, ...],
            keep: np.ndarray) -> dict[str, dict]:
    """Per-parameter metrics over the samples in `keep` (finite estimates only)."""
    finite = np.all(np.isfinite(estimated), axis=1) & np.all(np.isfinite(expected), axis=1)
    keep = keep & finite
    scales: dict[str, float] = {}
    for j, p in enumerate(params):
        g = unit_group(p)
        peak = float(np.max(np.abs(expected[finite, j]))) if finite.any() else 0.0
        scales[g] = max(scales.get(g, 0.0), peak)
    out: dict[str, dict] = {}
    for j, p in enumerate(params):
        err = estimated[:, j] - expected[:, j]
        scale = scales[unit_group(p)]
        if scale <= ZERO_SCALE:
            scale = 0.0
        sel = err[keep]
        rmse = float(np.sqrt(np.mean(sel**2))) if sel.size else math.nan
        moving = scale > 0 and np.ptp(expected[finite, j]) > 0.01 * scale  # a flat expectation has no lag
        lag = _lag(t, expected[:, j], np.where(finite, estimated[:, j], 0.0), finite) if moving else None
        tol = CONVERGED_BAND * scale if scale > 0 else CONVERGED_BAND
        out[p] = {
            "rmse": rmse,
            "bias": float(np.mean(sel)) if sel.size else math.nan,
            "rmse_pct": 100.0 * rmse / scale if scale > 0 else None,
            "lag_s": lag,
            "rmse_aligned": _aligned_rmse(t, expected[:, j], estimated[:, j], keep, lag),
            "converged_s": _converged(t[finite], expected[finite, j], err[finite], tol),
            "scale": scale,
            "samples": int(sel.size),
            "uncertainty": scatter(t[keep], estimated[keep, j]),
        }
    return out


def score(t: np.ndarray, expected: np.ndarray, estimated: np.ndarray, params: tuple[str, ...],
          segments: list[tuple[str, float, float]], transient: float, duration: float | None) -> dict[str, dict]:
    """compare() over a run in profile time: segment-change transients and the tail left out."""
    return compare(t, expected, estimated, tuple(params), scored_times(t, segments, transient, duration))


def scored_times(t: np.ndarray, segments: list[tuple[str, float, float]], transient: float,
                 duration: float | None) -> np.ndarray:
    """The samples score() counts (profile time t): outside the transients after segment changes,
    within the profile."""
    keep = transient_mask(t, [start for _, start, _ in segments], transient)
    if duration is not None:
        keep &= t <= duration
    return keep


def effective_lag(metrics: dict[str, dict], param: str) -> float:
    """A parameter's lag; for one whose expectation is flat (no lag of its own) the lag of the
    same estimator on the parameters that move, which is the same filter; 0 if none moves."""
    own = metrics[param]["lag_s"]
    if own is not None:
        return own
    return max((m["lag_s"] for m in metrics.values() if m["lag_s"] is not None), default=0.0)


def best_within_lag(sweep: list[tuple[object, dict]], param: str, budget: float) -> tuple[object, dict] | None:
    """The knob value whose RMSE of `param` is lowest among those lagging at most `budget` s (see
    effective_lag; half a millisecond of slack for rounding): the estimator allowed that much lag."""
    fits = [(value, m[param]) for value, m in sweep
            if param in m and math.isfinite(m[param]["rmse"]) and effective_lag(m, param) <= budget + 5e-4]
    return min(fits, key=lambda vm: vm[1]["rmse"], default=None)
