"""The rig's one time base, so camera frames, setpoints and actual positions share timestamps.

MonotonicClock is real time (time.monotonic, the same clock as V4L2 buffer stamps). VirtualClock
only advances when a component sleeps on it, so a fully simulated run goes as fast as the CPU
allows and is deterministic.
"""
from __future__ import annotations

import threading
import time


class MonotonicClock:
    """Real time. sleep_until sleeps coarsely then spins briefly for sub-millisecond accuracy."""

    is_virtual = False

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        while True:
            remaining = t - time.monotonic()
            if remaining <= 0:
                return
            if remaining > 0.002:
                time.sleep(remaining - 0.001)
            # last millisecond: yield without oversleeping the scheduler's granularity
            elif remaining > 0.0002:
                time.sleep(0)


class VirtualClock:
    """Simulated time: starts at `start`, jumps forward when slept on, never goes backwards."""

    is_virtual = True

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        with self._lock:
            if t > self._t:
                self._t = float(t)
