"""`texture`: a textured sample, followed through many corner features and a robust warp.

Corners (cv2.goodFeaturesToTrack) are detected in a keyframe and tracked from the keyframe into
each frame (cv2.calcOpticalFlowPyrLK, started from the warp predicted at constant velocity),
checked by tracking back (forward-backward error), and a similarity or affine warp is fitted to
them (with the model's freedom) with RANSAC, which rejects mismatches and whatever does not move
with the sample (static dust, background). The features are tracked on the full-resolution image
alone first: from a good prediction (the common case) the pyramid's coarse levels only repeat what
the prediction says, at most of the cost. The pyramid (`levels`) tracks every feature again when
that match cannot be trusted: too few features agree on a warp, or the warp is far from the
prediction (the motion jumped past what the fine level sees). Tracking from the keyframe rather than frame to frame keeps per-feature errors
from accumulating; a new keyframe is taken (and features detected afresh) when too few features
survive or the patches have rotated or scaled too much for translational matching.

The observer needs points of fixed identity, so the output is `points` virtual points fixed in the
first frame (spread around the principal point) and carried by the accumulated warp. When the
warp cannot be fitted the points are NaN (lost); the next lock starts a new reference frame
(reacquired: the virtual points restart where they were defined, so they jump).
"""
from __future__ import annotations


import cv2
import numpy as np

from estimator.trackers import warps
from estimator.trackers.base import Tracker, WarpedPoints, need
from estimator.trackers.state import TrackState


class TextureTracker(WarpedPoints, Tracker):
    name = "texture"
    DEFAULTS = {"warp": "auto", "points": 4, "spread": 0.25, "max_features": 80, "quality": 0.01, "min_strength": 3e-4,
                "min_distance": 10, "block": 7, "window": 21, "levels": 2, "fb_max": 0.5, "fb_window": 11, "ransac": 1.0,
                "min_features": 12, "rekey_fraction": 0.6, "rekey_deformation": 0.05}
    CHOICES = {"warp": ("auto",) + warps.KINDS}

    def _check_settings(self) -> None:
        s, n = self.settings, self.name
        need(1 <= s["points"] <= 64, n, "points", "in 1..64", s["points"])
        need(0 < s["spread"] <= 1, n, "spread", "in (0, 1] of the image size", s["spread"])
        need(8 <= s["max_features"] <= 5000, n, "max_features", "in 8..5000", s["max_features"])
        need(0 < s["quality"] < 1, n, "quality", "in (0, 1)", s["quality"])
        need(0 <= s["min_strength"] < 1, n, "min_strength", "in [0, 1) (cv2.cornerMinEigenVal)", s["min_strength"])
        need(1 <= s["min_distance"] <= 200, n, "min_distance", "in 1..200 px", s["min_distance"])
        need(3 <= s["block"] <= 31 and s["block"] % 2 == 1, n, "block", "odd, in 3..31 px", s["block"])
        need(5 <= s["window"] <= 101 and s["window"] % 2 == 1, n, "window", "odd, in 5..101 px", s["window"])
        need(0 <= s["levels"] <= 8, n, "levels", "in 0..8", s["levels"])
        need(0 < s["fb_max"] <= 10, n, "fb_max", "in (0, 10] px", s["fb_max"])
        need(3 <= s["fb_window"] <= s["window"] and s["fb_window"] % 2 == 1, n, "fb_window",
             "odd, in 3..window px", s["fb_window"])
        need(0 < s["ransac"] <= 20, n, "ransac", "in (0, 20] px", s["ransac"])
        need(4 <= s["min_features"] <= s["max_features"], n, "min_features", "in 4..max_features", s["min_features"])
        need(0 < s["rekey_fraction"] < 1, n, "rekey_fraction", "in (0, 1)", s["rekey_fraction"])
        need(0 < s["rekey_deformation"] <= 0.5, n, "rekey_deformation", "in (0, 0.5]", s["rekey_deformation"])

    def _reset(self) -> None:
        self._ref: np.ndarray | None = None  # virtual points, pixel coordinates of the reference frame
        self._key: np.ndarray | None = None  # the keyframe
        self._key_pts: np.ndarray | None = None  # (K, 1, 2) float32 features in the keyframe
        self._key_warp = np.eye(3)  # reference frame -> keyframe
        self._warp = np.eye(3)  # keyframe -> latest frame
        self._warp_prev: np.ndarray | None = None
        self._detected = 0

    # -- pieces ----------------------------------------------------------------------------------
    def _new_key(self, gray: np.ndarray, warp_to_here: np.ndarray) -> int:
        s = self.settings
        pts = cv2.goodFeaturesToTrack(gray, s["max_features"], s["quality"], s["min_distance"],
                                      blockSize=s["block"])
        if pts is not None:  # the quality level is relative: in a dark or blank view noise is the best corner
            strength = cv2.cornerMinEigenVal(gray, s["block"], 3)
            ij = np.clip(np.rint(pts.reshape(-1, 2)).astype(int), 0, [gray.shape[1] - 1, gray.shape[0] - 1])
            pts = pts[strength[ij[:, 1], ij[:, 0]] >= s["min_strength"]]
        self._key, self._key_warp = gray, warp_to_here
        self._key_pts = None if pts is None else pts.astype(np.float32)
        self._warp, self._warp_prev = np.eye(3), None
        self._detected = 0 if pts is None else len(pts)
        return self._detected

    def _lock(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        found = self._new_key(gray, np.eye(3))
        out = np.full((self.n_points, 2), np.nan)
        if found < self.settings["min_features"]:
            self._reset()
            return out, self._state(out, found=found, too_few=found > 0,
                                    reason=f"{found} corner features, {self.settings['min_features']} needed")
        self._ref = self._virtual(gray.shape)
        out = self._ref.copy()
        return out, self._state(out, found=found, inliers=found, score=1.0)

    def _match(self, gray: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Keyframe features, their positions in this frame, and how many failed the back-check;
        tracked with `levels` pyramid levels from the constant-velocity prediction."""
        key = self._key_pts
        guess = self._guess.astype(np.float32).reshape(-1, 1, 2)
        fwd, good = self._lk(gray, key, guess, levels)
        return key.reshape(-1, 2)[good], fwd.reshape(-1, 2)[good], int((~good).sum())

    def _lk(self, gray: np.ndarray, key: np.ndarray, guess: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray]:
        """Features tracked keyframe -> frame from guess: (positions, passed the back-check).

        Only the features whose patch matches its keyframe patch worse than the median feature's
        are tracked back: a patch that matches that well is not a mismatch. They are tracked back
        with a smaller window (`fb_window`), at a fraction of the cost: the back-check only has
        to tell a match from one off by more than `fb_max`."""
        s = self.settings
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.003)
        lk = dict(winSize=(s["window"], s["window"]), maxLevel=levels, criteria=crit,
                  flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        # (images, not prebuilt pyramids: OpenCV 5's Python binding takes no pyramid lists)
        fwd, ok, err = cv2.calcOpticalFlowPyrLK(self._key, gray, key, guess, **lk)
        good = ok.ravel() == 1
        err = err.ravel()
        if good.any():
            matched = err[good]
            back = good & (err > np.partition(matched, len(matched) // 2)[len(matched) // 2])
        else:
            back = good
        if back.any():
            lk["winSize"] = (s["fb_window"], s["fb_window"])
            pts, ok2, _ = cv2.calcOpticalFlowPyrLK(gray, self._key, fwd[back], key[back], **lk)
            fb = np.hypot(*(pts - key[back]).reshape(-1, 2).T)
            good[back] = (ok2.ravel() == 1) & (fb < s["fb_max"])
        return fwd, good

    def _matched_warp(self, gray: np.ndarray, levels: int):
        """_match, and the warp fitted to the matches: (src, dst, failed, (warp, inliers) or None, inliers)."""
        s = self.settings
        src, dst, failed = self._match(gray, levels)
        fitted = warps.fit(self.kind, src, dst, s["ransac"]) if len(src) >= s["min_features"] else None
        return src, dst, failed, fitted, 0 if fitted is None else int(fitted[1].sum())

    def _fooled(self, fitted, inliers: int) -> bool:
        """Whether the full-resolution match cannot be trusted: too few features agree on a warp
        to keep the keyframe (a motion past what the fine level sees scatters them), or the
        warp they agree on is far from the prediction."""
        s = self.settings
        if fitted is None or inliers < s["rekey_fraction"] * self._detected:
            return True
        moved = warps.apply(fitted[0], self._key_pts) - self._guess
        return float(np.max(np.abs(moved))) > s["window"] / 4

    # -- per frame ---------------------------------------------------------------------------------
    def _track(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        if self._ref is None:
            return self._lock(gray)
        s = self.settings
        w = self._warp if self._warp_prev is None else self._warp @ np.linalg.inv(self._warp_prev) @ self._warp
        self._guess = warps.apply(w, self._key_pts)  # (K, 2) where the features should be
        src, dst, failed, fitted, inliers = self._matched_warp(gray, 0)
        if s["levels"] > 0 and self._fooled(fitted, inliers):  # the pyramid for every feature; the better match
            pyramid = self._matched_warp(gray, int(s["levels"]))
            if pyramid[4] >= inliers:
                src, dst, failed, fitted, inliers = pyramid
        if fitted is None or inliers < s["min_features"]:
            self._reset()
            out = np.full((self.n_points, 2), np.nan)
            return out, self._state(out, found=len(src), inliers=inliers, outliers=failed + len(src) - inliers,
                                    too_few=True, reason=f"{inliers} features agree on a warp, "
                                                         f"{s['min_features']} needed")
        warp = fitted[0]
        self._warp_prev, self._warp = self._warp, warp
        total = warp @ self._key_warp  # reference frame -> this frame
        out = warps.apply(total, self._ref)
        state = self._state(out, found=len(src), inliers=inliers, outliers=failed + len(src) - inliers,
                            score=inliers / max(self._detected, 1))
        if inliers < s["rekey_fraction"] * self._detected or warps.deformation(warp) > s["rekey_deformation"]:
            prev_step = None if self._warp_prev is None else warp @ np.linalg.inv(self._warp_prev)
            self._new_key(gray, total)
            if prev_step is not None:  # keep the constant-velocity prediction across the new keyframe
                self._warp_prev = np.linalg.inv(prev_step)
        return out, state
