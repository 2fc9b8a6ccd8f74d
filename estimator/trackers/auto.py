"""`auto`: picks marks, tip, texture or dense from the first frames, and says which and why.

Against the smooth background estimate of estimator.trackers.apex: a frame whose residual spread
(robust, relative to the background level) exceeds `flatness` is textured. Unless an object (dark
or bright) of at least TIP_AREA of the frame enters from a border and its outline fits the model
of a tip (TIP_MISFIT: a tip over a textured, static background -> tip, as the lab moves the tip),
a textured frame with enough corner features is for texture or dense: both track the first
frames side by side (estimator.trackers.trial) and the one whose motion explains them best is
kept; with too few corner features, dense. A plain frame with such an object entering from the
border -> tip; else with at least as many compact dark blobs as marks asked for -> marks. A frame
that fits none is looked at again, for up to `frames` frames, then marks is taken (it reports what
it cannot find). Settings of every tracker are accepted and go to the one chosen.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from estimator.trackers.apex import SMALL, Apex, background, entry_side, find_tip, tip_misfit
from estimator.trackers.base import Tracker, need
from estimator.trackers.dense import DenseTracker
from estimator.trackers.marks import MarksTracker
from estimator.trackers.state import LOCKED, TrackState, UnsupportedModel
from estimator.trackers.texture import TextureTracker
from estimator.trackers.tip import TipTracker
from estimator.trackers.trial import Trial

TIP_AREA = 0.01  # an object entering from the border this large (of the frame) is a tip, not a cut mark
RIVAL_MISFIT = 0.2  # ... and up to this, a tip is still tracked beside texture, for the evidence (CONTEST_PX)
CONTEST_PX = 2.0  # px: the rival puts the target this far from where the choice does: the frame is contested
RIVAL_WINS = 0.5  # the rival's patch residual under this part of the choice's: the rival explains the frame
PATCH = 16  # px: half-size of the patch about the apex the frames are judged on (the tip's template)
TIP_MISFIT = 0.08  # on a textured frame, an object entering from the border is a tip when the tip model
# leaves at most this part of its contrast unexplained (a tip: noise, a few %; a dark patch of a sample: over 10 %)
CANDIDATES = {cls.name: cls for cls in (MarksTracker, TipTracker, TextureTracker, DenseTracker)}
ON_TEXTURE = ("dense", "texture")  # tried side by side on a textured frame; the first's points are given
# during the trial and it is kept on a tie (whole-frame alignment uses every pixel's gradient, corners a few)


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


def _polarity(apex: Apex) -> str:
    return "bright" if apex.bright else "dark"


def _describe(apex: Apex, gray: np.ndarray) -> str:
    """'a dark object entering from the top border (6 % of the frame)'."""
    return (f"a {_polarity(apex)} object entering from the {entry_side(apex.direction)} border "
            f"({100 * apex.area / gray.size:.0f} % of the frame)")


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
    OWN = {"frames": 10, "flatness": 0.02, "trial": 60}
    DEFAULTS = {**OWN, **_merged("DEFAULTS")}
    CHOICES = _merged("CHOICES")

    def __init__(self, n_points: int | None = None, principal_point=None, model=None, **settings: Any):
        self._asked = n_points
        super().__init__(n_points, principal_point, model, **settings)

    def _check_settings(self) -> None:
        s = self.settings
        need(1 <= s["frames"] <= 1000, self.name, "frames", "in 1..1000", s["frames"])
        need(0 < s["flatness"] < 1, self.name, "flatness", "in (0, 1)", s["flatness"])
        need(1 <= s["trial"] <= 1000, self.name, "trial", "in 1..1000 frames", s["trial"])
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
        self._rival: str | None = None
        self.rival: Rival | None = None
        self.trial: Trial | None = None
        self._shown: str | None = None  # the trial's candidate whose points the last frame gave

    def classify(self, gray: np.ndarray) -> tuple[str | None, str]:
        """(tracker name or None if undecided, why: the evidence); sets self._rival, the other
        tracker the frame could also be for (tip or texture), or None."""
        self._rival = None
        s = self.settings
        spread = flatness(gray)
        apex = find_tip(gray, s["contrast"], s["polarity"], s["min_length"])
        entering = apex is not None and apex.touches_border and apex.area >= TIP_AREA * gray.size
        if spread > s["flatness"]:
            corners = cv2.goodFeaturesToTrack(gray, s["max_features"], s["quality"], s["min_distance"],
                                              blockSize=s["block"])
            n = 0 if corners is None else len(corners)
            misfit = tip_misfit(gray, apex) if entering else None
            tip_fits = self.model is None or self.model.name in TipTracker(None).capacity()
            if misfit is not None and misfit <= TIP_MISFIT and tip_fits:  # a tip over a background: it moves
                self._rival = "texture" if n >= s["min_features"] else None
                return "tip", (f"{_describe(apex, gray)} whose outline fits the tip model (misfit {misfit:.3f} of its "
                               f"contrast, <= {TIP_MISFIT}), over a textured background (spread {spread:.3f}, "
                               f"{n} corner features), taken as static")
            if n >= s["min_features"]:
                tip_note = "" if misfit is None else f"; an object at the border fits no tip (misfit {misfit:.3f})"
                self._rival = "tip" if misfit is not None and misfit <= RIVAL_MISFIT else None
                return "texture", (f"textured frame (spread {spread:.3f} of the background), {n} corner features"
                                   + tip_note)
            return "dense", f"textured frame but only {n} corner features"
        threshold = 128 if s["threshold"] < 0 else s["threshold"]
        blobs = compact_blobs(gray, threshold, s["min_area"], s["invert"])
        want = 1 if self._asked is None else self._asked
        if entering:
            return "tip", f"plain background (spread {spread:.3f}), {_describe(apex, gray)}"
        if blobs >= want:
            return "marks", f"plain background (spread {spread:.3f}), {blobs} compact dark blobs for {want} marks"
        if apex is not None:
            return "tip", (f"plain background (spread {spread:.3f}), a {_polarity(apex)} elongated object "
                           "inside the frame")
        if blobs:
            return "marks", f"plain background, {blobs} compact dark blobs (fewer than the {want} asked for)"
        return None, f"plain background (spread {spread:.3f}) with nothing on it"

    def _n_points(self, asked: int | None) -> int:
        return 1 if asked is None else super()._n_points(asked)

    def _track(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        if self.chosen is not None:
            pixels, self.chosen.state = self._both(gray)
            return pixels, self.chosen.state
        if self.trial is not None:
            return self._try(gray)
        self._looked += 1
        name, why = self.classify(gray)
        if name is None and self._looked >= self.settings["frames"]:
            name, why = "marks", f"nothing recognisable in {self._looked} frames ({why})"
        if name is None:
            out = np.full((self.n_points, 2), np.nan)
            return out, TrackState(self.name, "lost", 0, self.n_points, reason=f"choosing: {why}")
        if name == "texture":  # texture or dense: the first frames' evidence decides
            self.trial = Trial({n: self._build(CANDIDATES[n]) for n in ON_TEXTURE}, self.settings["trial"])
            self.why, self.n_points = why, self.trial.candidates[ON_TEXTURE[0]].n_points
            return self._try(gray)
        try:
            tracker = self._build(CANDIDATES[name])
        except UnsupportedModel as exc:
            raise UnsupportedModel(f"auto chose {name} ({why}), but {exc}") from None
        self._choose(tracker, why)
        pixels, state = self._both(gray)
        self.chosen.state = state = replace(state, reason=f"auto chose {name}: {why}"
                                            + (f"; {state.reason}" if state.reason else ""))
        return pixels, state

    def _choose(self, tracker: Tracker, why: str) -> None:
        """Keep `tracker`, with the rival the first frame named beside it."""
        self.chosen = tracker
        if self._rival is not None:
            self.rival = Rival(self._build(CANDIDATES[self._rival], check=False))
            why += f"; {self._rival} is tracked beside it, and frames where the two disagree are flagged"
        self.why = why
        self.n_points = tracker.n_points

    def _try(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        """A frame of the trial: the preferred live candidate's points; at the choice, the winner's
        (or one frame without points where the choice is not what the frames before gave, so the
        estimator starts afresh on the winner's points rather than taking the switch as motion)."""
        trial = self.trial
        tracks, outcome = trial.step(gray)
        if outcome is None:
            self._shown = trial.preferred
            return tracks[self._shown]
        self.trial = None
        winner = trial.candidates[outcome.name]
        self._choose(winner, f"{self.why}; {outcome.why}")
        pixels, state = tracks[outcome.name]
        note = f"auto chose {outcome.name}: {self.why}"
        if self._shown is not None and self._shown != outcome.name:
            pixels = np.full_like(pixels, np.nan)
            state = TrackState(self.name, "lost", 0, self.n_points, reason=f"{note} (switched from {self._shown})")
        else:
            state = replace(state, reason=note + (f"; {state.reason}" if state.reason else ""))
        winner.state = state
        return pixels, state

    def _both(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        """The choice's track of this frame, flagged contested where the rival disagrees."""
        pixels, state = self.chosen._track(gray)
        if self.rival is None:
            return pixels, state
        return pixels, (replace(state, contested=True) if self.rival.wins(pixels, state, gray) else state)


class Rival:
    """A second tracker run beside auto's choice on the same frames. Where the two put the target
    more than CONTEST_PX apart (the tip's apex; texture's virtual points carry it by the affine map
    they fit, so any model's motion moves it as that map does), the frames judge: the patch about
    the apex when both locked, against this frame's patch where each says the apex went. The rival
    wins when its patch matches with under RIVAL_WINS of the choice's residual."""

    def __init__(self, tracker: Tracker):
        self.tracker = tracker
        self._start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # choice's, rival's points, frame

    def wins(self, pixels: np.ndarray, state: TrackState, gray: np.ndarray) -> bool:
        """Whether the rival's motion explains this frame better than the choice's."""
        theirs, their_state = self.tracker._track(gray)
        if state.status != LOCKED or their_state.status != LOCKED:
            self._start = None  # a new lock on either side: a new common start
            return False
        if self._start is None:
            self._start = (pixels.copy(), theirs.copy(), gray.copy())
            return False
        rival_is_tip = isinstance(self.tracker, TipTracker)
        mine, rivals, frame = self._start
        tip_now, tip_then, tex_now, tex_then = ((theirs, rivals, pixels, mine) if rival_is_tip
                                                else (pixels, mine, theirs, rivals))
        carried = _affine(tex_then, tex_now) @ np.array([*tip_then[0], 1.0])
        if np.hypot(*(carried - tip_now[0])) <= CONTEST_PX:
            return False
        then = _patch(frame, tip_then[0])
        by_tip, by_texture = _misfit(then, _patch(gray, tip_now[0])), _misfit(then, _patch(gray, carried))
        return (by_tip < RIVAL_WINS * by_texture) if rival_is_tip else (by_texture < RIVAL_WINS * by_tip)


def _patch(gray: np.ndarray, at: np.ndarray) -> np.ndarray:
    return cv2.getRectSubPix(gray, (2 * PATCH + 1, 2 * PATCH + 1), (float(at[0]), float(at[1])), patchType=cv2.CV_32F)


def _misfit(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared difference of two patches, each standardised (gain and offset do not count)."""
    za, zb = (a - a.mean()) / max(float(a.std()), 1e-6), (b - b.mean()) / max(float(b.std()), 1e-6)
    return float(np.mean((za - zb) ** 2))


def _affine(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """2x3 least-squares affine map of points src onto dst (translation alone for one point)."""
    if len(src) < 3:
        return np.hstack([np.eye(2), (dst - src).mean(axis=0)[:, None]])
    a = np.c_[src, np.ones(len(src))]
    return np.linalg.lstsq(a, dst, rcond=None)[0].T
