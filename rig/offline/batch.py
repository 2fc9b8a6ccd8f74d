"""Offline commands on logs: `rig analyze`, `rig sweep`, `rig compare` (their parser:
rig.cli.offline; `rig info`: rig.cli.info).

The work itself is rig.offline.analysis (prepare a log once, estimate many times); this module reads
options, fans the work out (rig.offline.executors: inline, process pool or Dask), shows progress and
prints tables. Several logs or a sweep give one summary table; one log gives the detailed one.
"""
from __future__ import annotations

import itertools
import json
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rig.offline.analysis import (AnalysisError, AnalysisOptions, PreparedLog, Result, estimate, frame_count, prepare,
                          profile_time)
from rig.offline.executors import PROGRESS_EVERY, open_executor, report_progress
from rig.log.reader import LogReader
from estimator.registry import list_settings
from rig.report.tables import METRIC_COLUMNS, fmt, format_table, metric_cells, metrics_table, summary_json, write_csv

# the one knob per estimator that trades noise against lag, swept by `rig compare --plot`
KNOBS: dict[str, tuple[str | None, tuple]] = {
    "smo": ("tau_p", (0.005, 0.01, 0.02, 0.05, 0.1, 0.2)),
    "stsmo": ("tau_p", (0.005, 0.01, 0.02, 0.05, 0.1, 0.2)),
    "kalman": ("q", (0.001, 0.01, 0.1, 1.0, 10.0, 100.0)),
    "fdls": (None, (None,)),
}


# ---- inputs --------------------------------------------------------------------------------

def expand_logs(items: list[str]) -> list[Path]:
    """Files as given; folders become every *.mcap below them, sorted."""
    logs: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.rglob("*.mcap"))
            if not found:
                raise AnalysisError(f"{path}: folder holds no .mcap logs")
            logs.extend(found)
        else:
            logs.append(path)
    return logs


def parse_grid(items: list[str] | None) -> list[dict[str, str]]:
    """`--set KEY=V1,V2 --set K2=...` -> every combination, in the order given (first key slowest)."""
    axes: dict[str, list[str]] = {}
    for item in items or []:
        key, sep, values = item.partition("=")
        listed = [v.strip() for v in values.split(",") if v.strip()]
        if not sep or not key.strip() or not listed:
            raise AnalysisError(f"--set {item!r}: expected KEY=V1,V2,..., e.g. --set tau_p=0.01,0.03,0.1")
        axes[key.strip()] = listed
    return [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())]


def parse_variant(spec: str) -> tuple[str, dict[str, str]]:
    """`smo:D=100:tau_p=0.05` -> ("smo", {"D": "100", "tau_p": "0.05"}): an estimator with settings."""
    name, *settings = spec.strip().split(":")
    grid = parse_grid(settings)
    if len(grid) != 1:
        raise AnalysisError(f"estimator {spec!r}: one value per setting, e.g. smo:D=100")
    return name, grid[0]


# ---- fan-out -------------------------------------------------------------------------------

Variant = tuple[str | None, dict]  # (estimator name or None for the log's own, overrides)


@dataclass(frozen=True)
class _Task:
    """One unit of batch work: prepare a log (path given) or reuse a prepared one, then run the
    numbered variants on it. Picklable, so it runs the same here, in a pool or on Dask."""

    log: int  # the log's index in the batch
    variants: tuple[tuple[int, Variant], ...]
    path: str | None = None
    options: AnalysisOptions | None = None
    prepared: PreparedLog | None = None


def _run_task(task: _Task, frames_done=None) -> tuple[PreparedLog | None, list[tuple[int, Result]]]:
    """(the log prepared here, or None if it came prepared; the numbered results)."""
    prepared = task.prepared
    if prepared is None:
        prepared = prepare(task.path, task.options, frames_done or _reporter(task.log))
    results = [(k, estimate(prepared, name, overrides)) for k, (name, overrides) in task.variants]
    return (prepared if task.prepared is None else None), results


def _reporter(key: int):
    """Frames done, sent to the batch's progress from a pool worker, at most once a second."""
    last = [0.0]

    def frames_done(n: int) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_EVERY:
            last[0] = now
            report_progress(key, n)

    return frames_done


class BatchProgress:
    """Frames and logs done, with an ETA; on a terminal only, and never with --quiet."""

    def __init__(self, label: str, paths: list[Path], image_topic: str | None, quiet: bool) -> None:
        from rig.cli.main import Progress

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


def run_batch(paths: list[Path], options: AnalysisOptions, variants: list[Variant], args,
              label: str) -> list[tuple[Path, PreparedLog | Exception, list[Result]]]:
    """Prepare every log once and run every variant on it, spread over the executor's workers.

    Work is a queue of tasks: one per log, then, with more workers than logs, the variants in
    chunks of their own. A local pool is kept a few tasks ahead while this process works the
    queue too; Dask gets everything at once. A log that cannot be read is reported in its row
    (its exception), not fatal to the others."""
    progress = BatchProgress(label, paths, options.image_topic, getattr(args, "quiet", False))
    executor = open_executor(getattr(args, "jobs", None), getattr(args, "scheduler", None),
                             len(paths) * len(variants))
    numbered = tuple(enumerate(variants))
    split = executor.workers > len(paths) and len(variants) > 1
    chunks = [numbered[k::executor.workers] for k in range(min(executor.workers, len(numbered)))] if split else []
    pending = deque(_Task(i, () if split else numbered, str(p), options) for i, p in enumerate(paths))
    progress.tasks = len(paths) * (1 + len(chunks))
    prepared: dict[int, PreparedLog | Exception] = {}
    results: dict[int, list[tuple[int, Result]]] = {i: [] for i in range(len(paths))}
    ahead = 2 * (executor.workers - 1) if executor.parent_works else len(paths) * (1 + len(chunks))
    in_flight: dict[Any, _Task] = {}

    def finished(task: _Task, outcome) -> None:
        """Book a task's outcome; a newly prepared log queues its variant chunks."""
        if task.path is None:  # a chunk of variants: its errors are the batch's (bad settings)
            results[task.log].extend(outcome[1])
            progress.task_done(key=task.log)
            return
        if isinstance(outcome, Exception):  # one unreadable log must not sink the batch
            prepared[task.log] = outcome
            progress.task_done(log_done=True, key=task.log)
            return
        log, found = outcome
        prepared[task.log] = log
        results[task.log].extend(found)
        pending.extend(_Task(task.log, chunk, prepared=log) for chunk in chunks)
        progress.task_done(len(log.track.t), log_done=True, key=task.log)  # its frames are all read

    def collect(futures) -> None:
        for future in futures:
            task = in_flight.pop(future)
            try:
                outcome = future.result()
            except Exception as error:
                if task.path is None:
                    raise
                outcome = error
            finished(task, outcome)

    try:
        while pending or in_flight:
            keep = 1 if executor.parent_works else 0  # a task for this process itself
            while len(pending) > keep and len(in_flight) < ahead:
                task = pending.popleft()
                in_flight[executor.submit(_run_task, task)] = task
            if pending and executor.parent_works:
                task = pending.popleft()
                try:
                    outcome = _run_task(task, lambda n, key=task.log: progress.frames(n, key))
                except Exception as error:
                    if task.path is None:
                        raise
                    outcome = error
                finished(task, outcome)
            elif in_flight:
                collect(executor.wait(in_flight, timeout=0.25))
            for key, n in executor.progress():
                progress.frames(n, key)
            collect(executor.done(in_flight))
    except BaseException:
        executor.close(abort=True)
        raise
    else:
        executor.close()
    finally:
        progress.done()
    return [(path, prepared[i], [r for _, r in sorted(results[i], key=lambda kr: kr[0])])
            for i, path in enumerate(paths)]


# ---- output --------------------------------------------------------------------------------

def _failure_code(rows) -> int:
    """0 if every log was analysed; else the CLI's code for the worst failure (2 bad input, 1 other)."""
    from rig.cli.main import _error_code

    codes = [_error_code(p) for _, p, _ in rows if isinstance(p, Exception)]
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
        from rig.report.tables import _clean

        print(json.dumps(_clean({"runs": out}), default=str))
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

def _overrides(args) -> dict:
    from rig.cli.main import _parse_set

    return _parse_set(args.set)


def cmd_analyze(args) -> int:
    options = AnalysisOptions.from_args(args)
    overrides = _overrides(args)
    logs = expand_logs(args.log)
    if len(logs) > 1:
        extra = [flag for flag, value in (("--plot", args.plot), ("--out", args.out)) if value]
        if extra:
            raise AnalysisError(f"{' and '.join(extra)} take one log; {len(logs)} logs were given")
        return _print_summary(run_batch(logs, options, [(None, overrides)], args, "analyze"), [], args)
    (path, prepared, results), = run_batch(logs, options, [(None, overrides)], args, "analyze")
    if isinstance(prepared, Exception):
        raise prepared
    result = results[0]
    track, context = prepared.track, prepared.context
    if args.out:
        _write_analysis_log(path, args, prepared, result)
    if args.csv:
        write_csv(sys.stdout if args.csv == "-" else args.csv, track.t, result.params, result.estimated)
    if args.plot:
        from rig.report.plots import plot_run

        plot_run(args.plot, f"{path.name}: {result.estimator} / {result.model}", profile_time(track, context),
                 result.params, result.estimated, prepared.expected, track.points, None, context.segments)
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
                                       "effective": result.settings, "source_log": str(path)})
            for i, frame in enumerate(reader.frames(args.image_topic)):
                k = row_of.get(i)
                if k is None:  # a frame dropped for a repeated stamp
                    continue
                rec.image(frame)
                pts = track.points[k]
                if context.calibration is not None:
                    rec.annotations(frame.t, frame.seq, context.calibration.to_pixels(pts))
                rec.features(frame.t, frame.seq, pts)
                rec.estimate(frame.t, frame.seq, result.model, result.estimator,
                             dict(zip(result.params, map(float, result.estimated[k]))), result.flags[k])
                if prepared.expected is not None:
                    rec.expected(frame.t, frame.seq, dict(zip(result.params, map(float, prepared.expected[k]))))


def cmd_sweep(args) -> int:
    grid = parse_grid(args.set)
    if not args.set:
        raise AnalysisError("rig sweep needs at least one --set KEY=V1,V2,...")
    logs = expand_logs(args.log)
    rows = run_batch(logs, AnalysisOptions.from_args(args), [(None, point) for point in grid], args, "sweep")
    return _print_summary(rows, list(grid[0]), args)


def cmd_compare(args) -> int:
    lineup = [parse_variant(spec) for spec in args.estimators.split(",") if spec.strip()]
    labels = [spec.strip() for spec in args.estimators.split(",") if spec.strip()]
    for name, _ in lineup:
        list_settings(name)
    variants: list[Variant] = list(lineup)
    sweep_of: list[tuple[int, Any]] = []  # (lineup index, knob value) of each extra variant
    if args.plot:
        for n, (name, settings) in enumerate(lineup):
            knob, values = KNOBS.get(name, (None, (None,)))
            for value in values:
                variants.append((name, {**settings, knob: value} if knob else dict(settings)))
                sweep_of.append((n, value))
    (path, prepared, results), = run_batch(expand_logs([args.log]), AnalysisOptions.from_args(args), variants,
                                           args, "compare")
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
            knob = KNOBS.get(lineup[n][0], (None,))[0]
            sweeps.setdefault(labels[n], (knob, []))[1].append((value, r.metrics))
        plot_tradeoff(args.plot, f"{Path(args.log).name}: RMSE against lag ({model})", sweeps)
        matched = matched_lag_table(sweeps, results[0].params)
    if args.json:
        from rig.report.tables import _clean

        print(json.dumps(_clean({"model": model, "frames": frames, "estimators": rows,
                                 "settings": {label: r.settings for label, r in zip(labels, results)}}), default=str))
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


def matched_lag_table(sweeps: dict[str, tuple[str | None, list]], params: tuple[str, ...]) -> str:
    """Each estimator at the lags the others reach: the lowest RMSE of each parameter among its
    knob values that lag no more than the budget (the lags of the first estimator's sweep)."""
    from rig.core.metrics import best_within_lag, effective_lag

    first = next(iter(sweeps.values()))[1]
    table = [["param", "lag <= ms", *sweeps]]
    for param in params:
        budgets = sorted({round(effective_lag(m, param), 4) for _, m in first if param in m} - {0.0})
        for budget in budgets:
            row = [param, fmt(1e3 * budget, 3)]
            for knob, sweep in sweeps.values():
                best = best_within_lag(sweep, param, budget)
                row.append("-" if best is None else fmt(best[1]["rmse"]) + (f" ({knob}={best[0]:g})" if knob else ""))
            table.append(row)
    return format_table(table, left=2)
