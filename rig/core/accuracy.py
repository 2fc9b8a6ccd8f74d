"""The truth-free accuracy check of a result: sampled frames, the estimate, and estimator.photometric.

Both pipelines feed a FrameSampler with every frame (it keeps a few reduced pairs, bounded in
number however long the log) and call check() with the estimates: what comes back is the
Explanation's numbers plus the share of tracked points on a static layer, which rig.core.verdict
judges. Pairs are a baseline of BASELINE frames apart, so slow focus or light drift stays small.
"""
from __future__ import annotations

import numpy as np

from estimator import photometric
from estimator.models import get_model

BASELINE = 15  # frames between a pair's reference and its frame
MAX_PAIRS = 16  # pairs kept; over this the sampler keeps every other one and spaces them twice as far
MAX_POINTS = 8  # points carried by the estimate: any 3 pin an affine field's warp down exactly
REDUCED_WIDTH = 160  # px: frames are averaged down to about this width


class FrameSampler:
    """Keeps reduced frame pairs (i, i + BASELINE) for i every `every` frames, at most MAX_PAIRS."""

    def __init__(self, every: int = 8):
        self.every = max(int(every), 1)
        self.factor = 0
        self.frames: dict[int, np.ndarray] = {}  # frame index -> reduced frame (float16: half the memory)

    def _wanted(self, index: int) -> bool:
        return index % self.every == 0 or (index >= BASELINE and (index - BASELINE) % self.every == 0
                                           and index - BASELINE in self.frames)

    def add(self, index: int, image: np.ndarray) -> None:
        """Offer frame number `index` (0, 1, 2, ... in time order); reduces and keeps it if wanted."""
        if not self._wanted(index):
            return
        if not self.factor:
            self.factor = max(1, image.shape[1] // REDUCED_WIDTH)
        self.frames[index] = photometric.reduce(image, self.factor).astype(np.float16)
        if sum(1 for i in self.frames if i % self.every == 0) > MAX_PAIRS:
            self.every *= 2
            keep = {i for i in self.frames if i % self.every == 0}
            keep |= {i + BASELINE for i in keep}
            self.frames = {i: f for i, f in self.frames.items() if i in keep or i > index - BASELINE}

    def complete(self) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """(index of the reference, reference, frame) of every pair both of whose frames came, float32."""
        return [(i, f.astype(np.float32), self.frames[i + BASELINE].astype(np.float32))
                for i, f in sorted(self.frames.items()) if i % self.every == 0 and i + BASELINE in self.frames]


def check(sampler: FrameSampler, t: np.ndarray, estimated: np.ndarray, points: np.ndarray,
          model: str, principal_point: tuple[float, float], rows: np.ndarray | None = None) -> dict | None:
    """The photometric numbers of one result (photometric.Explanation.as_dict() and
    `points_on_static_pct`), None without complete pairs or tracked points. t, estimated (N, k)
    and points (N, M, 2, image plane) are rows in time order; rows[i]: the row of the i-th frame
    the sampler was offered (-1: dropped; None: the same order).

    The estimate's hypothesis is the frame warp that takes the tracked points of a pair's first
    frame to where the estimated velocity field carries them (photometric.predict), of the kind
    the points pin down (photometric.warp_kind); the tracker's, the warp to where it found them."""
    m = get_model(model)
    rows = np.arange(len(t)) if rows is None else np.asarray(rows)
    pairs = [(rows[i], rows[i + BASELINE], ref, cur) for i, ref, cur in sampler.complete()
             if i + BASELINE < len(rows) and 0 <= rows[i] < rows[i + BASELINE]]
    found = np.all(np.isfinite(points), axis=2).sum(axis=1) if len(points) else np.zeros(0)
    pairs = [p for p in pairs if found[p[0]] > 0]
    if not pairs:
        return None
    kind = photometric.warp_kind(model, int(np.median([found[i] for i, _, _, _ in pairs])))
    f = sampler.factor
    refs, frames, est, tracker = [], [], [], []
    for i, j, ref, cur in pairs:
        start = points[i]
        carried = start[np.all(np.isfinite(start), axis=1)][:MAX_POINTS]
        we = photometric.points_warp(kind, carried, photometric.predict(m, t, estimated, carried, i, j))
        wt = photometric.points_warp(kind, start, points[j])
        if we is None:
            continue
        refs.append(ref)
        frames.append(cur)
        est.append(photometric.to_reduced(we, principal_point, f))
        tracker.append(None if wt is None else photometric.to_reduced(wt, principal_point, f))
    if not refs:
        return None
    ex = photometric.explained(refs, frames, {"estimate": est, "tracker": tracker}, kind)
    out = ex.as_dict()
    to_pix = photometric.reduced_frame(f) @ photometric.plane_to_pixels(principal_point)
    first = np.vstack([points[i] for i, _, _, _ in pairs])
    pix = np.c_[first, np.ones(len(first))] @ to_pix.T
    out["points_on_static_pct"] = ex.share_on_static(pix[:, :2])
    out["warp"] = kind
    return out
