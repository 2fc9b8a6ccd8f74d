"""Where batch work runs: inline, a local process pool, or a Dask distributed cluster.

The analysis stages are plain functions of picklable arguments, so all three give identical
results; only the wall time differs. Every executor has the same calls, submit(), wait() and
done(), with concurrent.futures semantics (result() re-raises the task's exception).
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import queue
import signal
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Iterable, Protocol

from ground.errors import BadInput


class Executor(Protocol):
    workers: int  # how many tasks run at once, this process included where it takes a share
    parent_works: bool  # the caller runs tasks itself too, beside `workers - 1` processes

    def submit(self, fn: Callable, *args: Any) -> Any: ...

    def wait(self, futures: Iterable[Any], timeout: float) -> list[Any]:
        """Block until at least one of the futures is done or timeout s pass; the done ones."""
        ...

    def done(self, futures: Iterable[Any]) -> list[Any]:
        """The futures already done (no waiting)."""
        ...

    def progress(self) -> list[tuple[Any, int]]:
        """(key, count) reports that tasks sent with report_progress since the last call."""
        ...

    def close(self, abort: bool = False) -> None: ...


def available_cores() -> int:
    """Cores this process may run on (its affinity mask, e.g. under taskset or a CI quota)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


class _Done:
    """An already-computed future (inline execution)."""

    def __init__(self, fn: Callable, args: tuple) -> None:
        try:
            self._value, self._error = fn(*args), None
        except Exception as error:  # re-raised by result(), like a pool's future
            self._value, self._error = None, error

    def result(self) -> Any:
        if self._error is not None:
            raise self._error
        return self._value


class InlineExecutor:
    """Runs each task in this process at submit(): no start-up cost, frame-level progress possible."""

    workers = 1
    parent_works = True

    def submit(self, fn: Callable, *args: Any) -> _Done:
        return _Done(fn, args)

    def wait(self, futures: Iterable[Any], timeout: float) -> list[Any]:
        return list(futures)

    def done(self, futures: Iterable[Any]) -> list[Any]:
        return list(futures)

    def progress(self) -> list[tuple[Any, int]]:
        return []

    def close(self, abort: bool = False) -> None:
        pass


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc mallopt parameters
_MALLOC_THRESHOLD = 32 * 1024 * 1024  # bytes: frame buffers and decompressed chunks stay on the heap


_PROGRESS: Any = None  # in a pool worker: the queue its progress reports go to
_TASK = threading.local()  # on a Dask worker: the running task's progress queue (tasks share a worker)
PROGRESS_EVERY = 1.0  # s between a running task's progress reports


def report_progress(key: Any, count: int) -> None:
    """From inside a task: `count` units of task `key` are done (a no-op when run inline)."""
    target = getattr(_TASK, "progress", None) or _PROGRESS
    if target is not None:
        target.put_nowait((key, count))


def tune_worker(progress_queue: Any = None, local: bool = False) -> None:
    """Set up a worker process for frame-heavy work.

    - Several workers share the cores: OpenCV's own thread pool would only make them fight, so
      OpenCV runs single-threaded.
    - Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which makes glibc mmap and unmap
      every frame-sized buffer, which slows `rig analyze` several-fold (docs/findings.md).
      Explicit thresholds keep such buffers on the heap. No effect off glibc.
    - `local` (a LocalPool's worker): Ctrl-C reaches the whole process group, so the worker
      ignores it (the parent stops the pool and says `rig: interrupted`) and prints no traceback.
      A Dask worker is the user's own process, its Ctrl-C left as it is."""
    import ctypes
    import ctypes.util

    if local:
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    import cv2

    global _PROGRESS
    _PROGRESS = progress_queue
    cv2.setNumThreads(1)
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.mallopt(_M_TRIM_THRESHOLD, _MALLOC_THRESHOLD)
        libc.mallopt(_M_MMAP_THRESHOLD, _MALLOC_THRESHOLD)
    except (OSError, AttributeError):
        pass


class LocalPool:
    """A process pool on this machine, `workers - 1` processes beside the caller, which works too.

    The caller taking a share hides the pool's start-up (~0.6-0.8 s: the fork server importing
    the analysis modules and loading the compiled kernels) behind work already under way. For
    that, submit() never blocks: the first process start waits for the fork server's preload, so
    a feeder thread hands the tasks to the pool while the caller gets on with its own.

    Workers come from a fork server that has imported the analysis modules but run nothing:
    forking this process instead would copy OpenCV's thread pool mid-use, and a worker touching it
    deadlocks (seen: cv2.setNumThreads in a forked child hangs in pthread_cond_destroy)."""

    def __init__(self, workers: int) -> None:
        context = _pool_context()
        _ensure_fork_server(context)
        self.workers = workers
        self.parent_works = True
        self._progress = context.Queue()
        self._pool = cf.ProcessPoolExecutor(max_workers=max(workers - 1, 1), mp_context=context,
                                            initializer=tune_worker, initargs=(self._progress, True))
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()
        self._feeder = threading.Thread(target=self._feed, name="pool feeder", daemon=True)
        self._feeder.start()

    def submit(self, fn: Callable, *args: Any) -> cf.Future:
        future: cf.Future = cf.Future()
        self._outbox.put((future, fn, args))
        return future

    def _feed(self) -> None:
        while (item := self._outbox.get()) is not None:
            future, fn, args = item
            if not future.set_running_or_notify_cancel():
                continue  # cancelled before it reached the pool (an abort)
            try:
                inner = self._pool.submit(fn, *args)
            except Exception as error:  # the pool broke or was shut down
                future.set_exception(error)
                continue
            inner.add_done_callback(lambda done, outer=future: _pass_on(done, outer))

    def wait(self, futures: Iterable[Any], timeout: float) -> list[Any]:
        return list(cf.wait(list(futures), timeout=timeout, return_when=cf.FIRST_COMPLETED).done)

    def done(self, futures: Iterable[Any]) -> list[Any]:
        return [f for f in futures if f.done()]

    def progress(self) -> list[tuple[Any, int]]:
        reports = []
        while True:
            try:
                reports.append(self._progress.get_nowait())
            except queue.Empty:
                return reports

    def close(self, abort: bool = False) -> None:
        """Wait for the workers; on abort (Ctrl-C, an error) stop them now instead of letting the
        running tasks finish a log each."""
        if abort:
            while True:  # tasks the feeder has not handed on yet never start
                try:
                    item = self._outbox.get_nowait()
                except queue.Empty:
                    break
                if item is not None:
                    item[0].cancel()
        self._outbox.put(None)
        self._feeder.join(timeout=None if not abort else 5.0)
        if abort:
            for process in list(getattr(self._pool, "_processes", {}).values()):  # no public handle
                process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=True)


def _pool_context():
    """The pool's multiprocessing context: a fork server preloading rig.offline.worker_preload, else spawn."""
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if context.get_start_method() == "forkserver":
        context.set_forkserver_preload(["rig.offline.worker_preload"])
    return context


def start_fork_server() -> None:
    """Start the pool's fork server now, without waiting for it.

    It then loads the analysis modules (~0.6 s) while this process loads its own, instead of
    after: on 8 logs on 2 cores the pool's first worker starts that much sooner. Harmless if no
    pool follows (the server idles, and ends with this process)."""
    if available_cores() > 1:
        _ensure_fork_server(_pool_context())


def _ensure_fork_server(context) -> None:
    """Start the context's fork server unless it runs (or the context spawns), importing the same
    rig as this process.

    Python 3.11's fork server ignores the sys.path it is sent and runs as `python -c`, i.e. with
    the working directory first on its path: a folder named rig/ or estimator/ where the user
    stands was imported in place of rig's own (seen: a worker running another checkout's code).
    So it starts with PYTHONSAFEPATH (-P: the working directory off its path) and with the folder
    this process's rig came from first on PYTHONPATH. The workers fork from it.

    It starts with SIGINT blocked (a signal mask survives fork and exec): a terminal's Ctrl-C
    reaches the whole process group, and one arriving in the server's first instants, before its
    preload ignores SIGINT, killed it or printed a KeyboardInterrupt traceback. Blocked, it stays
    pending until the preload's SIG_IGN discards it. The workers ignore SIGINT already; this
    process's own mask is put back at once, so its Ctrl-C is only held for the fork."""
    if context.get_start_method() != "forkserver":
        return
    from multiprocessing import forkserver, resource_tracker

    here = str(Path(__file__).resolve().parents[1])
    wanted = {"PYTHONSAFEPATH": "1",
              "PYTHONPATH": os.pathsep.join([here, *filter(None, [os.environ.get("PYTHONPATH")])])}
    saved = {key: os.environ.get(key) for key in wanted}
    os.environ.update(wanted)
    resource_tracker.ensure_running()  # first: starting it unblocks SIGINT (Python blocks it, then SIG_UNBLOCKs)
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for key, value in saved.items():
            if value is None:
                del os.environ[key]
            else:
                os.environ[key] = value


def _pass_on(inner: cf.Future, outer: cf.Future) -> None:
    """Copy a pool future's outcome to the future submit() returned."""
    if inner.cancelled():  # outer is already running (the feeder marked it so): it can only fail
        outer.set_exception(cf.CancelledError())
        return
    error = inner.exception()
    if error is not None:
        outer.set_exception(error)
    else:
        outer.set_result(inner.result())


class DaskCluster:
    """Tasks on a running Dask distributed scheduler (its workers must have rig installed)."""

    def __init__(self, address: str, timeout: float = 10.0) -> None:
        try:
            from distributed import Client, Queue
        except ImportError:
            raise BadInput("--scheduler needs Dask distributed: pip install 'rig[cluster]'") from None
        try:
            self._client = Client(address, timeout=timeout, set_as_default=False)
        except OSError as error:
            raise ConnectionError(f"cannot reach the Dask scheduler at {address}: {error}") from None
        self.workers = max(1, sum(w.get("nthreads", 1) for w in self._client.scheduler_info()["workers"].values()))
        self.parent_works = False  # the cluster's workers do it all
        self._client.run(tune_worker)  # Dask starts its workers fresh (spawn), so this is safe there
        self._progress = Queue(f"rig-progress-{uuid.uuid4().hex}", client=self._client)

    def submit(self, fn: Callable, *args: Any) -> Any:
        return self._client.submit(_reporting_to, self._progress.name, fn, *args, pure=False)

    def wait(self, futures: Iterable[Any], timeout: float) -> list[Any]:
        """Polls: distributed.wait wants a default client, and rig's is not one (set_as_default=False)."""
        futures, deadline = list(futures), time.monotonic() + timeout
        while True:
            done = self.done(futures)
            if done or time.monotonic() >= deadline:
                return done
            time.sleep(0.02)

    def done(self, futures: Iterable[Any]) -> list[Any]:
        return [f for f in futures if f.done()]

    def progress(self) -> list[tuple[Any, int]]:
        try:
            return [tuple(report) for report in self._progress.get(batch=True)]
        except Exception:  # progress is a nicety: a busy or lost scheduler shows up in the results
            return []

    def close(self, abort: bool = False) -> None:
        """Disconnect; the scheduler forgets this client's tasks (and cancels them) when it goes."""
        try:
            self._progress.close()
        except Exception:
            pass
        self._client.close()


class _SchedulerQueue:
    """A Dask worker's end of the client's progress queue (a queue on the scheduler)."""

    def __init__(self, name: str) -> None:
        from distributed import Queue

        self._queue = Queue(name)

    def put_nowait(self, item: tuple) -> None:
        try:
            self._queue.put(list(item), timeout=1.0)
        except Exception:
            pass  # never fail a task over its progress report


def _reporting_to(queue_name: str, fn: Callable, *args: Any) -> Any:
    """Run a task on a Dask worker with its report_progress() calls going to the client's queue."""
    _TASK.progress = _SchedulerQueue(queue_name)
    try:
        return fn(*args)
    finally:
        _TASK.progress = None


def open_executor(jobs: int | None, scheduler: str | None, tasks: int, connect_timeout: float = 10.0) -> Executor:
    """A Dask client when a scheduler is named (given up after connect_timeout s); else a pool of
    `jobs` processes (default: every core this process may use), or inline when only one process
    would work anyway."""
    if scheduler:
        return DaskCluster(scheduler, connect_timeout)
    if jobs is not None and jobs < 1:
        raise BadInput(f"--jobs {jobs}: must be >= 1")
    workers = min(jobs or available_cores(), max(tasks, 1))
    return InlineExecutor() if workers <= 1 else LocalPool(workers)
