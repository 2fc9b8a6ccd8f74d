"""Expected against estimated motion, frame by frame on profile time: one shape for a run and a
re-analysis, so `rig run`, `rig analyze` and `rig report` score and plot it the same way."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.core.metrics import score, scored_times


@dataclass
class MotionSeries:
    """One estimator's output over one run, with what scoring needs."""

    t: np.ndarray  # s since the profile started
    params: tuple[str, ...]
    estimated: np.ndarray  # (N, k)
    expected: np.ndarray | None  # (N, k); None for a log without expectations
    points: np.ndarray  # (N, M, 2) tracked image-plane px
    segments: list[tuple[str, float, float]]
    transient: float  # s after each segment change left out of the scores
    duration: float | None  # s of profile; samples after it are not scored
    reference: np.ndarray | None = None  # (N, M, 2) where the command says the marks are

    def metrics(self) -> dict[str, dict]:
        """RMSE, bias, lag, convergence per parameter (rig.core.metrics.score); {} without expectations."""
        if self.expected is None:
            return {}
        return score(self.t, self.expected, self.estimated, tuple(self.params), self.segments, self.transient,
                     self.duration)

    def scored(self) -> np.ndarray:
        """The samples the metrics count: outside the transients, within the profile, both finite."""
        keep = scored_times(self.t, self.segments, self.transient, self.duration)
        keep &= np.all(np.isfinite(self.estimated), axis=1)
        if self.expected is not None:
            keep &= np.all(np.isfinite(self.expected), axis=1)
        return keep
