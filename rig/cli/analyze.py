"""`rig analyze`, `rig sweep` and `rig compare`: options in, tables out.

The work is rig.offline (prepare a log once, estimate many times, fanned out by rig.offline.batch);
this module turns arguments into options, draws the progress bar and prints or writes the tables.
Several logs or a sweep give one summary table; one log gives the detailed one.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from estimator.registry import knob as knob_of
from estimator.registry import list_settings
from rig.cli.common import BadInput, Progress, error_code
from rig.core.assignments import parse_assignments, parse_grid, parse_lineup
from rig.core.jsonable import dumps
from rig.log.reader import LogReader
from rig.offline.analysis import AnalysisError, AnalysisOptions, PreparedLog, Result, frame_count, series_of
from rig.offline.batch import BatchObserver, Variant, expand_logs, run_batch
from rig.report.tables import (METRIC_COLUMNS, fmt, format_table, matched_lag_table, metric_cells, metrics_table,
                               summary_json, write_csv)


class BatchProgress(BatchObserver):
    """Frames and logs done, with an ETA; on a terminal only, and never with --quiet."""

    def __init__(self, label: str, paths: list[Path], image_topic: str | None, quiet: bool) -> None:
        self.bar = Progress(label, enabled=False if quiet else None)
        counts = [frame_count(p, image_topic) for p in paths] if self.bar.enabled else []
        self.total_frames = sum(counts)
        self.logs, self.logs_done, self.frames_done = len(paths), 0, 0
        self.tasks, self.tasks_done = 0, 0
        self.running: dict[int, int] = {}  # log index -> frames done so far, of logs being prepared
        self.prepared: set[int] = set()  # logs whose frames are all counted (late reports are stale)

    def frames(self, n: int, key: int) -> None:
        """Frames done so far of a log being prepared (here, or reported by a worker)."""
        if key in self.prepared:
            return
        self.running[key] = n
        self._show(self.frames_done + sum(self.running.values()))

    def task_done(self, frames: int = 0, log_done: bool = False, key: int | None = None) -> None:
        if frames or log_done:
            self.running.pop(key, None)
            self.prepared.add(key)
        self.tasks_done += 1
        self.logs_done += int(log_done)
        self.frames_done += frames
        self._show(self.frames_done + sum(self.running.values()))

    def _show(self, frames: int) -> None:
        if self.total_frames:
            fraction = 0.9 * min(frames / self.total_frames, 1.0) + 0.1 * self.tasks_done / max(self.tasks, 1)
        else:
            fraction = self.tasks_done / max(self.tasks, 1)
        self.bar(min(fraction, 1.0), None, f"{frames} frames, {self.logs_done}/{self.logs} logs")

    def done(self) -> None:
        self.bar.done()




# ---- output --------------------------------------------------------------------------------

def _failure_code(rows) -> int:
    """0 if every log was analysed; else the code of the worst failure (2 bad input, 1 other)."""
    codes = [error_code(p) for _, p, _ in rows if isinstance(p, Exception)]
    return max(codes, default=0)


def _summary_rows(rows, keys: list[str]) -> list[list[str]]:
    """One line per (log, run, parameter) for the text and CSV tables."""
    table = [["log", "estimator", "model", *keys, "frames", "param", *METRIC_COLUMNS]]
    for path, prepared, results in rows:
        if isinstance(prepared, Exception):
            table.append([path.name, "-", "-", *["-"] * len(keys), "-", "-", "failed", "", "", ""])
            continue
        for r in results:
            head = [path.name, r.estimator, r.model, *(str(r.overrides.get(k, "")) for k in keys), str(r.frames)]
            if not r.metrics:
                table.append([*head, "-", "no expected values", "", "", ""])
            for param, m in r.metrics.items():
                table.append([*head, param, *metric_cells(m)])
    return table


def _result_json(r: Result, prepared: PreparedLog) -> dict:
    return {"path": r.path, "estimator": r.estimator, "model": r.model, "params": list(r.params),
            "frames": r.frames, "overrides": r.overrides, "settings": r.settings, "metrics": r.metrics,
            "notes": prepared.notes}


def _print_summary(rows, keys: list[str], args) -> int:
    if args.json:
        out = []
        for path, prepared, results in rows:
            if isinstance(prepared, Exception):
                out.append({"path": str(path), "error": str(prepared)})
            out.extend(_result_json(r, prepared) for r in results)
        print(dumps({"runs": out}))
    else:
        table = _summary_rows(rows, keys)
        print(format_table(table, left=3 + len(keys)))
        for path, prepared, _ in rows:
            if isinstance(prepared, Exception):
                print(f"{path}: failed: {prepared}")
            for note in prepared.notes if isinstance(prepared, PreparedLog) else []:
                print(f"{path.name}: {note}")
    if getattr(args, "csv", None):
        import csv

        with open(args.csv, "w", newline="") as f:
            csv.writer(f).writerows(_summary_rows(rows, keys))
        if not args.quiet:
            print(f"csv: {args.csv}", file=sys.stderr)
    return _failure_code(rows)


# ---- commands ------------------------------------------------------------------------------

def analysis_options(args) -> AnalysisOptions:
    """The reading options of an offline command's arguments."""
    return AnalysisOptions(**{name: getattr(args, name, None) for name in AnalysisOptions.__dataclass_fields__})


def options_and_overrides(args) -> tuple[AnalysisOptions, dict]:
    """The reading options and the estimator's overrides: `--set` keys a tracker knows go to the
    tracker (read once per log), the others to the estimator."""
    from dataclasses import replace

    from rig.core.tracking import split_settings

    tracker, estimator = split_settings(parse_assignments(getattr(args, "set", None)))
    options = analysis_options(args)
    return (replace(options, feature_settings=tracker) if tracker else options), estimator


def _sweep_grid(args) -> tuple[AnalysisOptions, list[dict]]:
    """A sweep's grid of estimator settings; tracker settings take one value (frames are tracked
    once per log)."""
    from dataclasses import replace

    from rig.core.tracking import tracker_keys

    grid = parse_grid(args.set)
    keys = tracker_keys()
    tracker: dict = {}
    for key in [k for k in grid[0] if k in keys]:
        values = list(dict.fromkeys(point[key] for point in grid))
        if len(values) > 1:
            raise BadInput(f"--set {key}: a tracker setting takes one value in a sweep (frames are tracked once "
                           f"per log), got {','.join(values)}")
        tracker[key] = values[0]
    points = list({tuple((k, v) for k, v in p.items() if k not in keys): None for p in grid})
    options = analysis_options(args)
    return (replace(options, feature_settings=tracker) if tracker else options), [dict(p) for p in points]


def _batch(logs: list[Path], options: AnalysisOptions, variants: list, args, label: str):
    """run_batch with the command's --jobs, --scheduler and a progress bar (unless --quiet)."""
    progress = BatchProgress(label, logs, options.image_topic, getattr(args, "quiet", False))
    return run_batch(logs, options, variants, jobs=getattr(args, "jobs", None),
                     scheduler=getattr(args, "scheduler", None), connect_timeout=getattr(args, "connect_timeout", 10.0),
                     progress=progress)


def cmd_analyze(args) -> int:
    options, overrides = options_and_overrides(args)
    logs = expand_logs(args.log)
    if len(logs) > 1:
        extra = [flag for flag, value in (("--plot", args.plot), ("--out", args.out)) if value]
        if extra:
            raise AnalysisError(f"{' and '.join(extra)} take one log; {len(logs)} logs were given")
        return _print_summary(_batch(logs, options, [(None, overrides)], args, "analyze"), [], args)
    (path, prepared, results), = _batch(logs, options, [(None, overrides)], args, "analyze")
    if isinstance(prepared, Exception):
        raise prepared
    result = results[0]
    track = prepared.track
    if args.out:
        _write_analysis_log(path, args, prepared, result)
    if args.csv:
        write_csv(sys.stdout if args.csv == "-" else args.csv, track.t, result.params, result.estimated)
    if args.plot:
        from rig.report.plots import plot_series

        plot_series(args.plot, f"{path.name}: {result.estimator} / {result.model}",
                    series_of(prepared, result.params, result.estimated))
    if args.json:
        print(summary_json(result.model, result.estimator, result.params, result.frames, result.metrics,
                           settings=result.settings, notes=prepared.notes))
        return 0
    human = sys.stderr if args.csv == "-" else sys.stdout  # keep stdout pure CSV when piping
    print(f"{path}: {result.frames} frames, estimator {result.estimator}, model {result.model}", file=human)
    print(metrics_table(result.metrics) if result.metrics else "no expected values in this log: estimates only",
          file=human)
    for note in prepared.notes:
        print(f"note: {note}", file=human)
    if not args.quiet:
        for label, out in (("csv", args.csv), ("plot", args.plot), ("log", args.out)):
            if out and out != "-":
                print(f"{label}: {out}", file=human)
    return 0


def _write_analysis_log(path: Path, args, prepared: PreparedLog, result: Result) -> None:
    """A new MCAP with the frames, the new features and estimates, and the old metadata + new settings."""
    from rig.core.estimator_config import EstimatorConfig
    from rig.log.writer import Recorder

    track, context = prepared.track, prepared.context
    row_of = {int(f): k for k, f in enumerate(track.file_index)}
    with LogReader(path) as reader:
        meta = reader.metadata()
        with Recorder(args.out, time_offset=float(meta.get("clock", {}).get("time_offset", 0.0))) as rec:
            for name, values in meta.items():
                if name != "estimator":
                    rec.metadata(name, values)
            rec.metadata("estimator", {**EstimatorConfig(result.estimator, result.model, result.settings,
                                                         context.config.features).as_dict(),
                                       "effective": result.settings, "source_log": str(path),
                                       **({"features_chosen": {"tracker": track.chosen[0], "why": track.chosen[1]}}
                                          if track.chosen else {})})
            for i, frame in enumerate(reader.frames(args.image_topic)):
                k = row_of.get(i)
                if k is None:  # a frame dropped for a repeated stamp
                    continue
                rec.image(frame)
                pts = track.points[k]
                pixels = context.calibration.to_pixels(pts) if context.calibration is not None else None
                expected = (None if prepared.expected is None
                            else dict(zip(result.params, map(float, prepared.expected[k]))))
                rec.frame_results(frame.t, frame.seq, pixels, pts, result.model, result.estimator,
                                  dict(zip(result.params, map(float, result.estimated[k]))), result.flags[k],
                                  expected, track.states[k].as_dict() if track.states else None)


def cmd_sweep(args) -> int:
    if not args.set:
        raise BadInput("rig sweep needs at least one --set KEY=V1,V2,...")
    options, grid = _sweep_grid(args)
    logs = expand_logs(args.log)
    rows = _batch(logs, options, [(None, point) for point in grid], args, "sweep")
    return _print_summary(rows, list(grid[0]), args)


def cmd_compare(args) -> int:
    labelled = parse_lineup(args.estimators)
    labels = [label for label, _, _ in labelled]
    lineup = [(name, settings) for _, name, settings in labelled]
    for name, _ in lineup:
        list_settings(name)
    variants: list[Variant] = list(lineup)
    sweep_of: list[tuple[int, Any]] = []  # (lineup index, knob value) of each extra variant
    if args.plot:
        for n, (name, settings) in enumerate(lineup):
            knob, values = knob_of(name) or (None, (None,))
            for value in values:
                variants.append((name, {**settings, knob: value} if knob else dict(settings)))
                sweep_of.append((n, value))
    logs = expand_logs([args.log])
    if len(logs) != 1:
        raise AnalysisError(f"rig compare takes one log; {args.log} holds {len(logs)} (compare each, or use "
                            "rig sweep / rig analyze for several)")
    (path, prepared, results), = _batch(logs, analysis_options(args), variants, args, "compare")
    if isinstance(prepared, Exception):
        raise prepared
    model, frames = results[0].model, results[0].frames
    rows = {label: r.metrics for label, r in zip(labels, results)}
    if args.plot:
        if prepared.expected is None:
            raise AnalysisError(f"{args.log}: no expected values in this log, nothing to plot against")
        from rig.report.plots import plot_tradeoff

        sweeps: dict[str, tuple[str | None, list]] = {}
        for (n, value), r in zip(sweep_of, results[len(lineup):]):
            knob = (knob_of(lineup[n][0]) or (None,))[0]
            sweeps.setdefault(labels[n], (knob, []))[1].append((value, r.metrics))
        plot_tradeoff(args.plot, f"{Path(args.log).name}: RMSE against lag ({model})", sweeps)
        matched = matched_lag_table(sweeps, results[0].params)
    if args.json:
        print(dumps({"model": model, "frames": frames, "estimators": rows,
                     "settings": {label: r.settings for label, r in zip(labels, results)}}))
        return 0
    table = [["estimator", "param", *METRIC_COLUMNS, "RMSE lag-aligned"]]
    for label, metrics in rows.items():
        for param, m in metrics.items():
            table.append([label, param, *metric_cells(m), fmt(m.get("rmse_aligned"))])
        if not metrics:
            table.append([label, "-", "no expected values", "", "", "", ""])
    print(f"{path}: {frames} frames, model {model}")
    print(format_table(table, left=2))
    if args.plot:
        print("\nbest RMSE within a lag budget (knob value), over the --plot sweep:")
        print(matched)
    for note in prepared.notes:
        print(f"note: {note}")
    if args.plot and not args.quiet:
        print(f"plot: {args.plot}")
    return 0



