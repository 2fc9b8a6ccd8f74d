"""`rig analyze`, `rig sweep` and `rig compare`: options in, tables out.

The work is rig.offline (prepare a log once, estimate many times, fanned out by rig.offline.batch);
this module turns arguments into options, draws the progress bar and prints or writes the tables.
Several logs or a sweep give one summary table (rig.cli.batch_summary); one log gives the detailed one.
"""
from __future__ import annotations

import sys
from pathlib import Path

from rig.cli.common import BadInput, Progress, verdict_code
from rig.cli.batch_summary import print_summary, verdict_json
from rig.cli.outputs import STDOUT, Output, check_outputs
from rig.core.assignments import parse_assignments, parse_grid
from rig.core.files import replacing
from rig.core.jsonable import dumps
from rig.log.tables import frame_columns
from rig.log.text import printable
from rig.offline.analysis import (AnalysisError, AnalysisOptions, PreparedLog, Result, frame_count, profile_time,
                                  series_of)
from rig.offline.analysis_log import write_analysis_log
from rig.offline.batch import BatchObserver, expand_logs, run_batch
from rig.report.tables import (estimates_line, metrics_table, summary_json, write_csv)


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
        if self.tasks_done >= self.tasks:
            fraction = 1.0  # every task done (a log's images may outnumber the frames a run estimated)
        elif self.total_frames:
            fraction = 0.9 * min(frames / self.total_frames, 1.0) + 0.1 * self.tasks_done / max(self.tasks, 1)
        else:
            fraction = self.tasks_done / max(self.tasks, 1)
        self.bar(min(fraction, 1.0), None, f"{frames} frames, {self.logs_done}/{self.logs} logs")

    def done(self) -> None:
        self.bar.done()




# ---- commands ------------------------------------------------------------------------------

def analysis_options(args) -> AnalysisOptions:
    """The reading options of an offline command's arguments."""
    return AnalysisOptions(**{name: getattr(args, name, None) for name in AnalysisOptions.__dataclass_fields__})


def options_and_overrides(args) -> tuple[AnalysisOptions, dict]:
    """The reading options and the estimator's overrides of `--set` (AnalysisOptions.with_settings),
    with `--smooth` as the smoother override."""
    options, overrides = analysis_options(args).with_settings(parse_assignments(getattr(args, "set", None)))
    if getattr(args, "smooth", None):
        overrides = {**overrides, "smoother": args.smooth}
    return options, overrides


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
    keys = list(variants[0][1]) if label == "sweep" else []

    def keep_finished(rows) -> None:
        """Ctrl-C over several logs: the finished ones' table printed and written, marked partial."""
        if len(logs) > 1 and rows:
            print(f"interrupted: {len(rows)} of {len(logs)} logs finished; their results (a partial table):",
                  file=sys.stderr)
            print_summary(rows, keys, args)

    return run_batch(logs, options, variants, jobs=getattr(args, "jobs", None),
                     scheduler=getattr(args, "scheduler", None), connect_timeout=getattr(args, "connect_timeout", 10.0),
                     progress=progress, on_interrupt=keep_finished)


def chosen_logs(args, items: list[str]) -> list[Path]:
    """The logs named, or with --where/--since/--until those of them (and of their folders, through
    the catalogue) that match."""
    if not (getattr(args, "where", None) or getattr(args, "since", None) or getattr(args, "until", None)):
        return expand_logs(items)
    from rig.offline.catalogue import select_logs

    logs = select_logs(items, args.where, args.since, args.until)
    if not logs:
        raise AnalysisError(f"no readable log in {', '.join(items)} matches the --where/--since/--until filters")
    return logs


def cmd_analyze(args) -> int:
    options, overrides = options_and_overrides(args)
    logs = chosen_logs(args, args.log)
    if len(logs) > 1:
        extra = [flag for flag, value in (("--plot", args.plot), ("--out", args.out),
                                          ("--live", getattr(args, "live", None))) if value is not None]
        if extra:
            raise AnalysisError(f"{' and '.join(extra)} take one log; {len(logs)} logs were given")
    check_outputs([Output("--out", args.out, (".mcap",)), Output("--csv", args.csv, stdout_ok=True),
                   Output("--plot", args.plot, (".png",))], [("log", p) for p in logs], args.overwrite)
    if args.json and args.csv == STDOUT:
        raise BadInput("--json and --csv - both write to stdout; give --csv a file")
    if len(logs) > 1:
        return print_summary(_batch(logs, options, [(None, overrides)], args, "analyze"), [], args)
    from rig.cli.live import start_live

    live = start_live(args, name=f"rig analyze {logs[0].name}")  # a bad --live: exit 2 before any work
    try:
        (path, prepared, results), = _batch(logs, options, [(None, overrides)], args, "analyze")
        if isinstance(prepared, Exception):
            raise prepared
        result = results[0]
        if args.out or live is not None:
            write_analysis_log(path, prepared, result, out=args.out, overwrite=args.overwrite,
                               image_topic=args.image_topic, live=live)
    finally:
        if live is not None:
            live.close()
    if args.csv:
        columns = frame_columns(profile_time(prepared.track, prepared.context), prepared.track.seq, result.params,
                                result.estimated, prepared.expected, result.flags)
    if args.csv == STDOUT:
        write_csv(sys.stdout, columns)
    elif args.csv:
        with replacing(args.csv, args.overwrite) as tmp:
            write_csv(tmp, columns)
        write_verdict_sidecar(args.csv, path, result, prepared)
    if args.plot:
        from rig.report.plots import plot_series

        with replacing(args.plot, args.overwrite) as tmp:
            plot_series(tmp, f"{printable(path.name)}: {result.estimator} / {result.model}",
                        series_of(prepared, result.params, result.estimated))
    if args.json:
        print(summary_json(result.model, result.estimator, result.params, result.frames, result.metrics,
                           settings=result.settings, smoother=result.smoother,
                           notes=[*prepared.notes, *result.notes], **verdict_json(result, prepared)))
        return verdict_code([result.verdict])
    human = sys.stderr if args.csv == "-" else sys.stdout  # keep stdout pure CSV when piping
    smoothed = {"zero-lag": ", zero-lag smoothing (offline only)",
                "fit": ", chords fitted between steps (offline only)"}.get(result.smoother, "")
    print(f"{printable(path)}: {result.frames} frames, estimator {result.estimator}, model {result.model}{smoothed}",
          file=human)
    print(metrics_table(result.metrics) if result.metrics else "no expected values in this log: estimates only",
          file=human)
    if not result.metrics:
        print(estimates_line(result.params, prepared.track.t, result.estimated), file=human)
    for note in [*prepared.notes, *result.notes]:
        print(f"note: {printable(note)}", file=human)
    if prepared.outcome is not None and not prepared.outcome.finished:
        print(f"outcome: {prepared.outcome.line()}", file=human)
    print(f"verdict: {result.verdict.line()}", file=human)
    if not args.quiet:
        for label, out in (("csv", args.csv), ("plot", args.plot), ("log", args.out)):
            if out and out != "-":
                print(f"{label}: {out}", file=human)
        if args.csv and args.csv != "-":
            print(f"verdict: {sidecar_path(args.csv)}", file=human)
    return verdict_code([result.verdict])


def sidecar_path(csv_path) -> Path:
    """Where --csv PATH puts the verdict: PATH.verdict.json beside it (the CSV stays one row per frame)."""
    return Path(f"{csv_path}.verdict.json")


def write_verdict_sidecar(csv_path, log: Path, result: Result, prepared: PreparedLog) -> None:
    with replacing(sidecar_path(csv_path), True) as tmp:  # the CSV's own companion: replaced with it
        Path(tmp).write_text(dumps({"log": str(log), "csv": str(csv_path), "estimator": result.estimator,
                                    "model": result.model, **verdict_json(result, prepared)}) + "\n")


def cmd_sweep(args) -> int:
    if not args.set:
        raise BadInput("rig sweep needs at least one --set KEY=V1,V2,...")
    options, grid = _sweep_grid(args)
    logs = chosen_logs(args, args.log)
    check_outputs([Output("--csv", args.csv, stdout_ok=True)], [("log", p) for p in logs], args.overwrite)
    if args.json and args.csv == STDOUT:
        raise BadInput("--json and --csv - both write to stdout; give --csv a file")
    rows = _batch(logs, options, [(None, point) for point in grid], args, "sweep")
    return print_summary(rows, list(grid[0]), args)
