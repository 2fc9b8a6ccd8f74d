"""The y limits a parameter's curve is drawn in: one rule for the PNG plots (rig.report.plots) and
the video export (rig.api.video_export)."""
from __future__ import annotations

import numpy as np

from rig.report.tables import unit_of


def unit_peaks(params: list[str] | tuple[str, ...], expected: np.ndarray) -> dict[str, float]:
    """The largest |expected| value per unit (expected: (N, k), a column per parameter), so a
    parameter held at 0 is drawn on the scale of its moving siblings."""
    peaks: dict[str, float] = {}
    for j, p in enumerate(params):
        values = np.abs(expected[:, j][np.isfinite(expected[:, j])])
        peaks[unit_of(p)] = max(peaks.get(unit_of(p), 0.0), float(values.max()) if values.size else 0.0)
    return peaks


def limits(expected: np.ndarray, peak: float) -> tuple[float, float]:
    """The expected values' span padded (by half the span, a quarter of the largest value or of the
    unit's peak), so the estimator's start-up transient does not flatten the plot."""
    lo, hi = float(np.nanmin(expected)), float(np.nanmax(expected))
    pad = max(0.5 * (hi - lo), 0.25 * max(abs(lo), abs(hi)), 0.25 * peak, 1e-3)
    return lo - pad, hi + pad
