"""Python's garbage collector during a real-time loop: frozen set-up, rarer collections, each timed.

A full (generation 2) collection walks every tracked object; after set-up that is every module,
function and array header of numba, OpenCV, the SDKs, so one stops every thread for tens of ms.
`quiet_collector()` freezes what set-up made (gc.freeze, a splice of lists: no collection at the
loop's start, where the stage may already be moving; those objects, and any garbage among them,
wait for the first collection after the loop), raises the generation-0 threshold so young collections come rarer (a frame loop's
garbage is mostly reference-counted away, not cyclic), and times every collection through
gc.callbacks, so the log says what the collector cost instead of leaving a stall unexplained.
"""
from __future__ import annotations

import gc
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Iterator

RUN_THRESHOLDS = (10_000, 50, 1000)  # gc.set_threshold during a run (Python's default: 700, 10, 10)


@dataclass
class CollectorCounts:
    """What the collector did while a loop ran (s; per generation)."""

    thresholds: tuple[int, ...] = ()  # in force during the loop
    frozen: int = 0  # objects set-up left, frozen out of every collection
    collections: list[int] = field(default_factory=lambda: [0, 0, 0])
    longest_s: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    total_s: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


class _Timer:
    """A gc.callbacks entry: the start and stop of each collection, per generation."""

    def __init__(self, counts: CollectorCounts) -> None:
        self.counts = counts
        self._start = 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._start = time.perf_counter()
            return
        took = time.perf_counter() - self._start
        generation = int(info.get("generation", 0))
        c = self.counts
        c.collections[generation] += 1
        c.longest_s[generation] = max(c.longest_s[generation], took)
        c.total_s += took


@contextmanager
def quiet_collector(thresholds: tuple[int, int, int] = RUN_THRESHOLDS) -> Iterator[CollectorCounts]:
    """Around a real-time loop: freeze set-up, run with `thresholds`, time every collection; the
    collector's thresholds and the frozen objects are given back afterwards."""
    before = gc.get_threshold()
    gc.freeze()
    counts = CollectorCounts(thresholds=tuple(thresholds), frozen=gc.get_freeze_count())
    timer = _Timer(counts)
    gc.set_threshold(*thresholds)
    gc.callbacks.append(timer)
    try:
        yield counts
    finally:
        gc.callbacks.remove(timer)
        gc.set_threshold(*before)
        gc.unfreeze()
