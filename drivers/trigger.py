"""Frames fired by the stage: the exposure schedule a stage's trigger output sets, shared with the
camera it fires.

A camera told to expose on the stage's trigger (`--camera sim?trigger=stage`) asks the stage for a
TriggerSchedule (`stage.arm_trigger(fps)`); the stage configures its controller's trigger output and,
once the trigger runs, calls begin() with the first edge's host time and the period the controller
keeps. Edge k is then at host time start + k * period: the controller's own time base mapped to the
host clock once, so every exposure time is known on the stage's clock and none carries the host's
grab jitter. device_t of edge k is its controller time since the first edge.

A stage whose edges are not on a fixed grid (drivers.ur: outputs set from the host that land on
controller cycles) calls begin_observed() instead and add()s each edge once it has seen it; edge(k)
then waits for edge k to be added.

`lead_frames` (set by whoever runs the trajectory, before start) asks a stage with periodic edges
for that many edges before each trajectory's start, so a triggered run has frames at rest before
the motion as an untriggered one does: the stage fires them from t0 - lead_frames x period, its
own edge lead_frames at t0.
"""
from __future__ import annotations

import math
import threading

from ground.errors import BadInput


class TriggerSchedule:
    """Edge k at host time `start + k * period`, `count` edges (None: until end()). Thread-safe."""

    def __init__(self, fps: float):
        if not (math.isfinite(fps) and fps > 0):
            raise BadInput(f"trigger rate must be > 0 Hz, got {fps!r}")
        self.requested_fps = float(fps)
        self.start: float | None = None
        self.period: float | None = None
        self.count: int | None = None
        self.lead_frames = 0  # edges wanted before each trajectory's start (a run's lead-in)
        self._end = math.inf
        self._ready = threading.Event()
        self._lock = threading.Condition()
        self._seen: list[tuple[float, float]] | None = None  # observed edges (begin_observed)
        self.failure: str | None = None  # why the trigger stopped, if a fault stopped it

    def begin(self, start: float, period: float, count: int | None = None) -> None:
        """The trigger runs: first edge at host time `start`, then every `period` s."""
        if not period > 0:
            raise BadInput(f"trigger period must be > 0 s, got {period!r}")
        with self._lock:
            self.start, self.period, self.count, self._end = float(start), float(period), count, math.inf
            self._seen = None
        self._ready.set()

    def begin_observed(self, period: float) -> None:
        """The trigger runs with edges about every `period` s, each to be add()ed once seen."""
        if not period > 0:
            raise BadInput(f"trigger period must be > 0 s, got {period!r}")
        with self._lock:
            self.start, self.period, self.count, self._end, self._seen = None, float(period), None, math.inf, []
            self._lock.notify_all()
        self._ready.set()

    def add(self, host_t: float, device_t: float) -> None:
        """An observed edge at host time host_t, device_t its controller time since the first edge."""
        with self._lock:
            if self._seen is None or self.count is not None or host_t > self._end:
                return
            self._seen.append((float(host_t), float(device_t)))
            if self.start is None:
                self.start = float(host_t)
            self._lock.notify_all()

    def end(self, t: float, failure: str | None = None) -> None:
        """The trigger stopped at host time t: no edge after it (one that never began has none);
        failure: why, if a fault of the stage stopped it (the camera reports it)."""
        with self._lock:
            self._end = min(self._end, float(t))
            self.failure = self.failure or failure
            if self._seen is not None:
                self.count = len(self._seen)
                self._lock.notify_all()
            elif self.start is None:
                self.count = 0
                self.start, self.period = float(t), 1.0
        self._ready.set()

    def wait(self, timeout: float) -> bool:
        """True once the trigger has begun (or ended); False after timeout s of real time."""
        return self._ready.wait(timeout)

    def edge(self, k: int, timeout: float | None = None) -> tuple[float, float] | None:
        """(host time, controller time since the first edge) of edge k, None past the last one.
        Observed edges: waits for edge k up to timeout s (None: until the trigger ends), then
        TimeoutError."""
        with self._lock:
            if self._seen is not None:
                if not self._lock.wait_for(lambda: len(self._seen) > k or self.count is not None, timeout):
                    raise TimeoutError(f"trigger edge {k} not seen within {timeout:g} s")
                return self._seen[k] if k < len(self._seen) else None
            if self.start is None or self.period is None:
                raise RuntimeError("trigger schedule asked for an edge before the trigger began")
            device_t = k * self.period
            host_t = self.start + device_t
            if (self.count is not None and k >= self.count) or host_t > self._end:
                return None
            return host_t, device_t

    def describe(self) -> dict:
        return {"requested_fps": self.requested_fps, "period_s": self.period,
                "fps": 1.0 / self.period if self.period else None,
                "edges": self.count if self._seen is None else len(self._seen),
                "edge_times": "observed" if self._seen is not None else "periodic",
                "lead_frames": self.lead_frames}
