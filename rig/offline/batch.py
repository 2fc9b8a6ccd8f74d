"""Batches of re-analyses: every variant (estimator + settings) on every log, each log read once.

The work itself is rig.offline.analysis (prepare a log once, estimate many times); this module
fans it out (rig.offline.executors: inline, process pool or Dask) and gathers the results in
order. It knows nothing of argparse or terminals: progress goes to a BatchObserver.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from rig.offline.analysis import AnalysisError, AnalysisOptions, PreparedLog, Result, estimate, prepare
from rig.core.throttle import Throttle
from rig.offline.executors import PROGRESS_EVERY, open_executor, report_progress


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


# ---- fan-out -------------------------------------------------------------------------------

Variant = tuple[str | None, dict]  # (estimator name or None for the log's own, overrides)


class BatchObserver:
    """What run_batch tells about its progress; this one ignores it (the CLI's draws a bar)."""

    tasks = 0  # set by run_batch: how many tasks the batch has

    def frames(self, n: int, key: int) -> None:
        """Frames done so far of log number `key` while it is being prepared."""

    def task_done(self, frames: int = 0, log_done: bool = False, key: int | None = None) -> None:
        """A task finished; `frames` and `log_done` when it read a whole log."""

    def done(self) -> None:
        """The batch ended (also on an error)."""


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
    due = Throttle(PROGRESS_EVERY)

    def frames_done(n: int) -> None:
        if due():
            report_progress(key, n)

    return frames_done


Row = tuple[Path, "PreparedLog | Exception", list[Result]]


def run_batch(paths: list[Path], options: AnalysisOptions, variants: list[Variant], *, jobs: int | None = None,
              scheduler: str | None = None, connect_timeout: float = 10.0,
              progress: BatchObserver | None = None,
              on_interrupt: Callable[[list[Row]], None] | None = None) -> list[Row]:
    """Prepare every log once and run every variant on it, spread over the executor's workers.

    Work is a queue of tasks: one per log, then, with more workers than logs, the variants in
    chunks of their own. A local pool is kept a few tasks ahead while this process works the
    queue too; Dask gets everything at once. A log that cannot be read is reported in its row
    (its exception), not fatal to the others. On Ctrl-C, on_interrupt gets the rows of the logs
    finished by then (every variant done) before the interrupt goes on."""
    progress = progress if progress is not None else BatchObserver()
    executor = open_executor(jobs, scheduler, len(paths) * len(variants), connect_timeout)
    batch = _Batch(paths, options, variants, executor, progress)
    try:
        rows = batch.run()
    except BaseException as stop:
        executor.close(abort=True)
        progress.done()
        if isinstance(stop, KeyboardInterrupt) and on_interrupt is not None:
            on_interrupt(batch.finished_rows(len(variants)))
        raise
    executor.close()
    progress.done()
    return rows


class _Batch:
    """One batch's task queue and bookkeeping (run_batch's state, so each step is a method)."""

    def __init__(self, paths: list[Path], options: AnalysisOptions, variants: list[Variant], executor,
                 progress: BatchObserver) -> None:
        self.paths, self.executor, self.progress = paths, executor, progress
        numbered = tuple(enumerate(variants))
        split = executor.workers > len(paths) and len(variants) > 1
        self.chunks = ([numbered[k::executor.workers] for k in range(min(executor.workers, len(numbered)))]
                       if split else [])
        self.pending = deque(_Task(i, () if split else numbered, str(p), options) for i, p in enumerate(paths))
        progress.tasks = len(paths) * (1 + len(self.chunks))
        self.prepared: dict[int, PreparedLog | Exception] = {}
        self.results: dict[int, list[tuple[int, Result]]] = {i: [] for i in range(len(paths))}
        self.ahead = 2 * (executor.workers - 1) if executor.parent_works else progress.tasks
        self.in_flight: dict[Any, _Task] = {}

    def run(self) -> list[Row]:
        executor = self.executor
        while self.pending or self.in_flight:
            self._submit_ahead()
            if self.pending and executor.parent_works:
                self._work_one_here()
            elif self.in_flight:
                self._collect(executor.wait(self.in_flight, timeout=0.25))
            for key, n in executor.progress():
                self.progress.frames(n, key)
            self._collect(executor.done(self.in_flight))
        return [(path, self.prepared[i], [r for _, r in sorted(self.results[i], key=lambda kr: kr[0])])
                for i, path in enumerate(self.paths)]

    def finished_rows(self, variants: int) -> list[Row]:
        """The rows of the logs whose every task is done (an unreadable log's too), in log order."""
        done = [i for i, p in enumerate(self.paths) if i in self.prepared and
                (isinstance(self.prepared[i], Exception) or len(self.results[i]) == variants)]
        return [(self.paths[i], self.prepared[i], [r for _, r in sorted(self.results[i], key=lambda kr: kr[0])])
                for i in done]

    def _submit_ahead(self) -> None:
        """Keep the workers a few tasks ahead, leaving one task for this process if it works too."""
        keep = 1 if self.executor.parent_works else 0
        while len(self.pending) > keep and len(self.in_flight) < self.ahead:
            task = self.pending.popleft()
            self.in_flight[self.executor.submit(_run_task, task)] = task

    def _work_one_here(self) -> None:
        task = self.pending.popleft()
        try:
            outcome = _run_task(task, lambda n, key=task.log: self.progress.frames(n, key))
        except Exception as error:
            if task.path is None:
                raise
            outcome = error
        self._finished(task, outcome)

    def _collect(self, futures) -> None:
        for future in futures:
            task = self.in_flight.pop(future)
            try:
                outcome = future.result()
            except Exception as error:
                if task.path is None:
                    raise
                outcome = error
            self._finished(task, outcome)

    def _finished(self, task: _Task, outcome) -> None:
        """Book a task's outcome; a newly prepared log queues its variant chunks."""
        if task.path is None:  # a chunk of variants: its errors are the batch's (bad settings)
            self.results[task.log].extend(outcome[1])
            self.progress.task_done(key=task.log)
            return
        if isinstance(outcome, Exception):  # one unreadable log must not sink the batch
            self.prepared[task.log] = outcome
            self.progress.task_done(log_done=True, key=task.log)
            return
        log, found = outcome
        self.prepared[task.log] = log
        self.results[task.log].extend(found)
        self.pending.extend(_Task(task.log, chunk, prepared=log) for chunk in self.chunks)
        self.progress.task_done(len(log.track.t), log_done=True, key=task.log)  # its frames are all read


