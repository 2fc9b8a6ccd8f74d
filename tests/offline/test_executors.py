"""The local pool's contract: futures behave as concurrent.futures', submit() hands work to a
feeder thread (so the caller is not held while the fork server starts), and an abort leaves no
task running and no process behind."""
from __future__ import annotations

import os
import time
from pathlib import Path

import psutil
import pytest

from rig.offline.executors import InlineExecutor, LocalPool


def _square(x: int) -> int:
    return x * x


def _fail(message: str) -> None:
    raise ValueError(message)


def _sleep(seconds: float) -> int:
    time.sleep(seconds)
    return os.getpid()


def _sleep_named(folder: str, seconds: float) -> int:
    """_sleep, having first left the worker's pid as a file name in folder (how a test learns
    which processes run its tasks without the pool's internals)."""
    (Path(folder) / str(os.getpid())).touch()
    return _sleep(seconds)


def test_pool_results_and_errors_come_back_like_inline():
    pool = LocalPool(2)
    try:
        futures = [pool.submit(_square, k) for k in range(6)]
        failing = pool.submit(_fail, "bad settings")
        done = set()
        while len(done) < 7:
            done.update(pool.wait(set(futures + [failing]) - done, timeout=10.0))
        assert [f.result() for f in futures] == [InlineExecutor().submit(_square, k).result() for k in range(6)]
        with pytest.raises(ValueError, match="bad settings"):
            failing.result()
    finally:
        pool.close()


def test_submit_returns_before_the_pool_has_started():
    """The first process start waits for the fork server's preload; submit() must not."""
    pool = LocalPool(2)
    try:
        future = pool.submit(_sleep, 0.0)
        assert not future.done()  # handed on, not run in the caller
        assert future.result(timeout=30.0) != os.getpid()
    finally:
        pool.close()


def test_abort_cancels_what_has_not_started_and_ends_the_workers(tmp_path):
    pool = LocalPool(2)
    futures = [pool.submit(_sleep_named, str(tmp_path), 5.0) for _ in range(4)]
    deadline = time.monotonic() + 30.0
    while not any(tmp_path.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.01)
    workers = [psutil.Process(int(p.name)) for p in tmp_path.iterdir()]  # a task has started in each
    assert workers
    started = time.monotonic()
    pool.close(abort=True)
    assert time.monotonic() - started < 4.0  # did not wait for the 5 s tasks
    for future in futures:  # cancelled, or failed because its worker was terminated: no result
        assert future.done()
        assert future.cancelled() or future.exception(timeout=0) is not None
    _, alive = psutil.wait_procs(workers, timeout=5.0)  # the fork server's children: gone once it reaps them
    assert not alive


def test_batch_command_lines_start_the_fork_server_early(tmp_path):
    from rig.cli.main import build_parser
    from rig.cli.offline import may_pool

    def _may_pool(argv: list[str]) -> bool:
        return may_pool(build_parser().parse_args(argv))

    log, folder = tmp_path / "a.mcap", tmp_path / "logs"
    log.write_bytes(b"")
    folder.mkdir()
    assert _may_pool(["analyze", str(folder)])
    assert _may_pool(["analyze", str(log), str(log)])
    assert _may_pool(["compare", str(log)]) and _may_pool(["sweep", str(log), "--set", "tau_p=0.1,0.2"])
    assert not _may_pool(["analyze", str(log)])  # one log: analysed in this process
    assert not _may_pool(["analyze", str(folder), "--jobs", "1"])
    assert not _may_pool(["analyze", str(folder), "--jobs=1"])
    assert not _may_pool(["compare", str(log), "--scheduler", "tcp://127.0.0.1:8786"])
    run = build_parser().parse_args(["run", "protocols/translation_x.py"])
    assert not getattr(run.func, "__qualname__", "").startswith("rig.cli.analyze")  # not a pooled command
