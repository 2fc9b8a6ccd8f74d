"""What every threaded stage driver needs between its driver thread and the runner's calls.

A driver thread (streaming setpoints, reading a recorder, running a control loop) meets faults
the runner only learns of at its next call, and produces samples the runner takes with poll().
StageSupport holds both, so each driver states its own motion logic and nothing else:

- the fault latch: the first fault wins and is raised by every later call until reset() (a later
  fault is usually a consequence of the first, and the first names the cause);
- the sample buffer: bounded, so a run nobody polls cannot grow without end (oldest dropped);
- poll semantics: samples that arrived before the fault are handed over first, the fault is
  raised by the next call, so a log keeps the motion up to the failure;
- require(): the one "not connected" message.
"""
from __future__ import annotations

import threading
from collections import deque
from typing import Iterable, TypeVar

from drivers.interfaces import StageError, StageSample

T = TypeVar("T")


class StageSupport:
    """Fault latch + sample buffer + connection guard for one stage; safe from any thread."""

    def __init__(self, where: str, max_samples: int | None = None) -> None:
        self.where = where
        self._lock = threading.Lock()
        self._samples: deque[StageSample] = deque(maxlen=max_samples)
        self._fault: StageError | None = None
        self._fault_seen = False

    # -- the fault latch -----------------------------------------------------------------------
    @property
    def fault(self) -> StageError | None:
        return self._fault

    def fail(self, error: BaseException) -> bool:
        """Latch error if it is the first since reset(); True if it was.

        Only the message is kept: a traceback would pin the driver thread's frames (and with them
        native driver objects) until the cyclic GC frees them at a random moment."""
        with self._lock:
            if self._fault is not None:
                return False
            self._fault = StageError(*error.args) if error.args else StageError(f"{self.where}: {error!r}")
            return True

    def raise_fault(self) -> None:
        """Raise a fresh copy of the latched fault, if any."""
        fault = self._fault
        if fault is not None:
            raise StageError(*fault.args)

    def reset(self) -> None:
        """Forget the fault and any samples (a new connection or a new run)."""
        with self._lock:
            self._fault, self._fault_seen = None, False
            self._samples.clear()

    # -- the sample buffer ---------------------------------------------------------------------
    def deliver(self, samples: Iterable[StageSample]) -> None:
        with self._lock:
            self._samples.extend(samples)

    def take(self) -> list[StageSample]:
        """poll(): the samples since the last call; once faulted, what arrived before the fault
        first, then the fault on this and every later call."""
        with self._lock:
            samples = list(self._samples)
            self._samples.clear()
            fault = self._fault
            if fault is not None and samples and not self._fault_seen:
                self._fault_seen = True
                return samples
        if fault is not None:
            raise StageError(*fault.args)
        return samples

    # -- the connection guard ------------------------------------------------------------------
    def require(self, link: T | None, *, fault: bool = True) -> T:
        """link if connected (and, with fault=True, not faulted); else the StageError to stop on."""
        if link is None:
            raise StageError(f"{self.where}: not connected")
        if fault:
            self.raise_fault()
        return link
