"""drivers.isolated: a driver in a child process; its crash is a clear StageError, not the rig's."""
from __future__ import annotations

import os
import time

import psutil
import pytest

from drivers.clock import MonotonicClock, VirtualClock
from drivers.interfaces import LimitError, StageError
from drivers.isolated import IsolatedStage


def journal_stage(tmp_path, **options) -> tuple[IsolatedStage, object]:
    journal = tmp_path / "journal.txt"
    stage = IsolatedStage("journal", MonotonicClock(), "tests.helpers.isolated_fakes", "JournalStage", str(journal), **options)
    return stage, journal


def calls(journal) -> list[str]:
    return [line.split(" pid=")[0] for line in journal.read_text().splitlines()] if journal.exists() else []


def wait_for(journal, call: str, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while call not in calls(journal):
        assert time.monotonic() < deadline, f"{call!r} never reached the child: {calls(journal)}"
        time.sleep(0.01)


def test_calls_are_forwarded_to_the_driver_in_a_child_process(tmp_path):
    stage, journal = journal_stage(tmp_path)
    try:
        assert stage.name == "journal"
        stage.connect()
        assert stage.limits() == "limits"
        stage.move_to((0.1, 0.2, 0.0, 0.0), timeout=7.0)
        [sample] = stage.poll()
        assert sample.pose == (1.0, 2.0, 3.0, 0.5)
        assert abs(sample.t - time.monotonic()) < 1.0  # the same monotonic time base in both processes
        assert stage.describe()["pid"] != os.getpid()
    finally:
        stage.close()
    assert calls(journal) == ["connect", "limits", "move_to [0.1, 0.2, 0.0, 0.0] 7", "poll", "stop", "close"]
    stage.close()  # idempotent


def test_driver_errors_keep_their_kind_and_message(tmp_path):
    stage, _ = journal_stage(tmp_path)
    try:
        with pytest.raises(LimitError, match="exceeds the 1 m/s limit"):
            stage.check("too fast")
        with pytest.raises(StageError, match="refused the trajectory"):
            stage.start("fault", 0.0)
        with pytest.raises(StageError, match="journal: KeyError: 'no such axis'"):
            stage.start("bug", 0.0)
        stage.connect()  # the child is still serving
    finally:
        stage.close()


def test_a_crash_in_the_driver_is_a_stage_error_naming_the_signal(tmp_path):
    stage, journal = journal_stage(tmp_path, crash_in="poll")
    try:
        stage.connect()
        with pytest.raises(StageError, match="driver process died \\(killed by SIGSEGV\\)"):
            stage.poll()
        with pytest.raises(StageError, match="died"):
            stage.actual()
    finally:
        stage.close()  # bounded, no error: the child is gone


def test_stop_does_not_wait_for_a_busy_call(tmp_path, monkeypatch):
    import threading

    monkeypatch.setattr("drivers.isolated.CALL_TIMEOUT", 0.5)
    stage, journal = journal_stage(tmp_path, hang_in="move_to")
    raised = []

    def move() -> None:
        with pytest.raises(StageError, match="did not answer move_to"):
            stage.move_to((0, 0, 0, 0), 0.5)
        raised.append(True)

    mover = threading.Thread(target=move)
    mover.start()
    wait_for(journal, "move_to [0, 0, 0, 0] 0.5")
    started = time.monotonic()
    stage.stop()  # while move_to holds the pipe
    assert time.monotonic() - started < 0.05
    wait_for(journal, "stop")
    mover.join(timeout=20)
    assert raised  # the hung call timed out and the child was ended
    stage.close()


def test_a_hung_driver_times_out_and_is_ended(tmp_path, monkeypatch):
    monkeypatch.setattr("drivers.isolated.CALL_TIMEOUT", 0.5)
    stage, _ = journal_stage(tmp_path, hang_in="poll")
    with pytest.raises(StageError, match="did not answer poll within 0.5 s"):
        stage.poll()
    stage.close()
    assert not psutil.pid_exists(stage.driver_pid)  # ended and reaped


def test_the_child_stops_and_closes_the_driver_when_the_rig_goes_away(tmp_path):
    stage, journal = journal_stage(tmp_path)
    stage.connect()
    stage._conn.close()  # as if the rig process had died
    wait_for(journal, "close")
    assert calls(journal)[-2:] == ["stop", "close"]
    stage._process.join(timeout=5)
    assert stage._process.exitcode == 0


def test_a_virtual_clock_is_refused_before_any_process_starts():
    with pytest.raises(StageError, match="needs a real clock"):
        IsolatedStage("ur:127.0.0.1", VirtualClock(), "drivers.ur.stage", "URStage", "127.0.0.1")
