"""A real-time loop on a shared PC: asking for priority, and counting the cycles it missed.

A loop that runs late on a busy host was not running: other programs had the CPU. `CycleOverruns`
counts, from the loop's own cycle starts, how many cycles it missed and the longest gap, so an
abort message or a log can say "the host missed 37 of 2 ms cycles, longest 180 ms" instead of
leaving the user to guess. `raise_priority()` asks for SCHED_FIFO for the calling thread, else a
better nice value, else nothing, and says which it got (for the log); `raised_priority()` does the
same around a block and puts the thread's scheduling back after. The one place rig asks for
priority: the driver child here, the capture loops in rig.run (rig.core.host counts their overruns).
"""
from __future__ import annotations

import copy
import math
import os
import threading
from contextlib import contextmanager
from typing import Iterator

RT_PRIORITY = 20  # SCHED_FIFO priority: above every normal program, below the kernel's own threads
NICE_STEP = -10  # asked for when real-time scheduling is not permitted
LATE_FACTOR = 1.5  # a gap over this many periods between cycle starts is a missed cycle


def raise_priority(rt_priority: int = RT_PRIORITY) -> str:
    """Raise the calling thread's scheduling where permitted; returns what it got."""
    thread = threading.get_native_id()  # on Linux a thread id names that thread alone
    try:
        os.sched_setscheduler(thread, os.SCHED_FIFO, os.sched_param(rt_priority))
        return f"SCHED_FIFO {rt_priority}"
    except (AttributeError, OSError):
        pass
    try:
        before = os.getpriority(os.PRIO_PROCESS, thread)
        os.setpriority(os.PRIO_PROCESS, thread, before + NICE_STEP)
        return f"nice {os.getpriority(os.PRIO_PROCESS, thread)}"
    except (AttributeError, OSError):
        return "normal (neither real-time scheduling nor a raised priority is permitted)"


@contextmanager
def raised_priority(rt_priority: int = RT_PRIORITY) -> Iterator[str]:
    """raise_priority() around a block on the calling thread, its scheduling put back afterwards (a
    test's or a notebook's thread lives on)."""
    thread = threading.get_native_id()
    try:
        policy, param = os.sched_getscheduler(thread), os.sched_getparam(thread)
        nice = os.getpriority(os.PRIO_PROCESS, thread)
    except (AttributeError, OSError):  # not Linux: no such calls
        yield "normal (this system has no per-thread scheduling calls)"
        return
    got = raise_priority(rt_priority)
    try:
        yield got
    finally:
        try:
            os.sched_setscheduler(thread, policy, param)
            os.setpriority(os.PRIO_PROCESS, thread, nice)
        except OSError:
            pass  # a raised nice value may not be lowered back without the right: it stays raised


class CycleOverruns:
    """Cycles of a periodic loop that started late: `add(gap)` with each gap between cycle starts."""

    def __init__(self, period: float) -> None:
        self.period = float(period)
        self.reset()

    def reset(self) -> None:
        self.cycles = 0
        self.missed = 0  # whole periods that passed without a cycle
        self.late = 0  # gaps over LATE_FACTOR periods
        self.longest = 0.0

    def add(self, gap: float) -> None:
        self.cycles += 1
        if gap > LATE_FACTOR * self.period:
            self.late += 1
            self.missed += int(gap / self.period + 0.5) - 1
            self.longest = max(self.longest, gap)

    def as_dict(self) -> dict:
        return {"period_s": self.period, "cycles": self.cycles, "missed": self.missed, "late": self.late,
                "longest_gap_s": self.longest}

    @classmethod
    def from_dict(cls, values: dict) -> "CycleOverruns":
        """From as_dict() as a log holds it (read from a file: ValueError/TypeError/KeyError when not that)."""
        period = float(values["period_s"])
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"period_s {period}")
        out = cls(period)
        out.cycles, out.missed, out.late = (max(0, int(values[k])) for k in ("cycles", "missed", "late"))
        out.longest = float(values["longest_gap_s"])
        return out

    def line(self, running: float = 0.0) -> str:
        """One sentence for a message; empty when no cycle was late. running: how long the cycle under
        way has taken so far, for a message written inside it (a stall within that cycle counts too)."""
        probe = self
        if running > LATE_FACTOR * self.period:
            probe = copy.copy(self)
            probe.add(running)
        if not probe.late:
            return ""
        return (f"the host missed {probe.missed} of {probe.cycles + probe.missed} {self.period * 1e3:g} ms cycles, "
                f"longest gap {probe.longest * 1e3:.0f} ms: other programs were using the CPU")
