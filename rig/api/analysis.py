"""Re-analysis from Python: `rig.analyze` and `rig.compare`, as `rig analyze` / `rig compare` do.

A Run keeps the prepared log (its tracked points, the expensive part), so analysing one Run
again with other settings or estimators does not read its frames again.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from rig.core.series import MotionSeries
from rig.offline.analysis import AnalysisOptions, PreparedLog, Result, estimate, prepare, series_of
from rig.api.run import Run

if TYPE_CHECKING:
    import pandas

METRIC_KEYS = ("rmse", "rmse_pct", "bias", "lag_s", "rmse_aligned", "converged_s", "samples")


@dataclass
class Analysis:
    """One estimator over one log, scored against the expected motion.

    Attributes: path, estimator, model, params (parameter names), settings (every setting the
    estimator ran with), overrides (those given), metrics (param -> rmse, rmse_pct, bias, lag_s,
    rmse_aligned, converged_s, samples; {} without expected values), notes (what was lost or
    repaired reading the log), series (t on profile time, estimated, expected, tracked points).
    """

    path: Path
    estimator: str
    model: str
    params: tuple[str, ...]
    settings: dict
    overrides: dict
    metrics: dict[str, dict]
    notes: list[str]
    series: MotionSeries
    seq: np.ndarray
    flags: list[tuple[str, ...]] = field(repr=False, default_factory=list)

    @property
    def t_s(self) -> np.ndarray:
        """Seconds from the profile start (foreign logs: from the first frame), per frame."""
        return self.series.t

    @property
    def estimated(self) -> np.ndarray:
        """(N, k) estimates, columns in `params` order."""
        return self.series.estimated

    @property
    def expected(self) -> np.ndarray | None:
        """(N, k) expected values, None for a log without them."""
        return self.series.expected

    @property
    def errors(self) -> np.ndarray | None:
        """(N, k) estimate minus expected, None without expected values."""
        return None if self.expected is None else self.estimated - self.expected

    def to_pandas(self) -> "pandas.DataFrame":
        """Per frame: t_s, seq, each parameter, its expected value and error, the flags; the
        column names of `rig.open(...).to_pandas()`."""
        import pandas as pd

        from rig.log.tables import frame_columns

        columns = frame_columns(self.t_s, self.seq, self.params, self.estimated, self.expected, self.flags)
        return pd.DataFrame(columns)

    def metrics_frame(self) -> "pandas.DataFrame":
        """The metrics as a DataFrame, one row per parameter."""
        import pandas as pd

        return pd.DataFrame([{"param": p, **{k: m.get(k) for k in METRIC_KEYS}} for p, m in self.metrics.items()],
                            columns=["param", *METRIC_KEYS])

    def plot(self, path: str | Path) -> Path:
        """Expected against estimated per parameter as `rig analyze --plot` draws it, to a PNG."""
        from rig.report.plots import plot_series

        plot_series(path, f"{self.path.name}: {self.estimator} / {self.model}", self.series)
        return Path(path)


def _run(run_or_path: Run | str | Path) -> Run:
    return run_or_path if isinstance(run_or_path, Run) else Run(run_or_path)


def _prepared(run: Run, options: AnalysisOptions, progress: Callable[[int], None] | None) -> PreparedLog:
    return run.prepared(options.key(), lambda: prepare(run.path, options, progress))


def _analysis(prepared: PreparedLog, result: Result) -> Analysis:
    series = series_of(prepared, result.params, result.estimated)
    return Analysis(Path(result.path), result.estimator, result.model, result.params, result.settings,
                    result.overrides, result.metrics, [*prepared.notes, *result.notes], series, prepared.track.seq,
                    result.flags)


def analyze(run_or_path: Run | str | Path, estimator: str | None = None, *, model: str | None = None,
            image_topic: str | None = None, scale: float | None = None, center: str | None = None,
            markers: int | None = None, progress: Callable[[int], None] | None = None,
            **settings: Any) -> Analysis:
    """Re-analyse a log from its frames, as `rig analyze` does.

    Parameters: run_or_path (a Run or a log path); estimator (default: the log's own); model;
    image_topic, scale (px per m), center ("X,Y" px) and markers for foreign logs; progress
    (called with frames read); settings (as `rig analyze --set`: the tracker's, e.g. template=12,
    and the estimator's overrides, e.g. tau_p=0.05; smoother="causal" | "zero-lag" | "fit", default auto).
    With none, a rig log's own estimates are repeated exactly, unless the causal estimate lags a
    changing motion (then auto smooths it, offline only, and says so in the notes). Returns an Analysis. Raises AnalysisError or ValueError for options this
    log cannot take, LogError for an unreadable log."""
    run = _run(run_or_path)
    options, overrides = AnalysisOptions(estimator, model, image_topic, scale, center, markers).with_settings(settings)
    prepared = _prepared(run, options, progress)
    return _analysis(prepared, estimate(prepared, None, overrides))


@dataclass
class Comparison:
    """Several estimators over one log. Attributes: results (label -> Analysis, in line-up order)."""

    results: dict[str, Analysis]

    @property
    def metrics(self) -> dict[str, dict[str, dict]]:
        """label -> param -> metrics."""
        return {label: a.metrics for label, a in self.results.items()}

    def to_pandas(self) -> "pandas.DataFrame":
        """One row per (estimator label, parameter) with the metrics."""
        import pandas as pd

        rows = [{"estimator": label, "param": p, **{k: m.get(k) for k in METRIC_KEYS}}
                for label, a in self.results.items() for p, m in a.metrics.items()]
        return pd.DataFrame(rows, columns=["estimator", "param", *METRIC_KEYS])


def compare(run_or_path: Run | str | Path, estimators: str | list[str] | None = None, *, model: str | None = None,
            image_topic: str | None = None, scale: float | None = None, center: str | None = None,
            markers: int | None = None) -> Comparison:
    """Several estimators on one log (its frames read once), as `rig compare` does.

    Parameters: run_or_path; estimators (a list of labels or a comma-separated line-up, each NAME
    or NAME:KEY=VALUE, default `rig compare`'s line-up); model and the foreign-log options as for
    analyze. Returns a Comparison."""
    from estimator.registry import default_lineup
    from rig.core.assignments import parse_lineup

    if estimators is None:
        estimators = default_lineup()
    lineup = parse_lineup(estimators if isinstance(estimators, str) else ",".join(estimators))
    run = _run(run_or_path)
    prepared = _prepared(run, AnalysisOptions(None, model, image_topic, scale, center, markers), None)
    return Comparison({label: _analysis(prepared, estimate(prepared, name, settings))
                       for label, name, settings in lineup})
