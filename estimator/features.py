"""Frames -> feature points: the image-plane positions of dark (or bright) markers.

Output is in IMAGE-PLANE px: x = col - cx, y = cy - row (y up), origin at the principal point
(cx, cy) (pixel column, row; default the image centre ((W-1)/2, (H-1)/2), pixel centres at integer
coordinates). Rows are NaN for markers not found.

Methods:
- "roi_centroid" (default): markers found once by connected components of the thresholded frame,
  then tracked in a square region of interest (half-size roi_radius) around each marker's
  predicted position (constant velocity from its last two positions); position = centroid
  weighted by how much darker each pixel is than the roi's own background less `margin` grey
  levels (so vignetting does not matter), computed twice (the second time re-centred on the
  first result). Sub-pixel, and ~10x cheaper than the full frame. `threshold` (and `blur`)
  only serve the connected-components detection.
  A marker is lost (NaN) when its weight falls below half of what it was when found, or when it
  touches the image border (leaving the frame, so its centroid would be biased); lost markers are
  looked for again by connected components each frame and take the nearest unclaimed blob.
  roi_radius must exceed the marker radius (plus blur) and stay below the marker spacing.
- "thesis": Gaussian blur (blur x blur, thesis 31) + threshold (thesis < 200) + binary centroid
  over the whole frame (appendix A; without its 0.95 crop). For several markers: binary
  centroids of the n largest connected components.

Correspondence: at first detection all n markers must be seen; they are numbered by angle about
their common centroid, counter-clockwise on screen from the +x axis. From then on each marker
keeps its number by nearest-to-prediction matching, so the order is stable through rotations.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from ground.errors import SettingError

METHODS = ("roi_centroid", "thesis")
_DEFAULT_THRESHOLD = {"roi_centroid": 128, "thesis": 200}
_DEFAULT_BLUR = {"roi_centroid": 0, "thesis": 31}


MAX_MARKERS = 64  # marks tracked at once: each costs work every frame
MAX_BLUR = 255  # px, Gaussian kernel size: bounded work per frame


def _whole(key: str, value, low: int, high: int) -> int:
    """A whole-number feature setting within [low, high] (a string from a log or the CLI too)."""
    try:
        number = float(value.strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not math.isfinite(number) or number != int(number) or not low <= number <= high:
        raise SettingError(f"feature setting '{key}' must be a whole number in {low}..{high}, got {value!r}")
    return int(number)


def to_pixels(points: np.ndarray, principal_point: tuple[float, float]) -> np.ndarray:
    """Image-plane points (N, 2) -> pixel (col, row) for drawing overlays; NaN rows stay NaN."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    cx, cy = principal_point
    return np.stack([pts[:, 0] + cx, cy - pts[:, 1]], axis=1)


class FeatureExtractor:
    """Stateful marker tracker; one instance per camera stream (see module docstring)."""

    def __init__(self, method: str = "roi_centroid", n_markers: int = 1,
                 principal_point: tuple[float, float] | None = None, threshold: int | None = None,
                 blur: int | None = None, roi_radius: int = 15, invert: bool = False, min_area: int = 4,
                 margin: int = 10):
        if not isinstance(method, str) or method not in METHODS:
            raise SettingError(f"unknown feature method {method!r} (known: {', '.join(METHODS)})")
        self.method = method
        self.n_markers = _whole("n_markers", n_markers, 1, MAX_MARKERS)
        self.principal_point = None if principal_point is None else (float(principal_point[0]), float(principal_point[1]))
        self.threshold = _whole("threshold", _DEFAULT_THRESHOLD[method] if threshold is None else threshold, 1, 254)
        self.blur = _whole("blur", _DEFAULT_BLUR[method] if blur is None else blur, 0, MAX_BLUR)
        self.roi_radius = _whole("roi_radius", roi_radius, 1, 256)
        if not isinstance(invert, (bool, np.bool_, int)):
            raise SettingError(f"feature setting 'invert' must be true or false, got {invert!r}")
        self.invert = bool(invert)
        self.min_area = _whole("min_area", min_area, 1, 1 << 20)
        self.margin = _whole("margin", margin, 0, 254)
        if self.blur and self.blur % 2 == 0:
            raise SettingError(f"feature setting 'blur' must be 0 or an odd number of px, got {self.blur}")
        self.reset()

    def reset(self) -> None:
        """Forget all markers: the next frame detects them afresh."""
        self._pos = np.full((self.n_markers, 2), np.nan)  # last pixel (col, row) per marker
        self._prev = np.full((self.n_markers, 2), np.nan)  # the one before, for the prediction
        self._mass = np.full(self.n_markers, np.nan)  # roi weight when found
        self._seen = np.zeros((self.n_markers, 2), dtype=bool)  # found in the last frame
        self._locked = False

    def extract(self, image: np.ndarray) -> np.ndarray:
        """Marker positions (n_markers, 2) in image-plane px (y up) for one uint8 frame (HxW or HxWx3 RGB)."""
        gray = self._gray(image)
        if self.method == "thesis":
            found = self._thesis(gray)
        else:
            found = self._track(gray)
        seen = ~np.isnan(found)
        self._prev = np.where(seen & self._seen, self._pos, np.nan)  # velocity only from consecutive frames
        self._pos = np.where(seen, found, self._pos)  # a lost marker is looked for where it was last
        self._seen = seen
        h, w = gray.shape
        pp = self.principal_point or ((w - 1) / 2.0, (h - 1) / 2.0)
        return np.stack([found[:, 0] - pp[0], pp[1] - found[:, 1]], axis=1)

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def _gray(image: np.ndarray) -> np.ndarray:
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
            raise ValueError(f"image must be uint8 HxW or HxWx3, got {img.dtype} {img.shape}")
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img

    def _mask(self, gray: np.ndarray) -> np.ndarray:
        if self.blur:
            gray = cv2.GaussianBlur(gray, (self.blur, self.blur), 0)
        if self.invert:  # 1 where brighter than the threshold
            return cv2.threshold(gray, self.threshold, 1, cv2.THRESH_BINARY)[1]
        return cv2.threshold(gray, self.threshold - 1, 1, cv2.THRESH_BINARY_INV)[1]  # 1 where darker

    def _blobs(self, gray: np.ndarray) -> np.ndarray:
        """Binary centroids (M, 2) of the thresholded frame's components, largest first."""
        n, _, stats, centroids = cv2.connectedComponentsWithStats(self._mask(gray), connectivity=8)
        keep = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= self.min_area]
        keep.sort(key=lambda i: -stats[i, cv2.CC_STAT_AREA])
        return centroids[keep].reshape(-1, 2)

    def _predicted(self) -> np.ndarray:
        return np.where(np.isnan(self._prev), self._pos, 2 * self._pos - self._prev)

    def _assign(self, candidates: np.ndarray, want: np.ndarray) -> np.ndarray:
        """Candidates (M, 2) assigned to markers `want` (indices): first lock by angle, then nearest."""
        out = np.full((self.n_markers, 2), np.nan)
        if not self._locked:
            if len(candidates) < self.n_markers:
                return out
            chosen = candidates[:self.n_markers]
            centre = chosen.mean(axis=0)
            angle = np.mod(np.arctan2(-(chosen[:, 1] - centre[1]), chosen[:, 0] - centre[0]), 2 * math.pi)
            self._locked = True
            return chosen[np.argsort(angle, kind="stable")]
        pred = self._predicted()
        free = list(range(len(candidates)))
        todo = list(want)
        while todo and free:
            d = [(np.hypot(*(candidates[c] - pred[m])), m, c) for m in todo for c in free]
            _, m, c = min(d)
            out[m] = candidates[c]
            todo.remove(m)
            free.remove(c)
        return out

    def _thesis(self, gray: np.ndarray) -> np.ndarray:
        if self.n_markers == 1:
            m = cv2.moments(self._mask(gray), binaryImage=True)
            return np.array([[m["m10"] / m["m00"], m["m01"] / m["m00"]]]) if m["m00"] > 0 else np.full((1, 2), np.nan)
        return self._assign(self._blobs(gray), range(self.n_markers))

    def _roi_centroid(self, gray: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """(weighted centroid (col, row), weight, touches the image border) in the roi around centre.

        Weight = how much darker than the local background (median of the roi's outer ring) less
        `margin` a pixel is: close to linear in the marker's coverage of the pixel, so the
        centroid is sub-pixel, while sensor noise on the background weighs nothing.
        """
        h, w = gray.shape
        c, r, rad = int(round(centre[0])), int(round(centre[1])), self.roi_radius
        c0, c1, r0, r1 = max(c - rad, 0), min(c + rad + 1, w), max(r - rad, 0), min(r + rad + 1, h)
        if c1 - c0 < 3 or r1 - r0 < 3:
            return centre, 0.0, True
        roi = gray[r0:r1, c0:c1]
        bg = int(np.median(np.concatenate([roi[0], roi[-1], roi[1:-1, 0], roi[1:-1, -1]])))
        if self.invert:
            weight = cv2.subtract(roi, np.full_like(roi, min(bg + self.margin, 255)))
        else:
            weight = cv2.subtract(np.full_like(roi, max(bg - self.margin, 0)), roi)
        m = cv2.moments(weight)
        if m["m00"] <= 0:
            return centre, 0.0, False
        border = ((c0 == 0 and weight[:, 0].any()) or (c1 == w and weight[:, -1].any())
                  or (r0 == 0 and weight[0].any()) or (r1 == h and weight[-1].any()))
        return np.array([c0 + m["m10"] / m["m00"], r0 + m["m01"] / m["m00"]]), m["m00"], bool(border)

    def _refine(self, gray: np.ndarray, guess: np.ndarray) -> tuple[np.ndarray, float, bool]:
        pos, _, _ = self._roi_centroid(gray, guess)
        return self._roi_centroid(gray, pos)

    def _track(self, gray: np.ndarray) -> np.ndarray:
        found = np.full((self.n_markers, 2), np.nan)
        if self._locked:
            pred = self._predicted()
            for i in np.flatnonzero(~np.isnan(pred[:, 0])):
                pos, mass, border = self._refine(gray, pred[i])
                if mass >= 0.5 * self._mass[i] and not border:
                    found[i] = pos
        lost = np.flatnonzero(np.isnan(found[:, 0]))
        if len(lost) == 0:
            return found
        tracked = found[~np.isnan(found[:, 0])]
        candidates = [b for b in self._blobs(gray)
                      if not len(tracked) or np.min(np.hypot(*(tracked - b).T)) > self.roi_radius]
        was_locked = self._locked
        picked = self._assign(np.array(candidates).reshape(-1, 2), lost)
        for i in lost:
            if np.isnan(picked[i, 0]):
                continue
            pos, mass, border = self._refine(gray, picked[i])
            if mass > 0 and not border:
                found[i], self._mass[i] = pos, mass
        if not was_locked and np.isnan(found).any():  # the first lock needs every marker, whole
            self._locked = False
            found[:] = np.nan
        return found
