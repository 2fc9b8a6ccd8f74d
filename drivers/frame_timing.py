"""Frame-interval stalls: gaps between consecutive frames over 1.5x the nominal interval.

A frame counter shows frames that were lost, but not a camera (or a capture path) that paused and
then went on numbering: a host-stamped source under load can deliver late frames with every
number present. So a stall is judged by the interval alone, and the frame numbers missing in it
are reported beside it (0 = a stall the counter does not show).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterable

from ground.errors import BadInput

STALL_FACTOR = 1.5  # an interval over this many nominal intervals is a stall


@dataclass(frozen=True)
class Stall:
    """t: time of the frame that ended the stall (s); interval: since the frame before (s);
    missing: frame numbers skipped between the two."""

    t: float
    interval: float
    missing: int


class StallDetector:
    """Fed frame by frame (time, sequence number); returns the stall each frame ends, if any."""

    def __init__(self, nominal_interval: float, factor: float = STALL_FACTOR) -> None:
        if not nominal_interval > 0:
            raise BadInput(f"nominal frame interval must be > 0 s, got {nominal_interval!r}")
        self.threshold = factor * nominal_interval
        self._last: tuple[float, int] | None = None
        self.stalls: list[Stall] = []

    def update(self, t: float, seq: int) -> Stall | None:
        last, self._last = self._last, (t, seq)
        if last is None or t - last[0] <= self.threshold:
            return None
        stall = Stall(t, t - last[0], max(seq - last[1] - 1, 0))
        self.stalls.append(stall)
        return stall


def find_stalls(times: Iterable[float], seqs: Iterable[int], nominal_interval: float,
                factor: float = STALL_FACTOR) -> list[Stall]:
    """Every stall in a run's frames, in order."""
    detector = StallDetector(nominal_interval, factor)
    for t, seq in zip(times, seqs):
        detector.update(float(t), int(seq))
    return detector.stalls


def summarize(stalls: list[Stall]) -> dict:
    """For a verdict or a log: how many, how many the counter does not show, the longest."""
    longest = max(stalls, key=lambda s: s.interval, default=None)
    return {"stalls": len(stalls), "without_missing_frames": sum(s.missing == 0 for s in stalls),
            "longest_s": longest.interval if longest else 0.0,
            "longest": asdict(longest) if longest else None}
