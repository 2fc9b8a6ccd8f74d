"""`tip`: the apex of an elongated object cut by the image border (the thesis's micrometer tip),
dark on a bright field or bright on a dark one (dark-field), from any side.

Found by estimator.trackers.apex (object against a fitted background, apex = its end away from the
border; `polarity` auto: whichever of a dark and a bright object enters from the border), then
followed by a template taken when it was found (no drift: every frame is matched against the
same template, refreshed only when the match degrades), centred `behind` of its half-size back
from the apex along the tip's axis (beyond the apex there is only field, while the flanks behind
it fix the apex along the axis, where its blunt end alone is least precise), located to a fraction of a
pixel (estimator.trackers.template), its fit weighted to the tip where the background behind it is
textured (object_region). A bright tip (dark field) is fitted over a box up to BRIGHT_FIT times
as large instead, cut with the template, while it lies in the frame: along the axis only the
flanks' taper tells where the tip is beyond its blunt end, and a longer stretch of them scatters
less; a dark field holds no lit static structure for the larger box to be pulled by (on a bright
one its vignetting and drifting illumination do, and a larger box does worse). Robust, that fit
weighs its pixels once, from its first solve (WIDE_REWEIGHT), and keeps the weights: a speck of
dust on the glow lets go, while weights recomputed as it settles follow the glow's shot noise,
well above the dark field's, and discount the tip's own outline. One point: translation, and
rotation about the image-plane origin when the apex is away from it.
"""
from __future__ import annotations

import cv2
import numpy as np

from ground.errors import SettingError
from estimator.trackers.apex import POLARITIES, find_tip, subpixel_apex
from estimator.trackers.base import Tracker, need
from estimator.trackers.state import TrackState
from estimator.trackers.template import Template


OUTLINE = 3  # px: the fit's region reaches this far out of the object, so its blurred outline is in it
BEHIND = 0.05  # weight of a textured background's pixels beyond that: what lies behind the tip hardly counts
TEXTURED = 0.03  # a background whose robust spread exceeds this part of its level is textured
BRIGHT_FIT = 2  # a bright tip's second fit: its box's half-size, at most, in units of `template`
WIDE_REWEIGHT = 1  # robust: the wide fit's Tukey weights come from its first solve and are kept
MARGIN = 14  # px: the wide box is used while it stays this far inside the frame (the match's search, and 2)


def object_region(patch: np.ndarray, bright: bool) -> np.ndarray:
    """Weights of a patch about the apex: 1 on the object (beyond the level midway between the
    patch's darkest and brightest 5 %) and OUTLINE px around it; elsewhere BEHIND where that
    background is textured (it stays while the tip moves), 1 where it is plain (it only steadies
    the fit's gain and illumination)."""
    lo, hi = np.percentile(patch, [5, 95])
    mid = 0.5 * (lo + hi)
    obj = ((patch > mid) if bright else (patch < mid)).astype(np.uint8)
    size = 2 * OUTLINE + 1
    near = cv2.dilate(obj, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))) > 0
    behind = patch[~near]
    if behind.size < 8:
        return np.ones(patch.shape)
    level = float(np.median(behind))
    spread = 1.4826 * float(np.median(np.abs(behind - level)))
    textured = spread > TEXTURED * max(level if not bright else float(np.median(patch[near])), 1.0)
    return np.where(near, 1.0, BEHIND if textured else 1.0)


class TipTracker(Tracker):
    name = "tip"
    DEFAULTS = {"template": 24, "search": 12, "min_score": 0.5, "refresh": 0.8, "contrast": 0.3,
                "polarity": "auto", "min_length": 12.0, "robust": True, "behind": 0.75}
    CHOICES = {"polarity": POLARITIES}

    def _check_settings(self) -> None:
        s = self.settings
        need(4 <= s["template"] <= 128, self.name, "template", "in 4..128 px (half-size)", s["template"])
        need(1 <= s["search"] <= 256, self.name, "search", "in 1..256 px", s["search"])
        need(0 < s["min_score"] < 1, self.name, "min_score", "in (0, 1)", s["min_score"])
        need(0 <= s["refresh"] < 1, self.name, "refresh", "in [0, 1) (0: never refresh)", s["refresh"])
        need(0 < s["contrast"] < 1, self.name, "contrast", "in (0, 1) of the background", s["contrast"])
        need(0 <= s["min_length"] <= 4096, self.name, "min_length", "in 0..4096 px", s["min_length"])

    def _n_points(self, asked: int | None) -> int:
        if asked not in (None, 1):
            raise SettingError(f"tip: tracks one point (the apex), {asked} asked for")
        return 1

    def capacity(self) -> dict[str, int]:
        return {"translation": 1, "rotation": 1}

    def _reset(self) -> None:
        self._tmpl: Template | None = None
        self._wide: Template | None = None
        self._pos: np.ndarray | None = None
        self._prev: np.ndarray | None = None

    def _lock(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        s = self.settings
        apex = find_tip(gray, s["contrast"], s["polarity"], s["min_length"])
        h, w = gray.shape
        edge = s["template"] + 2
        if apex is None or not (edge <= apex.col < w - edge and edge <= apex.row < h - edge):
            out = np.full((1, 2), np.nan)
            why = ("no elongated object " + {"auto": "darker or brighter than", "dark": "darker than",
                                             "bright": "brighter than"}[s["polarity"]] + " the field"
                   if apex is None else "apex at the image border")
            return out, self._state(out, reason=why)
        col, row = subpixel_apex(gray, apex, apex.bright)  # the point itself, so rotation sees its radius
        self._bright = apex.bright
        self._off = -s["behind"] * s["template"] * np.asarray(apex.direction, dtype=float)
        self._axis = np.asarray(apex.direction, dtype=float)
        self._tmpl = self._cut(gray, col + self._off[0], row + self._off[1])
        self._wide = self._cut_wide(gray, col, row)
        self._pos, self._prev = np.array([col, row]), None
        out = self._pos[None, :].copy()
        return out, self._state(out, found=1, score=1.0)

    def _cut(self, gray: np.ndarray, col: float, row: float) -> Template:
        """The template about the apex, its sub-pixel fit weighted to the tip and its outline
        (object_region): a background behind the tip does not move with it."""
        half = self.settings["template"]
        patch = cv2.getRectSubPix(gray, (2 * half + 1, 2 * half + 1), (float(col), float(row)), patchType=cv2.CV_32F)
        return Template(gray, col, row, half, prior=object_region(patch, self._bright))

    def _wide_box(self, gray: np.ndarray, col: float, row: float, half: int) -> tuple[float, float] | None:
        """Centre of a wide box of `half` about the apex at (col, row) (`behind` of its half back
        along the axis), None where it leaves the frame (with MARGIN px to spare)."""
        c, r = col - self.settings["behind"] * half * self._axis[0], row - self.settings["behind"] * half * self._axis[1]
        h, w = gray.shape
        reach = half + MARGIN
        return (c, r) if reach <= c < w - reach and reach <= r < h - reach else None

    def _cut_wide(self, gray: np.ndarray, col: float, row: float) -> Template | None:
        """A bright tip's wide template about the apex at (col, row), weighted as the template: the
        largest up to BRIGHT_FIT times `template` whose box lies in the frame (None: a dark tip, or
        no box larger than the template's fits)."""
        if not self._bright:
            return None
        for half in range(BRIGHT_FIT * self.settings["template"], self.settings["template"], -4):
            box = self._wide_box(gray, col, row, half)
            if box is not None:
                patch = cv2.getRectSubPix(gray, (2 * half + 1, 2 * half + 1), box, patchType=cv2.CV_32F)
                return Template(gray, box[0], box[1], half, prior=object_region(patch, True))
        return None

    def _wide_fit(self, gray: np.ndarray, col: float, row: float) -> tuple[float, float] | None:
        """The apex by the wide template from a start within a pixel or so of (col, row); None
        without one. Where its box leaves the frame it is dropped until the next cut, so that the
        track does not switch back and forth between two fits' own small biases."""
        box = None if self._wide is None else self._wide_box(gray, col, row, self._wide.half)
        if box is None:
            self._wide = None
            return None
        fine = self._wide.refine(gray, box[0], box[1], robust=bool(self.settings["robust"]),
                                 reweight=WIDE_REWEIGHT)
        return None if fine is None else (fine[0] - box[0] + col, fine[1] - box[1] + row)

    def _track(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        if self._tmpl is None:
            return self._lock(gray)
        s = self.settings
        pred = (self._pos if self._prev is None else 2 * self._pos - self._prev) + self._off
        hit = self._tmpl.match(gray, pred[0], pred[1], s["search"])
        apex = None
        if hit is not None and hit[2] >= s["min_score"]:
            apex = self._wide_fit(gray, hit[0] - self._off[0], hit[1] - self._off[1])
            if apex is None:
                fine = self._tmpl.refine(gray, hit[0], hit[1], robust=bool(s["robust"]))
                apex = None if fine is None else (fine[0] - self._off[0], fine[1] - self._off[1])
        if apex is None:
            why = ("apex at the image border" if hit is None else
                   f"match {hit[2]:.2f} below min_score" if hit[2] < s["min_score"] else "sub-pixel fit diverged")
            self._reset()
            out = np.full((1, 2), np.nan)
            return out, self._state(out, reason=why, score=np.nan if hit is None else hit[2])
        self._prev, self._pos = self._pos, np.array(apex)
        if s["refresh"] > 0 and hit[2] < s["refresh"]:  # appearance changed: re-cut where it is now
            self._tmpl = self._cut(gray, apex[0] + self._off[0], apex[1] + self._off[1])
            self._wide = self._cut_wide(gray, apex[0], apex[1])
        out = self._pos[None, :].copy()
        return out, self._state(out, found=1, score=hit[2])
