"""Expected vs estimated, on the same timestamps: RMSE, bias, lag and convergence time."""
from __future__ import annotations

import math

import numpy as np

CONVERGED_BAND = 0.05  # |error| within 5 % of the parameter group's peak expected value
CONVERGED_HOLD = 1.0  # ... and staying there for this long (s)
MAX_LAG = 0.5  # s, largest lag searched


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


def _converged(t: np.ndarray, expected: np.ndarray, err: np.ndarray, tol: float) -> float | None:
    """Seconds from the onset of motion (the expectation first leaving its initial value by more
    than tol; the first sample if it starts moving) until |err| <= tol for CONVERGED_HOLD s."""
    if t.size == 0:
        return None
    moved = np.nonzero(np.abs(expected - expected[0]) > tol)[0]
    onset_i = 0 if abs(expected[0]) > tol or moved.size == 0 else int(moved[0])
    ok = np.abs(err) <= tol
    ok[:onset_i] = False
    for i in np.nonzero(ok)[0]:
        window = (t >= t[i]) & (t <= t[i] + CONVERGED_HOLD)
        if np.all(ok[window]):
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
        sel = err[keep]
        rmse = float(np.sqrt(np.mean(sel**2))) if sel.size else math.nan
        tol = CONVERGED_BAND * scale if scale > 0 else 1e-9
        out[p] = {
            "rmse": rmse,
            "bias": float(np.mean(sel)) if sel.size else math.nan,
            "rmse_pct": 100.0 * rmse / scale if scale > 0 else None,
            "lag_s": _lag(t, expected[:, j], np.where(finite, estimated[:, j], 0.0), finite),
            "converged_s": _converged(t[finite], expected[finite, j], err[finite], tol),
            "scale": scale,
            "samples": int(sel.size),
        }
    return out
