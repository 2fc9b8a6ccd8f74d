"""`rig report LOG -o report.html`: one self-contained HTML page about one analysed log.

The page opens offline: inline CSS, no scripts, no links, images as data: URIs. It holds expected
vs estimated over time (rig.report.plots.plot_run), the tracks drawn over a logged frame, a histogram of
the estimation error over the scored samples, and tables of the metrics, the log's metadata, the
calibration, the estimator settings and the analysis notes. A log without expected values (a
foreign log) gets the estimates and the tracks, and says so instead of metrics and histogram.
The analysis is rig.offline.analysis (prepare, estimate): the numbers are those of `rig analyze`.
"""
from __future__ import annotations

import datetime as dt
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.core.version import VERSION
from rig.log.recordings import open_log
from rig.offline.analysis import AnalysisOptions, PreparedLog, Result, estimate, prepare, series_of
from rig.core.verdict import VerdictSettings
from rig.offline.report_data import HardwareView, hardware_view
from rig.offline.report_hardware import (HardwareFigures, events_section, frames_section, hardware_figures,
                                         segments_section, stage_section)
from rig.offline.report_html import CSS, esc, img, table, td
from rig.offline.report_values import human
from rig.report.tables import METRIC_COLUMNS, fmt, metric_cells, unit_of

VALUE_CHARS = 160  # metadata values longer than this are cut, the whole value folded away below
FOLDED_CHARS = 4000  # ... and the folded value itself is cut here (a log may carry anything)


@dataclass
class Figures:
    timeline: bytes  # PNG: expected vs estimated per parameter, beside the tracked points
    frame: bytes | None  # PNG: tracks over a logged frame
    errors: bytes | None  # PNG: histogram of estimated - expected (None without expected values)
    hardware: HardwareFigures  # PNGs: stage following, frame intervals


# ---- figures ---------------------------------------------------------------------------------

def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def timeline_png(prepared: PreparedLog, result: Result, title: str) -> bytes:
    """rig.report.plots.plot_run's figure (as `rig analyze --plot` draws it), as PNG bytes."""
    from rig.report.plots import plot_series

    buf = io.BytesIO()
    plot_series(buf, title, series_of(prepared, result.params, result.estimated))
    return buf.getvalue()


def pixel_tracks(prepared: PreparedLog) -> np.ndarray:
    """The tracked points (N, M, 2) as pixel column, row (the extractor's principal point when the
    log has no calibration: the image centre)."""
    track, calibration = prepared.track, prepared.context.calibration
    if calibration is not None:
        return calibration.to_pixels(track.points)
    cx, cy = (track.size[0] - 1) / 2.0, (track.size[1] - 1) / 2.0
    return np.stack([cx + track.points[..., 0], cy - track.points[..., 1]], axis=-1)


def first_frame(path: str | Path, topic: str | None):
    """The first logged frame of the image topic (None if it has none)."""
    with open_log(path) as reader:
        return next(iter(reader.frames(topic)), None)


def frame_png(prepared: PreparedLog, frame) -> bytes:
    """The frame with every mark's track over it, in pixel coordinates."""
    import matplotlib.pyplot as plt

    image = frame.image
    h, w = image.shape[:2]
    width_in = 7.5
    fig, ax = plt.subplots(figsize=(width_in, width_in * h / w + 0.45), constrained_layout=True)
    if image.ndim == 2:
        limits = {"vmin": 0, "vmax": 255} if image.dtype == np.uint8 else {}
        ax.imshow(image, cmap="gray", interpolation="nearest", **limits)
    else:
        ax.imshow(image, interpolation="nearest")
    px = pixel_tracks(prepared)
    for m in range(px.shape[1]):
        xy = px[:, m]
        ax.plot(xy[:, 0], xy[:, 1], color="tab:orange", lw=1.4, label="track" if m == 0 else None)
        found = np.nonzero(np.all(np.isfinite(xy), axis=1))[0]
        if found.size:
            a, b = xy[found[0]], xy[found[-1]]
            ax.plot(*a, "o", ms=9, mfc="none", mec="lime", mew=1.8, label="first" if m == 0 else None)
            ax.plot(*b, "x", ms=7, color="tab:red", mew=1.6, label="last" if m == 0 else None)
            ax.annotate(str(m), a, xytext=(7, 7), textcoords="offset points", color="tab:green", fontsize=9)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xlabel("pixel column")
    ax.set_ylabel("pixel row")
    ax.set_title(f"tracks over the first logged frame (seq {frame.seq}), {w}x{h} px", loc="left", fontsize=10)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
    return _png(fig)


def scored_mask(prepared: PreparedLog, estimated: np.ndarray) -> np.ndarray:
    """The samples rig.core.metrics.score counts: outside the transients after segment changes, within
    the profile, expected and estimated finite."""
    return series_of(prepared, tuple(range(estimated.shape[1])), estimated).scored()


def errors_png(prepared: PreparedLog, result: Result) -> bytes:
    """Histogram of estimated - expected per parameter, over the scored samples."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    keep = scored_mask(prepared, result.estimated)
    err = result.estimated - prepared.expected
    k = len(result.params)
    cols = min(k, 3)
    rows = -(-k // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.0 * rows), constrained_layout=True, squeeze=False)
    for j, p in enumerate(result.params):
        ax = axes[j // cols][j % cols]
        e = err[keep, j]
        if e.size:
            ax.hist(e, bins=min(50, max(10, e.size // 6)), color="tab:blue", alpha=0.85)
            ax.axvline(0.0, color="black", lw=1.0, ls="--", label="no error")
            ax.axvline(float(np.mean(e)), color="tab:red", lw=1.2, label=f"bias {fmt(float(np.mean(e)))}")
            ax.legend(fontsize=8, loc="upper right")
        else:
            ax.text(0.5, 0.5, "no scored samples", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(f"{p} estimated - expected [{unit_of(p)}]")
        ax.set_ylabel("samples")
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
        ax.set_title(f"{p}: {e.size} scored samples, RMSE {fmt(float(np.sqrt(np.mean(e ** 2))) if e.size else None)}",
                     loc="left", fontsize=9)
        ax.grid(alpha=0.3)
    for j in range(k, rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    return _png(fig)


def figures(prepared: PreparedLog, result: Result, title: str, image_topic: str | None,
            view: HardwareView) -> Figures:
    frame = first_frame(prepared.path, image_topic)
    return Figures(timeline_png(prepared, result, title),
                   frame_png(prepared, frame) if frame is not None else None,
                   errors_png(prepared, result) if prepared.expected is not None else None,
                   hardware_figures(view, Path(prepared.path).name))


# ---- HTML ------------------------------------------------------------------------------------

def _json_text(value) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=str)


def _value_cell(value) -> str:
    """A metadata value: short ones whole, long ones cut with the rest folded away (itself capped)."""
    text = _json_text(value)
    if len(text) <= VALUE_CHARS:
        return td(text, "mono")
    whole = text if len(text) <= FOLDED_CHARS else f"{text[:FOLDED_CHARS]} ... ({len(text) - FOLDED_CHARS} more characters)"
    return (f'<td class="mono">{esc(text[:VALUE_CHARS - 3])}...'
            f"<details><summary>whole value ({len(text)} characters)</summary><pre>{esc(whole)}</pre></details></td>")


def metrics_section(result: Result) -> str:
    if not result.metrics:
        return '<p class="missing">no expected values in this log: estimates only, no metrics</p>'
    header = ["param", "unit", *METRIC_COLUMNS, "RMSE lag-aligned", "converged s", "samples"]
    keys = ["rmse", "uncertainty", "rmse_pct", "bias", "lag_s", "rmse_aligned", "converged_s", "samples"]
    rows = []
    for p, m in result.metrics.items():
        cells = [*metric_cells(m), fmt(m.get("rmse_aligned")), fmt(m.get("converged_s"), 3), str(m["samples"])]
        raw = [m.get(key) for key in keys]
        raw[4] = None if raw[4] is None else 1e3 * raw[4]  # lag shown in ms
        rows.append([f'<th data-param="{esc(p)}">{esc(p)}</th>', td(unit_of(p))]
                    + [td(text, "num", value if value is not None and np.isfinite(value) else None)
                       for text, value in zip(cells, raw)])
    return (table(header, rows, "metrics")
            + '<p class="caption">RMSE and bias over the samples counted (transients after segment changes left out); '
              "RMSE % of the peak expected value; +-: the estimate's own scatter frame to frame (its uncertainty); "
              "lag: delay of the estimate (RMSE lag-aligned: after taking it out); "
              "converged: from motion onset until within 5 % for 1 s.</p>")


def metadata_section(meta: dict) -> str:
    if not meta:
        return "<p>the log carries no metadata records</p>"
    rows = []
    for name, values in meta.items():
        items = values.items() if isinstance(values, dict) else [("", values)]
        for n, (key, value) in enumerate(items):
            rows.append([td(name if n == 0 else ""), td(key, "mono"), _value_cell(human(key, value))])
    return table(["record", "key", "value"], rows, "metadata")


def calibration_section(prepared: PreparedLog, meta: dict, options: AnalysisOptions) -> str:
    c = prepared.context.calibration
    w, h = prepared.track.size
    if c is None:
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        return (f"<p>no calibration in the log (pass --scale and --center for one): image-plane origin taken at "
                f"the image centre, pixel ({esc(fmt(cx))}, {esc(fmt(cy))}); estimates in image-plane px</p>")
    if options.scale is not None or options.center is not None:
        source = "from --scale / --center"
    else:
        source = "from the log" if "calibration" in meta else "-"
    m = c.matrix
    rows = [
        [td("source"), td(source)],
        [td("stage -> image-plane matrix [px/m | px]"),
         td("; ".join(" ".join(f"{v:.6g}" for v in row) for row in m), "mono")],
        [td("scale"), td(f"{c.scale:.6g} px/m ({1e6 / c.scale:.4g} um per px)" if c.scale > 0 else "-", "mono")],
        [td("principal point (pixel column, row)"),
         td(f"{c.principal_point[0]:.6g}, {c.principal_point[1]:.6g}", "mono")],
        [td("image size"), td(f"{w} x {h} px", "mono")],
        [td("image plane"), td("x right, y up, origin at the principal point; pixel (col, row) = (cx + x, cy - y)")],
    ]
    return table(["quantity", "value"], rows, "calibration")


def settings_section(result: Result) -> str:
    rows = []
    for key, value in result.settings.items():
        mark = ' <span class="override">(--set)</span>' if key in result.overrides else ""
        rows.append([td(key, "mono"), f'<td class="mono">{esc(_json_text(value))}{mark}</td>'])
    intro = (f"<p>{esc(result.estimator)}, model {esc(result.model)} ({esc(', '.join(result.params))}): the "
             "effective settings, the log's own"
             + (" with the --set overrides marked" if result.overrides else "") + "</p>")
    return intro + table(["setting", "value"], rows, "settings")


def verdict_section(result: Result, prepared: PreparedLog) -> str:
    """The verdict in a box at the top: trustworthy, or every reason with its numbers."""
    v = result.verdict
    outcome = prepared.outcome
    run = f"<p>run outcome: {esc(outcome.line())}</p>" if outcome is not None else ""
    if v is None:
        return run
    if v.trustworthy:
        return f'<div class="verdict ok" id="verdict-box"><strong>verdict: trustworthy</strong>{run}</div>'
    items = "".join(f'<li><code>{esc(r.code)}</code>: {esc(r.text)}</li>' for r in v.reasons)
    return (f'<div class="verdict bad" id="verdict-box"><strong>verdict: NOT trustworthy</strong>'
            f"<ul>{items}</ul>{run}</div>")


def timing_notes(result: Result) -> list[str]:
    """What the frames' numbers and times say (drops, stalls), from the verdict's counts."""
    stats = result.verdict.stats if result.verdict is not None else {}
    notes = []
    if stats.get("dropped"):
        notes.append(f"{stats['dropped']} frame(s) dropped (gaps in the frame numbers)")
    if stats.get("stalls"):
        notes.append(f"{stats['stalls']} frame-interval stall(s) over {VerdictSettings().stall_factor:g}x nominal ({stats.get('hidden_stalls', 0)} "
                     f"with no frame number missing), longest interval {1e3 * stats['longest_interval_s']:.0f} ms")
    return notes


def notes_section(notes: list[str], result: Result | None = None) -> str:
    notes = [*notes, *(timing_notes(result) if result is not None else [])]
    if not notes:
        return "<p>none: no frames lost, dropped, stalled or reordered</p>"
    return '<ul class="notes">' + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>"


def run_facts(meta: dict, result: Result) -> list[tuple[str, str]]:
    """When the run was (its profile start, local time), how long, and on what stage and camera
    (the specs' drivers and what the devices reported), for the page's header."""
    facts = []
    clock = meta.get("clock", {})
    offset = clock.get("time_offset_ns", clock.get("time_offset", 0.0) * 1e9 if "time_offset" in clock else None)
    start = meta.get("run", {}).get("profile_start_s")
    if offset is not None and start is not None:
        when = dt.datetime.fromtimestamp((float(offset) + float(start) * 1e9) / 1e9).astimezone()
        facts.append(("run", when.isoformat(timespec="seconds")))
    duration = meta.get("protocol", {}).get("duration_s")
    if isinstance(duration, (int, float)):
        facts.append(("duration", f"{duration:.3g} s of profile, {result.frames} frames"))
    hardware = meta.get("hardware", {})
    for part in ("stage", "camera"):
        described = hardware.get(part)
        if described:
            facts.append((part, _json_text(described) if not isinstance(described, dict) else
                          ", ".join(f"{k} {_json_text(human(k, v))}" for k, v in described.items())))
    return facts


def hardware_sections(view: HardwareView, figs: Figures, result: Result) -> list[str]:
    """The stage, the frames, the segments and the events, each under its heading."""
    stats = result.verdict.stats if result.verdict is not None else {}
    return ['<h2 id="stage">Stage: commanded vs actual</h2>', stage_section(view, figs.hardware.stage),
            '<h2 id="frames">Frame intervals</h2>', frames_section(view, stats, figs.hardware.intervals),
            '<h2 id="segments">Segments</h2>', segments_section(view),
            '<h2 id="events">Events</h2>', events_section(view)]


def render(prepared: PreparedLog, result: Result, meta: dict, figs: Figures, options: AnalysisOptions,
           log_path: str, analysed: str, view: HardwareView) -> str:
    name = Path(log_path).name
    title = f"rig report: {name}"
    head = [("log", log_path), ("absolute path", str(Path(log_path).resolve())), *run_facts(meta, result),
            ("analysed", analysed), ("rig version", VERSION),
            ("estimator / model", f"{result.estimator} / {result.model}"),
            ("frames", f"{result.frames} ({prepared.track.size[0]} x {prepared.track.size[1]} px)")]
    overrides = ", ".join(f"{k}={v}" for k, v in result.overrides.items())
    if overrides:
        head.append(("overrides", overrides))
    parts = [
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}</title>", f"<style>{CSS}</style>", "</head>", "<body>",
        f"<h1>{esc(title)}</h1>",
        '<table class="head">' + "".join(f"<tr><td>{esc(k)}</td><td>{esc(v)}</td></tr>" for k, v in head) + "</table>",
        verdict_section(result, prepared),
        '<h2 id="estimates">Expected vs estimated</h2>',
        img(figs.timeline, "expected and estimated parameters over time, and the tracked points"),
    ]
    if prepared.expected is None:
        parts.append('<p class="missing">no expected values in this log: estimates only</p>')
    parts.append('<h2 id="tracks">Tracks over a logged frame</h2>')
    parts.append(img(figs.frame, "tracked trajectory over a logged frame") if figs.frame is not None
                 else '<p class="missing">the log has no frame to draw the tracks on</p>')
    parts.append('<p class="caption">every tracked mark from the first to the last frame, drawn in pixel '
                 "coordinates over the first logged frame (circle: first position, cross: last).</p>")
    parts.append('<h2 id="metrics">Metrics</h2>')
    parts.append(metrics_section(result))
    parts.append('<h2 id="errors">Estimation error</h2>')
    if figs.errors is not None:
        parts.append(img(figs.errors, "histogram of the estimation error per parameter"))
        parts.append('<p class="caption">estimated - expected over the samples the metrics count.</p>')
    else:
        parts.append('<p class="missing">no expected values in this log: no error histogram</p>')
    parts += [*hardware_sections(view, figs, result),
              '<h2 id="notes">Notes</h2>', notes_section(prepared.notes, result),
              '<h2 id="settings">Estimator settings</h2>', settings_section(result),
              '<h2 id="calibration">Calibration</h2>', calibration_section(prepared, meta, options),
              '<h2 id="metadata">Log metadata</h2>', metadata_section(meta),
              "</body>", "</html>", ""]
    return "\n".join(parts)


# ---- command ---------------------------------------------------------------------------------

def build(log: str | Path, options: AnalysisOptions, overrides: dict, progress=None) -> tuple[str, Result]:
    """Analyse one log: the page, and the result (whose verdict is the command's exit code)."""
    analysed = dt.datetime.now().astimezone().isoformat(timespec="seconds")
    prepared = prepare(log, options, progress)
    result = estimate(prepared, None, overrides)
    with open_log(log) as reader:
        meta = reader.metadata()
        view = hardware_view(reader, meta, prepared, result.verdict.stats if result.verdict is not None else {})
    figs = figures(prepared, result, f"{Path(log).name}: {result.estimator} / {result.model}", options.image_topic,
                   view)
    return render(prepared, result, meta, figs, options, str(log), analysed, view), result
