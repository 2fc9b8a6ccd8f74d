"""`auto`: picks marks, tip or texture from the first frames, and says which and why.

Against the smooth background estimate of estimator.trackers.apex: a frame whose residual spread
(robust, relative to the background level) exceeds `flatness` is textured -> texture, if it has
enough corner features. A plain frame with a dark object of at least TIP_AREA of the frame
entering from the border -> tip; else with at least as many compact dark blobs as marks asked
for -> marks. A frame that fits none is looked at again, for up to `frames` frames, then marks is
taken (it reports what it cannot find). Settings of every tracker are accepted and go to the one
chosen.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from estimator.trackers.apex import SMALL, background, find_apex
from estimator.trackers.base import Tracker, need
from estimator.trackers.marks import MarksTracker
from estimator.trackers.state import TrackState, UnsupportedModel
from estimator.trackers.texture import TextureTracker
from estimator.trackers.tip import TipTracker

TIP_AREA = 0.01  # a dark object entering from the border this large (of the frame) is a tip, not a cut mark
CANDIDATES = {cls.name: cls for cls in (MarksTracker, TipTracker, TextureTracker)}


def _merged(attr: str) -> dict:
    out: dict = {}
    for cls in CANDIDATES.values():
        for key, value in getattr(cls, attr).items():
            assert out.get(key, value) == value, f"trackers disagree on the default of '{key}'"
            out[key] = value
    return out


def flatness(gray: np.ndarray) -> float:
    """Robust spread of the frame about its smooth background, relative to the background level."""
    h, w = gray.shape
    f = max(1, min(h, w) // SMALL)
    small = cv2.resize(gray, (w // f, h // f), interpolation=cv2.INTER_AREA).astype(float) if f > 1 else gray.astype(float)
    resid = small - background(small)
    return float(1.4826 * np.median(np.abs(resid - np.median(resid))) / max(np.median(small), 1.0))


def compact_blobs(gray: np.ndarray, threshold: int = 128, min_area: int = 4, invert: bool = False) -> int:
    """Dark (invert: bright) blobs that look like marks: filled, round, clear of the border."""
    mask = (gray > threshold) if invert else (gray < threshold)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    h, w = gray.shape
    count = 0
    for x0, y0, bw, bh, area in stats[1:]:
        round_ = max(bw, bh) <= 1.6 * min(bw, bh) and area >= 0.6 * bw * bh
        clear = x0 > 0 and y0 > 0 and x0 + bw < w and y0 + bh < h
        count += area >= min_area and round_ and clear
    return int(count)


class AutoTracker(Tracker):
    name = "auto"
    OWN = {"frames": 10, "flatness": 0.02}
    DEFAULTS = {**OWN, **_merged("DEFAULTS")}
    CHOICES = _merged("CHOICES")

    def __init__(self, n_points: int | None = None, principal_point=None, model=None, **settings: Any):
        self._asked = n_points
        super().__init__(n_points, principal_point, model, **settings)

    def _check_settings(self) -> None:
        s = self.settings
        need(1 <= s["frames"] <= 1000, self.name, "frames", "in 1..1000", s["frames"])
        need(0 < s["flatness"] < 1, self.name, "flatness", "in (0, 1)", s["flatness"])
        for cls in CANDIDATES.values():  # each candidate's own range checks, before any frame
            cls(None if cls is not MarksTracker else self._asked, **self._settings_for(cls))

    def _settings_for(self, cls: type) -> dict:
        return {k: v for k, v in self.settings.items() if k in cls.DEFAULTS}

    def capacity(self) -> dict[str, int]:
        chosen = getattr(self, "chosen", None)  # (asked for while constructing, before reset)
        if chosen is not None:
            return chosen.capacity()
        out: dict[str, int] = {}
        for cls in CANDIDATES.values():
            t = self._build(cls, check=False)
            for model, n in t.capacity().items():
                out[model] = max(out.get(model, 0), n)
        return out

    def _build(self, cls: type, check: bool = True) -> Tracker:
        n = self._asked if cls is MarksTracker else None
        tracker = cls(n, self.principal_point, self.model if check else None, **self._settings_for(cls))
        tracker.model = self.model  # unchecked: what it could do for this model (texture's warp)
        return tracker

    def _reset(self) -> None:
        self.chosen: Tracker | None = None
        self.why = ""
        self._looked = 0

    def classify(self, gray: np.ndarray) -> tuple[str | None, str]:
        """(tracker name or None if undecided, why)."""
        s = self.settings
        spread = flatness(gray)
        if spread > s["flatness"]:
            corners = cv2.goodFeaturesToTrack(gray, s["max_features"], s["quality"], s["min_distance"],
                                              blockSize=s["block"])
            n = 0 if corners is None else len(corners)
            if n >= s["min_features"]:
                return "texture", f"textured frame (spread {spread:.3f} of the background), {n} corner features"
            return None, f"textured frame but only {n} corner features"
        threshold = 128 if s["threshold"] < 0 else s["threshold"]
        blobs = compact_blobs(gray, threshold, s["min_area"], s["invert"])
        want = 1 if self._asked is None else self._asked
        apex = find_apex(gray, s["contrast"], s["invert"], s["min_length"])
        if apex is not None and apex.touches_border and apex.area >= TIP_AREA * gray.size:
            return "tip", (f"plain background (spread {spread:.3f}), a dark object entering from the border "
                           f"({100 * apex.area / gray.size:.0f} % of the frame)")
        if blobs >= want:
            return "marks", f"plain background (spread {spread:.3f}), {blobs} compact dark blobs for {want} marks"
        if apex is not None:
            return "tip", f"plain background (spread {spread:.3f}), a dark elongated object inside the frame"
        if blobs:
            return "marks", f"plain background, {blobs} compact dark blobs (fewer than the {want} asked for)"
        return None, f"plain background (spread {spread:.3f}) with nothing on it"

    def _n_points(self, asked: int | None) -> int:
        return 1 if asked is None else super()._n_points(asked)

    def _track(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        if self.chosen is None:
            self._looked += 1
            name, why = self.classify(gray)
            if name is None and self._looked >= self.settings["frames"]:
                name, why = "marks", f"nothing recognisable in {self._looked} frames ({why})"
            if name is None:
                out = np.full((self.n_points, 2), np.nan)
                return out, TrackState(self.name, "lost", 0, self.n_points, reason=f"choosing: {why}")
            try:
                self.chosen = self._build(CANDIDATES[name])
            except UnsupportedModel as exc:
                raise UnsupportedModel(f"auto chose {name} ({why}), but {exc}") from None
            self.why = why
            self.n_points = self.chosen.n_points
            pixels, state = self.chosen._track(gray)
            self.chosen.state = state = replace(state, reason=f"auto chose {name}: {why}"
                                                + (f"; {state.reason}" if state.reason else ""))
            return pixels, state
        pixels, self.chosen.state = self.chosen._track(gray)
        return pixels, self.chosen.state
