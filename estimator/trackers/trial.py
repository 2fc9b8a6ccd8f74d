"""Candidate trackers run side by side on the first frames, the one whose motion explains them best kept.

auto's evidence where a frame could be for more than one tracker (texture or dense): each
candidate tracks every frame of the trial. A frame is predicted from the frame where the
candidate last locked (its anchor) by the warp its points give between the two, and compared with
the frame observed (estimator.photometric.block_residuals: one gain and offset, residuals in noise
floors of a frame difference); the share of the change it leaves unexplained is its residual
against that of no motion on the same pair (0: all explained, 1: as if nothing moved), counted
once the pair has changed (no motion leaves over MOVED noise floors). A frame a candidate has no
points for counts as 1. Once EVIDENCE frames have changed since the trial's first, the candidate
with the lowest median share wins; the first candidate (auto's preference) keeps it unless
another's is under TIE of its own. A trial that sees too little change in its `frames` frames
keeps the first candidate, saying so.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator import photometric
from estimator.trackers.base import Tracker
from estimator.trackers.state import TrackState

MOVED = 2.0  # noise floors the no-motion residual must exceed before a frame is evidence
EVIDENCE = 8  # changed frames judged before the choice
TIE = 0.8  # another candidate wins only with a median residual under this share of the first's
REDUCED_WIDTH = 160  # px: frames are averaged down to about this width to be judged
BLOCK = 8  # px of the reduced frame per residual block


@dataclass(frozen=True)
class Outcome:
    """The trial's choice: the tracker kept and why (the residuals that chose it)."""

    name: str
    why: str


class Trial:
    """The candidates (name -> tracker, the preferred first) tracked frame by frame until one is
    chosen; `step` returns each candidate's (pixels, state) of the frame."""

    def __init__(self, candidates: dict[str, Tracker], frames: int):
        self.candidates = dict(candidates)
        self.frames = frames
        self.seen = 0
        self._factor = 0
        self._first: np.ndarray | None = None  # the trial's first frame, reduced
        self._anchors: dict[str, tuple[np.ndarray, np.ndarray] | None] = {name: None for name in candidates}
        self._shares: dict[str, list[float]] = {name: [] for name in candidates}
        self._changed = 0  # frames changed since the trial's first
        self._lost = {name: 0 for name in candidates}

    @property
    def preferred(self) -> str:
        return next(iter(self.candidates))

    def step(self, gray: np.ndarray) -> tuple[dict[str, tuple[np.ndarray, TrackState]], Outcome | None]:
        """Track this frame with every candidate; the choice once the evidence is in, else None."""
        out = {name: tracker._track(gray) for name, tracker in self.candidates.items()}
        if self.seen == 0:
            self._factor = max(1, gray.shape[1] // REDUCED_WIDTH)
        frame = photometric.reduce(gray, self._factor)
        if self._first is None:
            self._first = frame
        self.seen += 1
        self._changed += self._residuals(self._first, frame, [np.eye(2, 3)])[0] > MOVED
        for name, (pixels, _) in out.items():
            self._judge(name, pixels, frame)
        if self._changed >= EVIDENCE or self.seen >= self.frames:
            return out, self._choose()
        return out, None

    @staticmethod
    def _residuals(ref: np.ndarray, frame: np.ndarray, warps: list[np.ndarray]) -> list[float]:
        """Each warp's mean block residual of frame against ref warped, in noise floors, over the
        blocks every one of them sees."""
        noise = max(photometric.noise_sigma(ref), photometric.noise_sigma(frame), 0.5)
        maps = [photometric.block_residuals(ref, frame, w, BLOCK, noise) for w in warps]
        seen = np.logical_and.reduce([valid for _, valid in maps])
        return [float(np.mean(e[seen])) if seen.any() else 0.0 for e, _ in maps]

    def _judge(self, name: str, pixels: np.ndarray, frame: np.ndarray) -> None:
        """The share of the change since the candidate's anchor that its motion leaves unexplained."""
        if not np.isfinite(pixels).all():
            self._anchors[name] = None
            self._lost[name] += 1
            self._shares[name].append(1.0)
            return
        anchor = self._anchors[name]
        if anchor is None:  # a first lock, or a new one after a loss (its points start afresh)
            self._anchors[name] = (frame, pixels)
            return
        ref, then = anchor
        warp = photometric.points_warp(getattr(self.candidates[name], "kind", "affine"), then, pixels)
        if warp is None:
            return
        to_reduced = photometric.reduced_frame(self._factor)
        none, by_motion = self._residuals(ref, frame, [np.eye(2, 3), (to_reduced @ warp @ np.linalg.inv(to_reduced))[:2]])
        if none > MOVED:
            self._shares[name].append(min(by_motion / none, 1.0))

    def _choose(self) -> Outcome:
        first = self.preferred
        if not self._changed:
            return Outcome(first, f"the first {self.seen} frames changed too little to judge by "
                                  f"(no motion left under {MOVED:g} noise floors)")
        median = {name: float(np.median(v)) if v else 1.0 for name, v in self._shares.items()}
        best = min(median, key=median.get)
        name = best if median[best] < TIE * median[first] else first
        table = ", ".join(f"{n} {median[n]:.2f}" + (f" ({self._lost[n]} frames lost)" if self._lost[n] else "")
                          for n in sorted(median, key=median.get))
        return Outcome(name, f"{name}'s motion explained the first {self.seen} frames best (the median share of "
                             f"the change it left unexplained over {self._changed} changed frames: {table})")
