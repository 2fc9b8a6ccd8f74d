"""PNG of expected vs estimated over time, beside the tracked trajectory in the image plane."""
from __future__ import annotations

from pathlib import Path
from typing import BinaryIO, Protocol, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rig.core.metrics import effective_lag  # noqa: E402
from rig.core.series import MotionSeries  # noqa: E402
from rig.report.scales import limits, unit_peaks  # noqa: E402
from rig.report.tables import unit_of  # noqa: E402

LINE_RATIO = 0.05  # tracked points spanning less than this part of their span along the other axis move along a line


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
    if points is not None and points.size and along_a_line(points):
        draw_displacement(ax, t, points, reference_points)
    else:
        draw_path(ax, points, reference_points)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path = Path(path) if isinstance(path, (str, Path)) else path
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path


def along_a_line(points: np.ndarray) -> bool:
    """Whether the tracked points keep still along one image axis (a translation along x or y, or
    no motion): their path drawn in the plane would be a flat line, so time is the better axis."""
    with np.errstate(all="ignore"):
        span = np.nanmax(points, axis=0) - np.nanmin(points, axis=0)  # (M, 2)
    span = np.nan_to_num(span, nan=0.0).max(axis=0)
    return bool(span.min() <= LINE_RATIO * span.max())


def draw_path(ax, points: np.ndarray | None, reference: np.ndarray | None) -> None:
    """The tracked points' paths in the image plane, the commanded ones dashed."""
    for m in range(points.shape[1] if points is not None and points.size else 0):
        if reference is not None:
            ax.plot(reference[:, m, 0], reference[:, m, 1], color="black", ls="--", lw=1.2,
                    label="commanded" if m == 0 else None)
        ax.plot(points[:, m, 0], points[:, m, 1], color="tab:blue", lw=0.8, label="tracked" if m == 0 else None)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [px] (image plane)")
    ax.set_ylabel("y [px] (up)")
    ax.set_title("tracked feature points", fontsize=10)


def draw_displacement(ax, t: np.ndarray, points: np.ndarray, reference: np.ndarray | None) -> None:
    """Each tracked point's x and y over time, from where it was first found (commanded dashed)."""
    for m in range(points.shape[1]):
        found = np.nonzero(np.all(np.isfinite(points[:, m]), axis=1))[0]
        if not found.size:
            continue
        for c, (name, colour) in enumerate((("x", "tab:blue"), ("y", "tab:green"))):
            origin = points[found[0], m, c]
            ax.plot(t, points[:, m, c] - origin, color=colour, lw=0.9, label=f"tracked {name}" if m == 0 else None)
            if reference is not None:
                ax.plot(t, reference[:, m, c] - reference[found[0], m, c], color="black", ls="--", lw=1.0,
                        label="commanded" if m == 0 and c == 0 else None)
    ax.set_xlabel("time since profile start [s]")
    ax.set_ylabel("displacement [px] (image plane, y up)")
    ax.set_title("tracked points over time (their path is a line)", fontsize=10)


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


class AxisTrace(Protocol):
    """One stage axis as plot_following draws it (rig.offline.report_data.AxisFollowing)."""

    axis: str
    command_t: np.ndarray
    commanded: np.ndarray
    actual_t: np.ndarray
    actual: np.ndarray
    error_t: np.ndarray
    error: np.ndarray


def plot_following(path: Path | str | BinaryIO, title: str, axes: Sequence[AxisTrace],
                   units: dict[str, tuple[float, str]]) -> Path | BinaryIO:
    """Per moving axis: commanded and actual position over time, and below it the following error
    (actual - commanded). units: axis -> (factor from SI, unit name), the edge's units."""
    fig, panels = plt.subplots(2 * len(axes), 1, figsize=(13, 2.3 * 2 * len(axes) + 0.5), sharex=True,
                               constrained_layout=True, squeeze=False)
    for k, trace in enumerate(axes):
        factor, unit = units[trace.axis]
        top, bottom = panels[2 * k][0], panels[2 * k + 1][0]
        top.plot(trace.command_t, factor * trace.commanded, color="black", lw=1.5, ls="--", label="commanded")
        top.plot(trace.actual_t, factor * trace.actual, color="tab:blue", lw=1.0, label="actual")
        top.set_ylabel(f"{trace.axis} [{unit}]")
        top.legend(loc="upper right", fontsize=8)
        bottom.plot(trace.error_t, factor * trace.error, color="tab:red", lw=0.9, label="actual - commanded")
        bottom.axhline(0.0, color="0.4", lw=0.8)
        bottom.set_ylabel(f"{trace.axis} error [{unit}]")
        bottom.legend(loc="upper right", fontsize=8)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    panels[0][0].set_title(title, loc="left", fontsize=10)
    panels[-1][0].set_xlabel("time since profile start [s]")
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path


def plot_intervals(path: Path | str | BinaryIO, title: str, t: np.ndarray, interval: np.ndarray,
                   nominal: float | None, threshold: float | None, drops: Sequence[tuple[float, int]],
                   stalls: Sequence[float]) -> Path | BinaryIO:
    """Frame-to-frame interval (ms) over time, the nominal interval and the stall threshold as
    lines, the frames after a gap in the frame numbers (drops) and the stalls marked."""
    ms = 1e3 * np.asarray(interval, dtype=float)
    fig, ax = plt.subplots(figsize=(13, 3.6), constrained_layout=True)
    ax.plot(t, ms, color="tab:blue", lw=0.8, marker=".", ms=3, label="interval")
    if nominal is not None:
        ax.axhline(1e3 * nominal, color="black", lw=1.0, ls="--", label=f"nominal {1e3 * nominal:.4g} ms")
    if threshold is not None:
        ax.axhline(1e3 * threshold, color="tab:red", lw=1.0, ls=":", label=f"stall threshold {1e3 * threshold:.4g} ms")
    if drops:
        xs = [x for x, _ in drops]
        ax.plot(xs, np.interp(xs, t, ms), "v", color="tab:orange", ms=8,
                label=f"after dropped frames ({sum(n for _, n in drops)} in {len(drops)} gaps)")
    if stalls:
        ax.plot(stalls, np.interp(stalls, t, ms), "o", mfc="none", mec="tab:red", ms=10, mew=1.6,
                label=f"stalls ({len(stalls)})")
    peaks = [float(np.nanmax(ms))] if ms.size else []
    if threshold is not None:
        peaks.append(1e3 * threshold)
    ax.set_ylim(0, 1.2 * max(peaks, default=1.0))
    ax.set_xlabel("time since profile start [s]")
    ax.set_ylabel("frame interval [ms]")
    ax.set_title(title, loc="left", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path
