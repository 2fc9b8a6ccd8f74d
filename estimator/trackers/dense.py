"""`dense`: a region of the frame aligned as a whole to a keyframe, for scenes corners fail on.

Direct alignment: the keyframe's region (default the whole frame minus a border; or `roi_x`,
`roi_y`, `roi_width`, `roi_height`) is matched to each frame by inverse-compositional Gauss-Newton
(estimator.kernels.dense_align) with exactly the warp's freedom (translation, euclidean,
similarity, affine: the model's), jointly with a gain and an offset, so flicker and exposure steps
do not move it. Tukey (or Huber) weights on the residuals keep static dirt, specular spots and
whatever does not move with the sample from pulling the fit. Coarse to fine on a pyramid
(`pyramid` levels above the frame; named apart from texture's `levels`, whose default differs, so
`auto` can take both): the top level takes every pixel of the region, the finer ones the
strongest-gradient pixels of each cell of a grid (`pixels` at most), where the information is.
Each frame starts from the constant-velocity prediction; at the top level a phase correlation of
the keyframe with the frame (as predicted) catches a jump the prediction misses, and the start
whose alignment leaves the smaller residual wins. When the full-size gradients are mostly noise
(low light, sparse beads) every frame is smoothed first (`smooth`, auto: SMOOTH px below
SMOOTH_BELOW), as findTransformECC does always. Shading fixed on the camera (vignetting, an uneven
lamp) does not move with the sample, and where it carries a fair part of the frame's gradients
(SHADING: a sample of broad shapes, strong vignetting) it holds the fit back towards no motion;
then every frame loses its background, a Gaussian of `flatten` of the region's short side (auto:
FLATTEN), and the alignment sees the sample's own detail, which moves.

Frames are aligned to the keyframe, not to the frame before, so errors do not accumulate; a new
keyframe is taken when too little of the region stays in view (`rekey_overlap`), the warp has
turned or sheared it too far (`rekey_deformation`), or the residual has grown past
`rekey_residual` times the keyframe's own noise floor (blur, light drift).

A frame that lands more than `jump_px` from the constant-velocity prediction (a knock, a step of
the stage, found by the retries' phase correlation) is tracked but its points are withheld, with
the jump as the reason: the estimator restarts after it at the new place instead of taking the
jump for motion it then takes seconds to unwind (0: off).

Honest state: an alignment is only a measurement when the region's image gradients along the
warp's weakest direction (the smallest eigenvalue of the normal matrix, gain and offset projected
out, in units of the warp's displacement) carry more than white noise would put there, by
`min_snr` times (the keyframe's noise measured from the frame itself, the noise's share removed
at the best of SCALES of smoothing; per frame, scaled by the gain squared and the residual's
growth). A blank field, a grating moving along its stripes, a dark frame fail it: lost, with the
reason. So does a frame where too few pixels agree with the fit (`min_inliers`), or many fewer
than in the frame before (`max_inlier_drop`: a wrong minimum after a jump the search missed, an
occlusion), or too little of the region is in view (`min_overlap`). A lab moves the sample, not
the optics: once the track has followed its content past the region's extent, a lock, or a frame
read at rest, whose signal gradients the mean of the frames it moved on explains (STATIC_KEY: that
mean keeps only the dust and shading sharp) is lost too, or it would read the sample at rest.

As texture, the output is `points` virtual points fixed in the first frame and carried by the
accumulated warp (estimator.trackers.base.WarpedPoints), so every estimator and model works; after
a loss the next lock starts a new reference frame (reacquired).
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from estimator import kernels
from ground.errors import SettingError
from estimator.trackers import warps
from estimator.trackers.apex import _surface
from estimator.trackers.base import Tracker, WarpedPoints, need
from estimator.trackers.state import TrackState

KIND_CODES = {"translation": 0, "euclidean": 1, "similarity": 2, "affine": 3}
GEOMETRIC = {"translation": 2, "euclidean": 3, "similarity": 4, "affine": 6}  # warp parameters
ROBUST = {"none": 0, "huber": 1, "tukey": 2}
ROBUST_C = {"none": 0.0, "huber": 1.345, "tukey": 4.685}  # 95 % efficiency on Gaussian noise
TOP_MIN = 40  # px: the pyramid's top level keeps at least this much of the region's short side
SCALES = (0.0, 1.5, 4.0)  # px: the smoothings the keyframe's signal is looked for at (the best counts)
MIN_PIXELS = 200  # pixels with a gradient above the noise's kept at least, if there are that many
NOISE_GRADIENTS = 2.0  # full-size pixels kept: gradient above this many noise gradient spreads
SMOOTH = 1.5  # px: the Gaussian `smooth=-1` (auto) puts on every frame when the full-size gradients are noisy
SMOOTH_BELOW = 4.0  # auto smooths when the keyframe's unsmoothed signal-to-noise is below this
STAY = 1.05  # a doubtful alignment is kept over its retries only with a cost under 1 / STAY of theirs
SPREAD_FLOOR = 0.5  # the robust weights' spread is at least this part of the residual noise a right fit leaves
CELL = 8  # px: the grid the finer levels' pixels are picked from (the strongest of each cell)
REMAP_COLUMNS = 256  # the key pixels' sample maps are laid out this wide (OpenCV's remap caps rows and columns)
FLATTEN = 0.05  # of the region's short side: the background `flatten=-1` (auto) takes off a shaded frame
SHADING = 0.04  # auto flattens when the frame's shading carries more than this part of its gradients' energy
SHADING_REDUCE = 8  # the shading is fitted to the region reduced this many times (area averages)
FLAT_SMALL = 2.0  # px: the least Gaussian the background of `flatten` is taken with on its reduced frame
STILL_REDUCE = 4  # the frames' mean while the track moves (what stays put on the optics) is kept this much reduced
MOVING_PX = 0.5  # px per frame: a frame whose step is more than this adds to that mean
STATIC_KEY = 0.1  # a lock after the followed content left the view is refused when that mean explains this share
# Immerkaer's noise kernel: flat regions and linear ramps give zero, noise gives 6 sigma sqrt(pi/2)
_NOISE = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float32)


def noise_sigma(gray: np.ndarray) -> float:
    """The frame's pixel noise (Immerkaer 1996: the mean absolute Laplacian difference; texture
    adds to it, so a floor taken from it is on the safe side)."""
    resp = cv2.filter2D(gray.astype(np.float32), -1, _NOISE)[1:-1, 1:-1]
    return float(math.sqrt(math.pi / 2) * np.mean(np.abs(resp)) / 6.0)


def noise_share(scale: float) -> float:
    """The variance of white noise of unit variance after a Gaussian of `scale` px (0: none, 1)."""
    if scale <= 0:
        return 1.0
    size = 2 * int(math.ceil(3 * scale)) + 1
    return float(np.sum(cv2.getGaussianKernel(size, scale) ** 2) ** 2)


def noise_gradient_share(scale: float) -> float:
    """The variance of a central-difference gradient of white noise of unit variance after a
    Gaussian of `scale` px (0: none, 1/2): the squared norm of the combined filter."""
    if scale <= 0:
        return 0.5
    size = 2 * int(math.ceil(3 * scale)) + 1
    smooth = cv2.getGaussianKernel(size, scale).ravel()
    return float(np.sum(smooth ** 2) * np.sum(np.convolve(smooth, [0.5, 0.0, -0.5]) ** 2))


def flattened(img: np.ndarray, sigma: float) -> np.ndarray:
    """img (float32) less its background, a Gaussian of `sigma` px, plus the background's mean.
    The background is taken on the frame reduced by a power of two (area averages), so that its
    Gaussian is FLAT_SMALL px or more there, and brought back bilinearly: the cost of a small
    blur whatever `sigma`."""
    h, w = img.shape
    factor = 2 ** max(0, int(math.floor(math.log2(max(sigma / FLAT_SMALL, 1.0)))))
    small = img if factor == 1 else cv2.resize(img, (max(w // factor, 1), max(h // factor, 1)),
                                               interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma / factor, borderType=cv2.BORDER_REFLECT)
    background = small if factor == 1 else cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    return cv2.addWeighted(img, 1.0, background, -1.0, float(small.mean()))


def scaled(warp: np.ndarray, factor: float) -> np.ndarray:
    """A pixel warp at a pyramid level `factor` times the size (pyrDown's pixel i is input 2i)."""
    out = warp.copy()
    out[:2, 2] *= factor
    return out


def pyramid(gray: np.ndarray, levels: int) -> list[np.ndarray]:
    out = [gray]
    for _ in range(levels):
        out.append(cv2.pyrDown(out[-1]))
    return out


class KeyLevel:
    """One pyramid level of a keyframe: its chosen pixels, their values and Jacobian."""

    def __init__(self, img: np.ndarray, box: tuple[int, int, int, int], kind: str, cap: int,
                 centre: np.ndarray, radius: float, min_gradient: float = 0.0):
        x0, y0, x1, y1 = box
        f = img.astype(np.float32)
        gx = np.zeros_like(f)
        gy = np.zeros_like(f)
        gx[:, 1:-1] = 0.5 * (f[:, 2:] - f[:, :-2])
        gy[1:-1, :] = 0.5 * (f[2:, :] - f[:-2, :])
        mag = np.hypot(gx, gy)[y0:y1, x0:x1]
        rows, cols = self._pick(mag, cap)
        strong = mag[rows, cols] > min_gradient
        if strong.sum() >= MIN_PIXELS:  # (noise-only pixels add noise and, in a sparse scene, set the spread)
            rows, cols = rows[strong], cols[strong]
        rows, cols = rows + y0, cols + x0
        self.px = np.ascontiguousarray(np.stack([cols, rows], axis=1), dtype=float)
        self.tv = np.ascontiguousarray(f[rows, cols], dtype=float)
        u, v = (self.px[:, 0] - centre[0]) / radius, (self.px[:, 1] - centre[1]) / radius
        self.jac_t = self.jacobian(kind, gx[rows, cols].astype(float), gy[rows, cols].astype(float), u, v, self.tv)
        self.centre, self.radius = centre, radius

    @staticmethod
    def jacobian(kind: str, gx: np.ndarray, gy: np.ndarray, u: np.ndarray, v: np.ndarray,
                 values: np.ndarray) -> np.ndarray:
        """(g + 2, n): the residual's derivatives by the warp's parameters (u, v: the pixels about
        the centre in units of the radius), then by gain and offset."""
        geo = [gx, gy]
        if kind == "euclidean":
            geo += [-v * gx + u * gy]
        elif kind == "similarity":
            geo += [u * gx + v * gy, -v * gx + u * gy]
        elif kind == "affine":
            geo += [u * gx, v * gx, u * gy, v * gy]
        return np.ascontiguousarray(np.stack(geo + [values, np.ones_like(values)]), dtype=float)

    @staticmethod
    def _pick(mag: np.ndarray, cap: int) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of every pixel when they fit in cap, else the strongest of each CELL x CELL
        cell, as many per cell as the cap allows."""
        h, w = mag.shape
        if h * w <= cap:
            rows, cols = np.mgrid[0:h, 0:w]
            return rows.ravel(), cols.ravel()
        nr, nc = h // CELL, w // CELL
        per = int(np.clip(cap // max(nr * nc, 1), 1, CELL * CELL))
        cells = mag[:nr * CELL, :nc * CELL].reshape(nr, CELL, nc, CELL).transpose(0, 2, 1, 3).reshape(nr, nc, -1)
        best = np.argpartition(-cells, per - 1, axis=2)[:, :, :per] if per < CELL * CELL else \
            np.broadcast_to(np.arange(CELL * CELL), (nr, nc, CELL * CELL))
        r0, c0 = np.mgrid[0:nr, 0:nc]
        rows = (r0[:, :, None] * CELL + best // CELL).ravel()
        cols = (c0[:, :, None] * CELL + best % CELL).ravel()
        return rows, cols


class DenseTracker(WarpedPoints, Tracker):
    name = "dense"
    DEFAULTS = {"warp": "auto", "points": 4, "spread": 0.25, "roi_x": 0, "roi_y": 0, "roi_width": 0, "roi_height": 0,
                "border": 0.05, "pyramid": 3,
                "pixels": 20000, "iterations": 12, "tol": 0.005, "weights": "tukey", "smooth": -1.0, "jump_search": True,
                "min_snr": 1.0, "min_inliers": 0.4, "max_inlier_drop": 0.15, "min_overlap": 0.3, "rekey_overlap": 0.8,
                "rekey_deformation": 0.05, "rekey_residual": 2.5, "jump_px": 8.0, "flatten": -1.0}
    CHOICES = {"warp": ("auto",) + warps.KINDS, "weights": tuple(ROBUST)}

    def _check_settings(self) -> None:
        s, n = self.settings, self.name
        need(1 <= s["points"] <= 64, n, "points", "in 1..64", s["points"])
        need(0 < s["spread"] <= 1, n, "spread", "in (0, 1] of the image size", s["spread"])
        self._roi = self._parse_roi()
        need(0 <= s["border"] < 0.4, n, "border", "in [0, 0.4) of the image size", s["border"])
        need(0 <= s["pyramid"] <= 6, n, "pyramid", "in 0..6", s["pyramid"])
        need(100 <= s["pixels"] <= 200000, n, "pixels", "in 100..200000", s["pixels"])
        need(1 <= s["iterations"] <= 100, n, "iterations", "in 1..100", s["iterations"])
        need(0 < s["tol"] <= 1, n, "tol", "in (0, 1] px", s["tol"])
        need(s["smooth"] == -1 or 0 <= s["smooth"] <= 10, n, "smooth", "-1 (auto) or in 0..10 px", s["smooth"])
        need(0 < s["min_snr"] <= 1000, n, "min_snr", "in (0, 1000]", s["min_snr"])
        for key in ("min_inliers", "max_inlier_drop", "min_overlap", "rekey_overlap"):
            need(0 < s[key] < 1, n, key, "in (0, 1)", s[key])
        need(s["min_overlap"] < s["rekey_overlap"], n, "min_overlap", "below rekey_overlap", s["min_overlap"])
        need(0 < s["rekey_deformation"] <= 0.5, n, "rekey_deformation", "in (0, 0.5]", s["rekey_deformation"])
        need(1 < s["rekey_residual"] <= 100, n, "rekey_residual", "in (1, 100]", s["rekey_residual"])
        need(s["flatten"] == -1 or 0 <= s["flatten"] <= 0.5, n, "flatten",
             "-1 (auto), 0 (off) or in (0, 0.5] of the region's short side", s["flatten"])
        need(s["jump_px"] == 0 or 1 <= s["jump_px"] <= 10000, n, "jump_px", "0 (off) or in 1..10000 px", s["jump_px"])

    def _parse_roi(self) -> tuple[int, int, int, int] | None:
        """None (the frame minus the border) when roi_width and roi_height are 0, else
        (x, y, width, height) px."""
        s, n = self.settings, self.name
        for key in ("roi_x", "roi_y", "roi_width", "roi_height"):
            need(s[key] >= 0, n, key, "0 or more px", s[key])
        if s["roi_width"] == 0 and s["roi_height"] == 0:
            return None
        need(s["roi_width"] >= 16, n, "roi_width", "0 (no roi) or at least 16 px", s["roi_width"])
        need(s["roi_height"] >= 16, n, "roi_height", "0 (no roi) or at least 16 px", s["roi_height"])
        return s["roi_x"], s["roi_y"], s["roi_width"], s["roi_height"]

    def reset(self) -> None:
        """Forget everything, the optics' still layer too (it outlives a lost lock: that is its use)."""
        self._still: np.ndarray | None = None  # the sum of the reduced frames the track moved on
        self._still_n = 0
        self._path = np.zeros(2)  # px: the followed content's displacement, and its extent, since the first lock
        self._path_lo, self._path_hi = np.zeros(2), np.zeros(2)
        super().reset()

    def _reset(self) -> None:
        self._ref: np.ndarray | None = None  # virtual points in the reference frame's pixels
        self._levels: list[KeyLevel] = []  # the keyframe, finest first
        self._key_top: np.ndarray | None = None  # the keyframe's top level (phase correlation)
        self._key_warp = np.eye(3)  # reference frame -> keyframe
        self._warp = np.eye(3)  # keyframe -> latest frame
        self._warp_prev: np.ndarray | None = None
        self._photo = np.array([1.0, 0.0])
        self._floor = 1.0  # the keyframe's residual noise floor (grey levels)
        self._min_spread = 0.0  # the robust weights' least spread (grey levels, full size)
        # the keyframe's signal gradient^2 along the weakest direction, and white noise's share of it
        self._signal, self._kappa = 0.0, 0.5
        self._snr = 0.0  # their ratio (per sigma^2 of the keyframe's noise)
        self._spread0 = 0.0  # the residual spread of the first frame aligned to the keyframe
        self._smooth = 0.0  # px: the Gaussian every frame gets (decided at the lock)
        self._flatten = 0.0  # of the region's short side: the background every frame loses (decided at the lock)
        self._recent: tuple[float, float] | None = None  # the last frame's (spread, inliers) at full size
        self._corners = np.zeros((4, 2))  # the region's corners (how far a warp moves it)

    # -- the keyframe ----------------------------------------------------------------------------
    def _box(self, shape: tuple[int, int]) -> tuple[int, int, int, int]:
        h, w = shape
        if self._roi is not None:
            x, y, rw, rh = self._roi
            if x + rw > w or y + rh > h:
                raise SettingError(f"the roi of dense ({x},{y},{rw},{rh}) does not fit a {w}x{h} frame")
            return x, y, x + rw, y + rh
        b = int(round(self.settings["border"] * min(w, h)))
        return b, b, w - b, h - b

    def _top(self, box: tuple[int, int, int, int]) -> int:
        """Pyramid levels above the frame: `pyramid`, fewer if the region would get too small."""
        short = min(box[2] - box[0], box[3] - box[1])
        return int(max(0, min(self.settings["pyramid"], math.floor(math.log2(max(short, 1) / TOP_MIN)))))

    def _new_key(self, gray: np.ndarray, warp_to_here: np.ndarray) -> float:
        """Make gray (as the camera gave it: its noise is measured) the keyframe, smoothed as
        every frame is; returns its signal-to-noise."""
        box = self._box(gray.shape)
        top = self._top(box)
        pyr = pyramid(self._smoothed(gray), top)
        cap = int(self.settings["pixels"])
        region = gray[box[1]:box[3], box[0]:box[2]]
        sigma = max(noise_sigma(region), 0.5)
        self._levels = []
        for lv, img in enumerate(pyr):
            f = 0.5 ** lv
            b = (math.ceil(box[0] * f), math.ceil(box[1] * f), int(box[2] * f), int(box[3] * f))
            centre = np.array([(b[0] + b[2] - 1) / 2.0, (b[1] + b[3] - 1) / 2.0])
            radius = 0.5 * math.hypot(b[2] - b[0], b[3] - b[1]) / math.sqrt(3.0)  # RMS radius of the box
            self._levels.append(KeyLevel(img, b, self.kind, cap if lv < top else 10 ** 9, centre, radius,
                                         NOISE_GRADIENTS * math.sqrt(noise_gradient_share(self._smooth)) * sigma
                                         if lv == 0 else 0.0))
        self._key_top = self._top_crop(pyr[-1], self._levels[-1])
        self._key_warp, self._warp, self._warp_prev = warp_to_here, np.eye(3), None
        self._recent = None
        self._corners = np.array([[box[0], box[1]], [box[2], box[1]], [box[0], box[3]], [box[2], box[3]]], float)
        self._floor = math.sqrt(2.0) * sigma  # the residual of two frames of that noise
        self._min_spread = SPREAD_FLOOR * self._floor * math.sqrt(noise_share(self._smooth))
        found = [self._signal_gradient(region, sigma, scale) for scale in SCALES]
        self._signal, self._kappa = max(found, key=lambda sk: sk[0] / sk[1])
        self.raw_snr = found[0][0] / (found[0][1] * sigma * sigma)
        self._snr = self._signal / (self._kappa * sigma * sigma)
        self._spread0 = 0.0
        return self._snr

    def _signal_gradient(self, region: np.ndarray, sigma: float, scale: float) -> tuple[float, float]:
        """(the squared gradient of the region smoothed at `scale` px along the warp's weakest
        direction, less what white noise of `sigma` puts there; kappa: that noise's share per
        sigma^2). Per pixel, in units of the warp's displacement fields (white noise's Hessian is
        kappa sigma^2 times the fields' mean products), gain and offset projected out. Every
        stride-th pixel of the whole region, not the chosen pixels: picking the strongest gradients
        of each cell picks the strongest noise of a blank one."""
        f = region.astype(np.float32)
        kappa = noise_gradient_share(scale)
        if scale > 0:
            f = cv2.GaussianBlur(f, (0, 0), scale, borderType=cv2.BORDER_REFLECT)
        stride = max(2, int(round(scale)))
        gx = 0.5 * (f[1:-1:stride, 2::stride] - f[1:-1:stride, :-2:stride])
        gy = 0.5 * (f[2::stride, 1:-1:stride] - f[:-2:stride, 1:-1:stride])
        h, w = min(gx.shape[0], gy.shape[0]), min(gx.shape[1], gy.shape[1])
        gx, gy = gx[:h, :w].ravel(), gy[:h, :w].ravel()
        rows, cols = np.mgrid[0:h, 0:w]
        u, v = cols - (w - 1) / 2.0, rows - (h - 1) / 2.0
        radius = math.sqrt(float(np.mean(u * u + v * v))) or 1.0
        u, v = (u / radius).ravel(), (v / radius).ravel()
        g = GEOMETRIC[self.kind]
        jac = KeyLevel.jacobian(self.kind, gx, gy, u, v, f[1:-1:stride, 1:-1:stride][:h, :w].ravel())
        one, zero = np.ones_like(u), np.zeros_like(u)
        fx = KeyLevel.jacobian(self.kind, one, zero, u, v, one)[:g]  # x displacement of each parameter
        fy = KeyLevel.jacobian(self.kind, zero, one, u, v, one)[:g]
        fields = (fx @ fx.T + fy @ fy.T) / len(u)
        hess = jac @ jac.T / len(u)
        try:
            schur = hess[:g, :g] - hess[:g, g:] @ np.linalg.solve(hess[g:, g:], hess[g:, :g])
            low = np.linalg.cholesky(fields)
            whitened = np.linalg.solve(low, np.linalg.solve(low, schur).T)
        except np.linalg.LinAlgError:
            return 0.0, kappa
        return float(np.linalg.eigvalsh(0.5 * (whitened + whitened.T))[0]) - kappa * sigma * sigma, kappa

    @staticmethod
    def _top_crop(img: np.ndarray, level: KeyLevel):
        """(the top level's region, centred and cut to sizes the DFT takes as they are (OpenCV's
        phase correlation is half a pixel off on others), its corner, a Hanning window)."""
        x0, y0 = int(level.px[:, 0].min()), int(level.px[:, 1].min())
        x1, y1 = int(level.px[:, 0].max()) + 1, int(level.px[:, 1].max()) + 1
        w = max(n for n in range(8, x1 - x0 + 1) if cv2.getOptimalDFTSize(n) == n)
        h = max(n for n in range(8, y1 - y0 + 1) if cv2.getOptimalDFTSize(n) == n)
        x0, y0 = x0 + (x1 - x0 - w) // 2, y0 + (y1 - y0 - h) // 2
        return (img[y0:y0 + h, x0:x0 + w].astype(np.float32), (x0, y0),
                cv2.createHanningWindow((w, h), cv2.CV_32F))

    # -- per frame -------------------------------------------------------------------------------
    def _smoothed(self, gray: np.ndarray) -> np.ndarray:
        """The frame as aligned: smoothed in float32 (rounded back to 8 bits, a smoothed frame's
        residuals are 0 or 1 grey level, and the robust spread flips between the two), and
        flattened (`flatten`)."""
        out = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), self._smooth) if self._smooth > 0 else gray
        if self._flatten > 0:
            box = self._box(gray.shape)
            out = flattened(out.astype(np.float32, copy=False), self._flatten * min(box[2] - box[0], box[3] - box[1]))
        return out

    def _shading(self, gray: np.ndarray) -> float:
        """The part of the region's gradient energy (as aligned, white noise's share taken off)
        that its shading carries: a quadratic surface fitted to the region. Shading that stays on
        the camera (vignetting, an uneven lamp) moves when the sample does not, and pulls the fit
        towards no motion by about that part; a sample's own broad shapes are fitted by a
        quadratic only in small part."""
        x0, y0, x1, y1 = self._box(gray.shape)
        region = gray[y0:y1, x0:x1]
        h, w = region.shape
        small = cv2.resize(region.astype(np.float32), (max(w // SHADING_REDUCE, 3), max(h // SHADING_REDUCE, 3)),
                           interpolation=cv2.INTER_AREA)
        sy, sx = np.gradient(_surface(small, lambda _, kept: kept, 1))
        sx, sy = sx * small.shape[1] / w, sy * small.shape[0] / h  # per px of the region
        f = self._smoothed(gray)[y0:y1, x0:x1].astype(np.float32)
        gx, gy = 0.5 * (f[1:-1, 2:] - f[1:-1, :-2]), 0.5 * (f[2:, 1:-1] - f[:-2, 1:-1])
        sigma = max(noise_sigma(region), 0.5)
        signal = float(np.mean(gx * gx + gy * gy)) - 2.0 * noise_gradient_share(self._smooth) * sigma * sigma
        return float(np.mean(sx * sx + sy * sy)) / signal if signal > 0 else 0.0

    def _lock(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        smooth, flatten = self.settings["smooth"], self.settings["flatten"]
        self._smooth, self._flatten = max(smooth, 0.0), max(flatten, 0.0)
        snr = self._new_key(gray, np.eye(3))
        if smooth < 0:  # auto: smooth every frame when the full-size gradients are mostly noise
            self._smooth = SMOOTH if self.raw_snr < SMOOTH_BELOW else 0.0
        if flatten < 0:  # auto: take the background off when the camera's shading would pull the fit
            self._flatten = FLATTEN if self._shading(gray) > SHADING else 0.0
        if self._smooth != max(smooth, 0.0) or self._flatten != max(flatten, 0.0):
            snr = self._new_key(gray, np.eye(3))
        out = np.full((self.n_points, 2), np.nan)
        found = len(self._levels[0].tv)
        if snr < self.settings["min_snr"]:
            self._reset()
            return out, self._state(out, found=found, reason=self._not_distinct(snr))
        still = self._on_still(gray)
        if still:
            self._reset()
            return out, self._state(out, found=found, reason=still)
        self._ref = self._virtual(gray.shape)
        out = self._ref.copy()
        return out, self._state(out, found=found, inliers=found, score=1.0)

    def _on_still(self, gray: np.ndarray) -> str:
        """Why a lock on this frame, or a track reading it at rest, would be on the optics, or ""."""
        share = self._still_share(gray)
        if share <= STATIC_KEY:
            return ""
        return (f"the region holds what stayed put while the track moved ({100 * share:.0f} % of its signal "
                f"gradients, {100 * STATIC_KEY:.0f} % allowed) and the content it followed has left the view: "
                f"dust or shading on the optics, not the sample")

    def _still_share(self, gray: np.ndarray) -> float:
        """The share of the region's signal gradient energy that the mean of the frames the track
        moved on explains, once the content followed has moved past the region's extent (0 before).
        A lab moves the sample, not the optics: what that mean keeps sharp is dust and shading, and
        a lock on it after the sample has gone would read the sample at rest."""
        x0, y0, x1, y1 = self._box(gray.shape)
        if self._still is None or np.all(self._path_hi - self._path_lo < (x1 - x0, y1 - y0)):
            return 0.0
        r = STILL_REDUCE
        b = (x0 // r, y0 // r, x1 // r, y1 // r)
        mean = self._still[b[1]:b[3], b[0]:b[2]] / self._still_n
        key = self._reduced(gray)[b[1]:b[3], b[0]:b[2]]
        (mx, my), (kx, ky) = (np.gradient(mean), np.gradient(key))
        mm = float(np.sum(mx * mx + my * my))
        # white noise of sigma, area-averaged r x r, puts sigma^2 / (2 r^2) in each central difference
        noise = noise_sigma(gray[y0:y1, x0:x1]) ** 2 / (r * r) * mx.size
        signal = float(np.sum(kx * kx + ky * ky)) - noise
        if mm <= 0 or signal <= 0:
            return 0.0
        return float(np.sum(mx * kx + my * ky)) ** 2 / mm / signal

    def _reduced(self, gray: np.ndarray) -> np.ndarray:
        h, w = gray.shape
        return cv2.resize(gray.astype(np.float32), (w // STILL_REDUCE, h // STILL_REDUCE), interpolation=cv2.INTER_AREA)

    def _moved(self, raw: np.ndarray, step: np.ndarray) -> bool:
        """Adds the frame to the still layer's mean when the followed content moved on it (True)."""
        if math.hypot(step[0], step[1]) <= MOVING_PX:
            return False
        small = self._reduced(raw)
        self._still = small if self._still is None else self._still + small
        self._still_n += 1
        self._path = self._path + step
        self._path_lo, self._path_hi = np.minimum(self._path_lo, self._path), np.maximum(self._path_hi, self._path)
        return True

    def _not_distinct(self, snr: float) -> str:
        return (f"the region does not fix the {self.kind} warp: its gradients along the weakest direction "
                f"carry {snr:.2f} x the noise's, {self.settings['min_snr']:g} needed (blank field, stripes "
                f"along the motion, or dark)")

    def _align(self, pyr: list[np.ndarray], start: np.ndarray, photo: np.ndarray, lv: int, weights: str = ""):
        """One level's alignment from `start` (a level-0 pixel warp), with the `weights` setting's
        robust weights or those named: (status, warp, photo, stats, hess)."""
        s, key = self.settings, self._levels[lv]
        weights = weights or s["weights"]
        warp = np.ascontiguousarray(scaled(start, 0.5 ** lv)[:2])
        photo = photo.copy()
        hess = np.zeros((key.jac_t.shape[0],) * 2)
        stats = np.zeros(6)
        status = kernels.dense_align(pyr[lv], key.px, key.tv, key.jac_t, KIND_CODES[self.kind], key.centre,
                                     key.radius, warp, photo, int(s["iterations"]), float(s["tol"]) * 0.5 ** lv,
                                     ROBUST[weights], ROBUST_C[weights], self._min_spread * 0.5 ** lv, hess, stats)
        full = np.vstack([warp, [0.0, 0.0, 1.0]])
        return status, scaled(full, 2.0 ** lv), photo, stats, hess

    def _jump(self, pyr: list[np.ndarray], start: np.ndarray) -> np.ndarray | None:
        """A start shifted by the phase correlation of the keyframe's top level with the frame
        sampled where `start` puts it; None when it agrees with start within a pixel there."""
        top = len(self._levels) - 1
        key, (x0, y0), window = self._key_top
        h, w = key.shape
        a = scaled(start, 0.5 ** top)
        shift = np.array([[1.0, 0.0, x0], [0.0, 1.0, y0], [0.0, 0.0, 1.0]])
        seen = cv2.warpAffine(pyr[top], (a @ shift)[:2], (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
        (dx, dy), response = cv2.phaseCorrelate(key, seen, window)
        if math.hypot(dx, dy) < 1.0 or response < 0.05:
            return None
        move = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])
        return start @ scaled(move, 2.0 ** top)

    def _off(self, warp: np.ndarray, start: np.ndarray) -> float:
        """px the warp moves the region's corners from where `start` puts them (at most)."""
        return float(np.max(np.abs(warps.apply(warp, self._corners) - warps.apply(start, self._corners))))

    def _doubtful(self, result, start: np.ndarray) -> bool:
        """Whether an alignment of the full-resolution level alone from the prediction cannot be
        trusted: it failed, left a residual or an inlier fraction clearly worse than the frame
        before's, or went far from the prediction (past what the fine level's gradients see)."""
        status, warp, _, stats, _ = result
        spread, inliers = stats[0], stats[2]
        return (status != 0 or spread > 1.25 * self._recent[0] or inliers < self._recent[1] - 0.05
                or self._off(warp, start) > 1.0)

    def _coarse_to_fine(self, pyr: list[np.ndarray], start: np.ndarray):
        """Every level from the top down; at the top, also from the phase correlation's start."""
        top = len(self._levels) - 1
        result = self._align(pyr, start, self._photo, top)
        if self.settings["jump_search"] and top > 0:
            other = self._jump(pyr, start)
            if other is not None:
                alt = self._align(pyr, other, self._photo, top)
                if alt[0] == 0 and (result[0] != 0 or alt[3][0] < result[3][0]):
                    result = alt
        for lv in range(top - 1, -1, -1):
            if result[0] != 0:
                break
            result = self._align(pyr, result[1], result[2], lv)
        return result

    def _graduated(self, gray: np.ndarray, start: np.ndarray):
        """The full-size alignment from `start` with Huber weights, then Tukey's from there: Tukey's,
        scaled by the median residual, gives up every pixel of a sparse scene's objects (beads) as an
        outlier once they are a pixel off, as after a reversal the prediction is; Huber's keep
        pulling. (None: the setting's weights are not Tukey's.)"""
        if self.settings["weights"] != "tukey":
            return None
        first = self._align([gray], start, self._photo, 0, "huber")
        return self._align([gray], first[1], first[2], 0) if first[0] == 0 else first

    def _cost(self, gray: np.ndarray, result) -> float:
        """The full-size key pixels' mean squared residual under a result's warp, gain and offset,
        each capped at the robust constant times the keyframe's noise floor (outside the frame:
        the cap): two alignments compared on one scale. Their own spreads (median residuals) are
        the background's noise on a sparse scene whichever is right, and the one that gives the
        sparse objects up as outliers looks the better by them."""
        key, (_, warp, (gain, offset), _, _) = self._levels[0], result
        at = key.px @ warp[:2, :2].T + warp[:2, 2]
        n = len(at)
        rows = -(-n // REMAP_COLUMNS)  # the maps as a block: remap takes fewer than 32767 rows
        maps = np.full((rows * REMAP_COLUMNS, 2), -1.0, dtype=np.float32)
        maps[:n] = at
        maps = maps.reshape(rows, REMAP_COLUMNS, 2)
        seen = cv2.remap(gray.astype(np.float32), maps[..., 0], maps[..., 1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan")).ravel()[:n]
        cap = (ROBUST_C["tukey"] * self._floor) ** 2
        return float(np.mean(np.minimum(np.nan_to_num((seen - gain * key.tv - offset) ** 2, nan=cap), cap)))

    def _track(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        if self._ref is None:
            return self._lock(gray)
        s = self.settings
        raw, gray = gray, self._smoothed(gray)
        start = self._warp if self._warp_prev is None else self._warp @ np.linalg.inv(self._warp_prev) @ self._warp
        result = self._align([gray], start, self._photo, 0) if self._recent is not None else None
        if result is None or self._doubtful(result, start):
            # retried with graduated weights and coarse to fine, the three compared on one scale; the
            # doubtful one stays only when clearly better (converged in one step, its stats are stale)
            tries = [result, self._graduated(gray, start) if result is not None else None,
                     self._coarse_to_fine(pyramid(gray, len(self._levels) - 1), start)]
            tries = [r for r in tries if r is not None]
            good = [r for r in tries if r[0] == 0]
            doubt = result
            result = min(good, key=lambda r: self._cost(gray, r) * (STAY if r is doubt else 1.0)) if good else tries[-1]
        status, warp, photo, stats, _ = result
        spread, wsum, inliers, overlap = stats[:4]
        out = np.full((self.n_points, 2), np.nan)
        n = len(self._levels[0].tv)
        reason = ""
        if status == 2 or overlap < s["min_overlap"]:
            reason = f"{100 * overlap:.0f} % of the region in view, {100 * s['min_overlap']:.0f} % needed"
        elif status == 1 or not 0.05 < photo[0] < 20:
            reason = "the alignment diverged (singular normal matrix or gain collapsed)"
        elif inliers < s["min_inliers"]:
            reason = (f"{100 * inliers:.0f} % of the pixels agree with the alignment, "
                      f"{100 * s['min_inliers']:.0f} % needed")
        elif self._recent is not None and inliers < self._recent[1] - s["max_inlier_drop"]:
            reason = (f"the pixels agreeing with the alignment fell from {100 * self._recent[1]:.0f} % to "
                      f"{100 * inliers:.0f} % (a wrong match or an occlusion)")
        else:
            growth = (self._spread0 / spread) ** 2 if self._spread0 else 1.0
            snr = self._snr * photo[0] ** 2 * growth
            if snr < s["min_snr"]:
                reason = self._not_distinct(snr)
        if reason:
            self._reset()
            return out, self._state(out, found=n, inliers=int(inliers * overlap * n), too_few=False, reason=reason)
        if self._warp_prev is not None:
            centre = self._corners.mean(axis=0, keepdims=True)
            step = (warps.apply(warp, centre) - warps.apply(self._warp_prev, centre))[0]
            reason = "" if self._moved(raw, step) else self._on_still(raw)  # read at rest: on the optics?
            if reason:
                self._reset()
                return out, self._state(out, found=n, inliers=int(inliers * overlap * n), too_few=False, reason=reason)
        jump = self._off(warp, start) if self._warp_prev is not None else 0.0
        jumped = 0 < s["jump_px"] < jump
        if jumped:  # the motion before it carries on from the new place (the prediction's step kept)
            self._warp_prev, self._warp = warp @ np.linalg.inv(np.linalg.inv(self._warp_prev) @ self._warp), warp
        else:
            self._warp_prev, self._warp = self._warp, warp
        self._photo = photo
        self._recent = (spread, inliers)
        self._spread0 = self._spread0 or spread
        total = warp @ self._key_warp
        out = warps.apply(total, self._ref)
        counts = dict(found=int(round(overlap * n)), inliers=int(round(inliers * overlap * n)))
        if jumped:
            state = self._state(np.full_like(out, np.nan), **counts, too_few=False,
                                reason=f"the frame jumped {jump:.0f} px from the prediction ({s['jump_px']:g} px "
                                       "allowed): tracked on, the estimate restarts after it")
        else:
            state = self._state(out, **counts, outliers=int(round((1 - inliers) * overlap * n)), score=float(inliers))
        if (overlap < s["rekey_overlap"] or warps.deformation(warp) > s["rekey_deformation"]
                or spread > s["rekey_residual"] * self._floor):
            prev_step = warp @ np.linalg.inv(self._warp_prev)
            self._new_key(raw, total)
            self._warp_prev = np.linalg.inv(prev_step)  # the constant-velocity prediction carries over
            self._photo = np.array([1.0, 0.0])
        return (np.full_like(out, np.nan) if jumped else out), state
