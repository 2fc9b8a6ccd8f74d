"""Pacing: a log's messages go to a live viewer as fast as they were logged (x speed), so
`rig play` and `rig analyze --live` show motion at the rate it happened."""
from __future__ import annotations

import time


class Pace:
    """Called with each message's log time t (s), sleeps until t is due: the first call sets the
    origin, later ones wait until (t - first t) / speed of wall time has passed since."""

    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.speed = float(speed)
        self._start: tuple[float, float] | None = None  # (wall, log time) of the first call

    def __call__(self, t: float) -> None:
        if self._start is None:
            self._start = (time.monotonic(), t)
        wait = self._start[0] + (t - self._start[1]) / self.speed - time.monotonic()
        if wait > 0:
            time.sleep(wait)
