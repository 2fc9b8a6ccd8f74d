"""rig.core.host and rig.core.collector against the real kernel and interpreter: a loop starved by a
busy program on its CPU is counted starved, the same loop alone is not; priority is asked for and
given back; the collector is frozen, quieter and timed during a loop and restored after."""
from __future__ import annotations

import gc
import os
import subprocess
import sys
import threading
import time

import pytest

from drivers import realtime
from drivers.realtime import raised_priority
from rig.core import host
from rig.core.collector import RUN_THRESHOLDS, quiet_collector
from rig.core.host import Overruns, RunQueueWait, starvation, starvation_line

pytestmark = pytest.mark.skipif(not RunQueueWait().available, reason="needs Linux's per-thread schedstat")


def _spin(seconds: float) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def _loop_counts(cpu: int, hog: bool) -> host.OverrunCounts:
    """6 cycles of 2 ms of CPU work against a 10 ms deadline, on one CPU at nice 19, with or
    without a busy program at normal priority on that CPU."""
    busy = None
    if hog:
        busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        os.sched_setaffinity(busy.pid, {cpu})
    result = []

    def loop() -> None:
        os.sched_setaffinity(0, {cpu})
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        overruns = Overruns(0.010)
        for _ in range(6):
            overruns.begin()
            _spin(0.002)
            overruns.end()
        overruns.close()
        result.append(overruns.counts)

    try:
        time.sleep(0.2)  # the hog is running
        thread = threading.Thread(target=loop)
        thread.start()
        thread.join(60)
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    return result[0]


@pytest.mark.slow
def test_a_loop_starved_by_a_busy_program_is_counted_starved_and_alone_it_is_not():
    cpu = sorted(os.sched_getaffinity(0))[-1]
    starved = _loop_counts(cpu, hog=True)
    assert starved.measured and starved.cycles == 6
    assert starved.late >= 3 and starved.starved >= 3  # nice 19 beside nice 0: ~1.5 % of the CPU
    assert starved.run_queue_wait_s > 0.5 * (starved.longest_s - 0.010)
    assert starved.longest_starved_s == pytest.approx(starved.longest_s)
    alone = _loop_counts(cpu, hog=False)
    # alone, a cycle is late only when something else of the machine took the CPU: then it is starved
    assert alone.late == alone.starved


def test_a_slow_loop_is_late_but_not_starved():
    overruns = Overruns(0.001)
    overruns.cycle(0.010, 0.0)  # 10 ms of its own work, no wait for a CPU
    overruns.cycle(0.010, 0.006)  # the wait covers most of the 9 ms overrun
    overruns.cycle(0.0005, 0.0)
    c = overruns.counts
    assert (c.cycles, c.late, c.starved) == (3, 2, 1) and c.longest_s == 0.010


def test_starvation_of_a_record_counts_the_frame_loops_only():
    overruns = {"grab": {"starved": 2, "longest_starved_s": 0.08}, "frame_loop": {"starved": 1, "longest_starved_s": 0.2},
                "live_sender": {"starved": 9, "longest_starved_s": 1.0}}
    assert starvation(overruns) == (3, 0.2) and starvation({}) == (0, 0.0)
    assert starvation_line(3, 0.2) == "the host missed 3 frame deadlines, longest 200 ms: other programs were using the CPU"
    assert starvation_line(0, 0.0) == ""


def test_priority_is_asked_for_and_given_back():
    thread = threading.get_native_id()
    before = os.sched_getscheduler(thread), os.getpriority(os.PRIO_PROCESS, thread)
    with raised_priority() as got:
        assert got.startswith(("SCHED_FIFO", "nice", "normal"))
        if got.startswith("SCHED_FIFO"):
            assert os.sched_getscheduler(thread) == os.SCHED_FIFO
    assert (os.sched_getscheduler(thread), os.getpriority(os.PRIO_PROCESS, thread)) == before


def test_priority_falls_back_quietly_when_not_permitted(monkeypatch):
    def refused(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refused)
    monkeypatch.setattr(realtime.os, "setpriority", refused)
    with raised_priority() as got:
        assert got == "normal (neither real-time scheduling nor a raised priority is permitted)"


def test_the_collector_is_frozen_quiet_and_timed_during_a_loop_and_restored_after():
    before = gc.get_threshold()
    with quiet_collector() as counts:
        assert gc.get_threshold() == RUN_THRESHOLDS and counts.frozen > 0 and gc.get_freeze_count() > 0
        cycle = []
        cycle.append(cycle)
        del cycle
        gc.collect(2)
    assert gc.get_threshold() == before and gc.get_freeze_count() == 0
    assert counts.collections[2] == 1 and counts.longest_s[2] > 0 and counts.total_s >= counts.longest_s[2]


@pytest.mark.slow
def test_a_shared_loop_is_judged_on_the_wait_of_every_thread_measured():
    """A real-time thread waits for the interpreter lock behind a starved one: the starved thread's
    run-queue wait is what explains its late cycle."""
    cpu = sorted(os.sched_getaffinity(0))[-1]
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    os.sched_setaffinity(busy.pid, {cpu})
    opened, release = threading.Event(), threading.Event()
    spins = [0]

    def starved() -> None:  # measured, at nice 19 beside the hog on its CPU, spinning for CPU time
        os.sched_setaffinity(0, {cpu})
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        wait = RunQueueWait()
        opened.set()
        while not release.is_set():
            _spin(0.001)
            spins[0] += 1
        wait.close()

    thread = threading.Thread(target=starved)
    try:
        time.sleep(0.2)
        thread.start()
        opened.wait(10)
        own, shared = Overruns(0.010), Overruns(0.010, shared=True)
        own.begin(), shared.begin()
        time.sleep(0.5)  # this thread sleeps: it waits for no CPU, the other one does
        ran = spins[0]
        while spins[0] == ran:  # the kernel adds up a thread's wait when it next runs
            time.sleep(0.01)
        own.end(), shared.end()
    finally:
        release.set()
        thread.join(60)
        busy.kill()
        busy.wait()
    assert own.counts.late == 1 and own.counts.starved == 0
    assert shared.counts.late == 1 and shared.counts.starved == 1, (shared.counts, spins)
