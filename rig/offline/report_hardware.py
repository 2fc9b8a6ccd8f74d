"""The report page's sections on the hardware: stage commanded vs actual with the following error,
frame intervals with drops and stalls, the run's events and the protocol's segments (the data:
rig.offline.report_data; the drawing: rig.report.plots). A log without the data gets a one-line
note in place of the panel."""
from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from rig.offline.report_data import AXES, HardwareView
from rig.offline.report_html import caption, esc, img, missing, table, td
from rig.report.tables import fmt

UNITS = {"x": (1e6, "um"), "y": (1e6, "um"), "z": (1e6, "um"), "yaw": (1e3, "mrad")}  # the page's edge units
RATE_UNITS = {"x": (1e6, "um/s"), "y": (1e6, "um/s"), "z": (1e6, "um/s"), "yaw": (1e3, "mrad/s")}
MAX_ROWS = 300  # events and segments listed; the rest counted


@dataclass(frozen=True)
class HardwareFigures:
    stage: bytes | None  # PNG: commanded vs actual and the following error (None: nothing to draw)
    intervals: bytes | None  # PNG: frame intervals (None: fewer than two frames)


def hardware_figures(view: HardwareView, name: str) -> HardwareFigures:
    from rig.report.plots import plot_following, plot_intervals

    stage = None
    if view.stage is not None and view.stage.axes:
        buf = io.BytesIO()
        plot_following(buf, f"{name}: stage commanded vs actual", view.stage.axes, UNITS)
        stage = buf.getvalue()
    intervals = None
    f = view.intervals
    if f.t.size:
        buf = io.BytesIO()
        plot_intervals(buf, f"{name}: frame intervals", f.t, f.interval, f.nominal, f.threshold, f.drops,
                       [s.t for s in f.stalls])
        intervals = buf.getvalue()
    return HardwareFigures(stage, intervals)


def stage_section(view: HardwareView, png: bytes | None) -> str:
    stage = view.stage
    if stage is None:
        return missing("no stage readings in this log (no /stage/command and /stage/actual to compare)")
    if not stage.axes:
        return missing(f"the stage did not move: {stage.commands} setpoints, all at one pose")
    rows = []
    for a in stage.axes:
        factor, unit = UNITS[a.axis]
        rows.append([td(a.axis), td(unit), td(fmt(factor * a.rms, 3), "num", factor * a.rms),
                     td(fmt(factor * a.max_abs, 3), "num", factor * a.max_abs), td(str(a.error.size), "num")])
    return (img(png, "stage commanded and actual position per moving axis, and the following error")
            + table(["axis", "unit", "following error RMS", "max |error|", "readings compared"], rows, "following")
            + caption(f"actual - commanded at the readings inside the setpoints' span (of {stage.readings} readings), "
                      f"the commanded pose interpolated linearly between the {stage.commands} setpoints; "
                      "time from the profile start."))


def frames_section(view: HardwareView, stats: dict, png: bytes | None) -> str:
    if png is None:
        return missing("fewer than two frames: no frame intervals")
    f = view.intervals
    longest = stats.get("longest_interval_s")
    counts = (f"{stats.get('frames', f.t.size + 1)} frames, {stats.get('dropped', f.dropped)} dropped "
              f"(frame numbers missing), {stats.get('stalls', len(f.stalls))} stalls "
              f"({stats.get('hidden_stalls', 0)} with no frame number missing), longest interval "
              f"{fmt(1e3 * longest if longest is not None else None, 4)} ms")
    rule = (f"a stall is an interval over the threshold, {fmt(f.threshold / f.nominal, 3)}x the nominal "
            f"{fmt(1e3 * f.nominal, 4)} ms" if f.nominal else "no nominal interval to judge stalls by")
    return (img(png, "frame-to-frame interval over time with drops and stalls marked")
            + f'<p id="frame-counts">{esc(counts)}</p>' + caption(f"{rule}; the verdict's counts."))


def events_section(view: HardwareView) -> str:
    e = view.events
    n = len(e["t_s"])
    if not n:
        return missing("no events in this log")
    rows = [[td(f'{float(e["t_s"][i]):.3f}', "num", e["t_s"][i]), td(e["level"][i]), td(e["name"][i]),
             td(e["message"][i])] for i in range(min(n, MAX_ROWS))]
    more = caption(f"{n - MAX_ROWS} more events not listed") if n > MAX_ROWS else ""
    return (table(["t s", "level", "source", "message"], rows, "events",
                  [str(e["level"][i]) for i in range(len(rows))])
            + more + caption("t: seconds from the profile start (negative: before it)."))


def _rate(value: float) -> str:
    """A speed or velocity to 4 significant digits without an exponent (10000, not 1e+04), no -0;
    tiny ones (float noise about a stop) as fmt writes them."""
    if value != 0 and abs(value) < 1e-3:
        return fmt(value)
    text = np.format_float_positional(value, precision=4, unique=False, fractional=False, trim="-")
    return "0" if text == "-0" else text


def _velocity(row, axes: tuple[int, ...]) -> list[str]:
    cells = []
    for i in axes:
        factor, _ = RATE_UNITS[AXES[i]]
        if row.first is None:
            cells.append(td("-"))
            continue
        a, b = _rate(factor * row.first[i]), _rate(factor * row.last[i])
        text = a if a == b else f"{a} -> {b}"
        cells.append(td(text, "num"))
    return cells


def segments_section(view: HardwareView) -> str:
    if not view.segments:
        return missing("no protocol segments in this log")
    shown = view.segments[:MAX_ROWS]
    more = caption(f"{len(view.segments) - MAX_ROWS} more segments not listed") if len(view.segments) > MAX_ROWS else ""
    times = [[td(row.name), td(f"{row.start:.3f}", "num", row.start), td(f"{row.end:.3f}", "num", row.end)]
             for row in shown]
    if not any(row.setpoints for row in view.segments):  # a re-analysis log: the protocol, not the setpoints
        return (table(["segment", "start s", "end s"], times, "segments") + more
                + caption("times from the profile start; no stage setpoints in this log, so no velocities."))
    axes = view.moving_axes
    header = ["segment", "start s", "end s", "setpoints", "speed um/s",
              *[f"v{AXES[i]} {RATE_UNITS[AXES[i]][1]}" for i in axes]]
    rows = []
    for cells, row in zip(times, shown):
        low, high = (1e6 * v for v in row.speed) if row.speed is not None else (None, None)
        speed = "-" if low is None else _rate(low) if low == high else f"{_rate(low)} - {_rate(high)}"
        rows.append([*cells, td(str(row.setpoints), "num"), td(speed, "num"), *_velocity(row, axes)])
    return (table(header, rows, "segments") + more
            + caption("times from the profile start; speed over the setpoints logged inside the segment, the "
                      "velocity of its first -> last setpoint (one value: constant); '-': fewer than two "
                      "setpoints inside (a segment shorter than the setpoint interval)."))
