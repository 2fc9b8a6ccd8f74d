"""`marks`: dark (or bright) discs, tracked by estimator.features.FeatureExtractor unchanged.

The points are exactly FeatureExtractor's (one instance for extract(), one in pixel coordinates
for auto, which converts them itself), so logs and accuracy on mark scenes stay as they were;
this adds the state: in particular, asking for more marks than the frame shows is reported as
too_few_points with how many were found, not left as silent NaN (or the estimator's held zeros).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from estimator.features import MAX_BLUR, FeatureExtractor
from estimator.trackers.base import Tracker, as_gray, need
from estimator.trackers.state import LOCKED, TrackState

_UNSET = -1  # threshold / blur: the method's own default (FeatureExtractor's None)


class MarksTracker(Tracker):
    """n_points marks; supports translation and rotation from 1, rigid from 2, affine from 3."""

    name = "marks"
    DEFAULTS = {"method": "roi_centroid", "threshold": _UNSET, "blur": _UNSET, "roi_radius": 15,
                "invert": False, "min_area": 4, "margin": 10}
    CHOICES = {"method": ("roi_centroid", "thesis")}

    def __init__(self, n_points: int | None = None, principal_point=None, model=None, **settings: Any):
        # logs written before trackers existed hold FeatureExtractor's None for "the method's default"
        settings = {k: (_UNSET if v is None and k in ("threshold", "blur") else v) for k, v in settings.items()}
        super().__init__(n_points, principal_point, model, **settings)

    def _check_settings(self) -> None:
        s = self.settings
        need(s["threshold"] == _UNSET or 0 < s["threshold"] < 255, self.name, "threshold",
             "in 1..254 (or -1: the method's default)", s["threshold"])
        need(s["blur"] == _UNSET or (0 <= s["blur"] <= MAX_BLUR and (s["blur"] == 0 or s["blur"] % 2 == 1)),
             self.name, "blur", f"0 or an odd number of px up to {MAX_BLUR} (or -1: the method's default)", s["blur"])
        need(1 <= s["roi_radius"] <= 256, self.name, "roi_radius", "in 1..256 px", s["roi_radius"])
        need(1 <= s["min_area"] <= 1 << 20, self.name, "min_area", "in 1..2^20 px", s["min_area"])
        need(0 <= s["margin"] < 255, self.name, "margin", "in 0..254 grey levels", s["margin"])

    def capacity(self) -> dict[str, int]:
        n = self.n_points
        return {"translation": n, "rotation": n, "rigid": n, "affine": n}

    def _reset(self) -> None:
        kw = {k: (None if v == _UNSET and k in ("threshold", "blur") else v) for k, v in self.settings.items()}
        self._fx = FeatureExtractor(n_markers=self.n_points, principal_point=(0.0, 0.0), **kw)
        self._direct = FeatureExtractor(n_markers=self.n_points, principal_point=self.principal_point, **kw)
        self._locked_state: TrackState | None = None

    def extract(self, image: np.ndarray) -> np.ndarray:
        """FeatureExtractor's points as they are; the state costs nothing more while locked."""
        plane = self._direct.extract(image)
        if self._locked_state is not None and not np.isnan(plane).any():
            self.state = self._locked_state  # (locked after locked: the status keeper has nothing to learn)
            return plane
        pixels, self.state = self._track(as_gray(image), plane)
        self._locked_state = self.state if self.state.status == LOCKED else None
        return plane

    def _track(self, gray: np.ndarray, plane: np.ndarray | None = None) -> tuple[np.ndarray, TrackState]:
        if plane is None:  # (through auto, which converts the pixels itself)
            plane = self._fx.extract(gray)  # principal point (0, 0): x = col, y = -row
            pixels = np.stack([plane[:, 0], -plane[:, 1]], axis=1)
        else:  # (through extract: only the state is wanted, from which rows are missing)
            pixels = np.where(np.isnan(plane), np.nan, 0.0)
        ok = np.isfinite(pixels).all(axis=1)
        if ok.all():
            return pixels, self._state(pixels, found=self.n_points)
        blobs = len(self._fx._blobs(gray))  # only when something is missing: what the frame offers
        reason = "" if ok.any() or blobs >= self.n_points else (
            f"{blobs} mark{'s' if blobs != 1 else ''} found, {self.n_points} asked for")
        return pixels, self._state(pixels, found=blobs, too_few=0 < blobs < self.n_points, reason=reason)
