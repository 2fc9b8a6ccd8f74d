"""PNG of expected vs estimated over time, beside the tracked trajectory in the image plane."""
from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rig.core.metrics import effective_lag  # noqa: E402
from rig.core.series import MotionSeries  # noqa: E402
from rig.report.scales import limits, unit_peaks  # noqa: E402
from rig.report.tables import unit_of  # noqa: E402


def match_markers(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Reorder reference marks (N, M, 2) to the tracker's numbering, by the nearest assignment at
    the first frame where every mark was found (the tracker numbers marks by angle, not as the
    protocol lists them)."""
    from itertools import permutations

    found = np.nonzero(np.all(np.isfinite(points), axis=(1, 2)))[0]
    m = points.shape[1]
    if found.size == 0 or m > 7:
        return reference
    p0, r0 = points[found[0]], reference[found[0]]
    best = min(permutations(range(m)), key=lambda perm: float(np.sum((p0 - r0[list(perm)]) ** 2)))
    return reference[:, list(best)]


def plot_run(path: Path | str | BinaryIO, title: str, t: np.ndarray, params: tuple[str, ...], estimated: np.ndarray,
             expected: np.ndarray | None, points: np.ndarray | None, reference_points: np.ndarray | None = None,
             segments: list[tuple[str, float, float]] | None = None) -> Path | BinaryIO:
    """Write the figure as PNG to a path, or to a binary file object (rig report embeds it)."""
    k = len(params)
    group_peak = unit_peaks(params, expected) if expected is not None else {}
    fig = plt.figure(figsize=(13, 2.4 * max(k, 2) + 0.6), constrained_layout=True)
    grid = fig.add_gridspec(max(k, 2), 3)
    rows = max(k, 2)
    axes = [fig.add_subplot(grid[i * rows // k:(i + 1) * rows // k, :2]) for i in range(k)]  # fill the height
    for j, (ax, p) in enumerate(zip(axes, params)):
        if expected is not None:
            ax.plot(t, expected[:, j], color="black", lw=1.5, ls="--", label="expected (commanded)")
        ax.plot(t, estimated[:, j], color="tab:red", lw=1.0, label="estimated")
        for _, start, _ in (segments or [])[1:]:
            ax.axvline(start, color="0.85", lw=0.8, zorder=0)
        ax.set_ylabel(f"{p} [{unit_of(p)}]")
        ax.grid(alpha=0.3)
        if expected is not None:
            ax.set_ylim(*limits(expected[:, j], group_peak[unit_of(p)]))  # the transient does not flatten it
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time since profile start [s]")
    axes[0].set_title(title, loc="left", fontsize=10)
    ax = fig.add_subplot(grid[:, 2])
    if points is not None and points.size:
        if reference_points is not None and reference_points.shape[1] != points.shape[1]:
            reference_points = None  # points of the tracker's own (texture's virtual points), not the marks
        if reference_points is not None:
            reference_points = match_markers(points, reference_points)
        for m in range(points.shape[1]):
            if reference_points is not None:
                ax.plot(reference_points[:, m, 0], reference_points[:, m, 1], color="black", ls="--", lw=1.2,
                        label="commanded" if m == 0 else None)
            ax.plot(points[:, m, 0], points[:, m, 1], color="tab:blue", lw=0.8, label="tracked" if m == 0 else None)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [px] (image plane)")
    ax.set_ylabel("y [px] (up)")
    ax.set_title("tracked feature points", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path = Path(path) if isinstance(path, (str, Path)) else path
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path


def plot_series(path: Path | str | BinaryIO, title: str, series: MotionSeries) -> Path | BinaryIO:
    """plot_run of a run's or a re-analysis's series: the one plot `run`, `analyze` and `report` draw."""
    return plot_run(path, title, series.t, series.params, series.estimated, series.expected, series.points,
                    series.reference, series.segments)


def plot_tradeoff(path: Path | str, title: str, sweeps: dict[str, tuple[str | None, list]]) -> Path:
    """RMSE against lag per parameter, one line per estimator through its knob's values (a flat
    parameter is placed at its estimator's lag on the moving ones: metrics.effective_lag)."""
    params = list(next(iter(sweeps.values()))[1][0][1])
    fig, axes = plt.subplots(1, len(params), figsize=(5.2 * len(params), 4.2), constrained_layout=True, squeeze=False)
    for ax, p in zip(axes[0], params):
        labelled: set[str] = set()  # estimators sharing a knob lie close together: label the first only
        for name, (knob, points) in sweeps.items():
            lag = [1e3 * effective_lag(m, p) for _, m in points]
            rmse = [m[p]["rmse"] for _, m in points]
            ax.plot(lag, rmse, marker="o", label=name)
            for (value, _), x, y in zip(points, lag, rmse):
                if knob and knob not in labelled:
                    ax.annotate(f"{knob}={value:g}", (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
            labelled.add(knob or "")
        ax.set_xlabel("lag [ms]")
        ax.set_ylabel(f"RMSE {p} [{unit_of(p)}]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_error_against(path: Path | str | BinaryIO, title: str, params: list[str],
                       axes_data: dict[str, list[tuple[object, dict[str, list[float]]]]]) -> Path | BinaryIO:
    """RMSE against each varied parameter: a row per estimated parameter, a column per varied one;
    every run a dot, the mean over the runs at a value a line with the spread (sample standard
    deviation) as error bars. axes_data: varied name -> [(value, {param: the runs' RMSEs})]."""
    names = list(axes_data)
    fig, axes = plt.subplots(len(params), len(names), figsize=(5.0 * len(names), 3.0 * len(params) + 0.6),
                             constrained_layout=True, squeeze=False)
    for col, name in enumerate(names):
        points = axes_data[name]
        try:
            xs = [float(value) for value, _ in points]
            ticks = None
        except (TypeError, ValueError):  # a parameter of words: one slot per value
            xs, ticks = list(range(len(points))), [str(value) for value, _ in points]
        for row, p in enumerate(params):
            ax = axes[row][col]
            means, spreads = [], []
            for x, (_, runs) in zip(xs, points):
                values = np.array([v for v in runs.get(p, []) if np.isfinite(v)], dtype=float)
                ax.plot(np.full(values.size, x), values, "o", color="0.55", markersize=4,
                        label="run" if x == xs[0] else None)
                means.append(values.mean() if values.size else np.nan)
                spreads.append(values.std(ddof=1) if values.size > 1 else 0.0)
            ax.errorbar(xs, means, yerr=spreads, marker="s", capsize=4, color="C0", label="mean +- spread")
            if ticks is not None:
                ax.set_xticks(xs, ticks)
            ax.set_xlabel(name)
            ax.set_ylabel(f"RMSE {p} [{unit_of(p)}]" if unit_of(p) else f"RMSE {p}")
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path
