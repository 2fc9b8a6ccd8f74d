"""The host's share of the CPU as a real-time loop sees it: asking for priority, counting overruns.

A loop that misses its deadline was either slow itself or not running: Linux counts, per thread,
the time it spent ready on a run queue while other programs had the CPU (/proc/thread-self/schedstat,
second field). An `Overruns` counter reads it around each cycle, so a log can say "the host missed
N deadlines: other programs were using the CPU" from a measurement, not a guess. A Python thread
also waits for the interpreter lock, and a thread at real-time priority waits for it behind one at
normal priority that the host has descheduled; so a loop's cycles can be judged on the run-queue
wait of every thread measured in this process (shared=True), not its own alone. Where the file is
missing (not Linux, no schedstats) the wait reads as zero and nothing is blamed on the host.

Priority for these loops is asked for with drivers.realtime.raised_priority, the one place rig asks.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import asdict, dataclass

STARVED_SHARE = 0.5  # a late cycle is starved when the run-queue wait covers this part of its overrun
FRAME_LOOPS = ("grab", "frame_loop")  # the loops (of a `capture_path` record's overruns) whose late cycles cost frames


class RunQueueWait:
    """The calling thread's time spent waiting for a CPU (s) since the thread started.

    Opened on the thread it measures (/proc/thread-self names the opener); read with pread, so a
    reading costs a system call and no Python file object."""

    def __init__(self) -> None:
        try:
            self._fd: int | None = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
            self.read()
        except (OSError, ValueError, IndexError):
            self.close()
            return
        with _OPEN_LOCK:
            _OPEN.add(self)

    @property
    def available(self) -> bool:
        return self._fd is not None

    def read(self) -> float:
        if self._fd is None:
            return 0.0
        return int(os.pread(self._fd, 128, 0).split()[1]) * 1e-9

    def close(self) -> None:
        with _OPEN_LOCK:
            _OPEN.discard(self)
        if getattr(self, "_fd", None) is not None:
            os.close(self._fd)
        self._fd = None


_OPEN: set[RunQueueWait] = set()  # the threads measured now, which share this interpreter's lock
_OPEN_LOCK = threading.Lock()


def process_wait() -> float:
    """The run-queue wait (s) of every thread measured now, summed (a thread that ended without
    closing its clock reads as gone and is dropped)."""
    total = 0.0
    with _OPEN_LOCK:
        for wait in list(_OPEN):
            try:
                total += wait.read()
            except OSError:
                _OPEN.discard(wait)
    return total


@dataclass
class OverrunCounts:
    """What one loop saw: cycles over their deadline, the longest cycle, and how many of the late
    ones the host starved (the thread waited for a CPU for most of the overrun)."""

    cycles: int = 0
    late: int = 0
    longest_s: float = 0.0
    starved: int = 0
    longest_starved_s: float = 0.0
    run_queue_wait_s: float = 0.0  # waited for a CPU during the late cycles (shared: all threads measured)
    measured: bool = False  # the run-queue wait could be read on this host

    def as_dict(self) -> dict:
        return asdict(self)


def starvation(overruns: dict) -> tuple[int, float]:
    """(frame deadlines the host missed, the longest such cycle in s) from a record's overruns
    (loop name -> OverrunCounts as a dict): the starved cycles of the FRAME_LOOPS."""
    loops = [overruns.get(name) or {} for name in FRAME_LOOPS]
    return (sum(int(c.get("starved", 0)) for c in loops),
            max((float(c.get("longest_starved_s", 0.0)) for c in loops), default=0.0))


def starvation_line(missed: int, longest_s: float) -> str:
    """'the host missed N frame deadlines, longest X ms: other programs were using the CPU' ('' for none)."""
    if not missed:
        return ""
    return (f"the host missed {missed} frame deadline{'s' if missed != 1 else ''}, longest "
            f"{1e3 * longest_s:.0f} ms: other programs were using the CPU")


class Overruns:
    """Counts one loop's cycles against a deadline (s). begin() at the start of a cycle, end() at
    its end, both on the loop's own thread (the first call opens the thread's run-queue clock).
    shared: judge the cycles on the wait of every thread measured (process_wait), for a loop that
    shares the interpreter lock with them."""

    def __init__(self, deadline_s: float, shared: bool = False) -> None:
        self.deadline = float(deadline_s)
        self.counts = OverrunCounts()
        self._shared = shared
        self._wait: RunQueueWait | None = None
        self._start = 0.0
        self._waited = 0.0

    def _read(self) -> float:
        return process_wait() if self._shared else self._wait.read()

    def begin(self, now: float | None = None) -> None:
        if self._wait is None:
            self._wait = RunQueueWait()
            self.counts.measured = self._wait.available
        self._start = time.monotonic() if now is None else now
        self._waited = self._read()

    def end(self, now: float | None = None) -> float:
        """Close the cycle begun last; returns its length (s)."""
        length = (time.monotonic() if now is None else now) - self._start
        self.cycle(length, self._read() - self._waited if self._wait is not None else 0.0)
        return length

    def cycle(self, length: float, waited: float) -> None:
        """One cycle of `length` s in which the thread waited `waited` s for a CPU."""
        c = self.counts
        c.cycles += 1
        c.longest_s = max(c.longest_s, length)
        if length <= self.deadline:
            return
        c.late += 1
        c.run_queue_wait_s += waited
        if waited >= STARVED_SHARE * (length - self.deadline):
            c.starved += 1
            c.longest_starved_s = max(c.longest_starved_s, length)

    def close(self) -> None:
        if self._wait is not None:
            self._wait.close()
