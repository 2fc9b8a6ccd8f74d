"""What the sample looks like: the moving layer of a foreign scene, rendered exactly for a warp.

A layer gives float light (relative, 0..1) for the (2, 3) pixel warp from its pose at t = 0 to
now. Photographs and noise fields are warped by drivers.sim.warp (sub-pixel exact); gratings and
beads are evaluated analytically at the warped coordinates; the tip is drivers.sim.scenes' tip
outline, turned to enter from any border, dark (bright field) or glowing (dark field), over a
static background or none. Everything that stays put (illumination, dirt, a background) is the
optics' (simulators.foreign.conditions) or the tip's own `background`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from drivers.sim.scenes import SAMPLE, TIP_APEX_RADIUS, tip_transmission
from drivers.sim.warp import warp_affine_exact

BORDERS = {  # where the shank leaves the frame: unit (col, row) from the apex into the shank
    "left": (-1.0, 0.0), "right": (1.0, 0.0), "top": (0.0, -1.0), "bottom": (0.0, 1.0),
    "upper-right": (math.sqrt(0.5), -math.sqrt(0.5)),
}


class Layer(Protocol):
    """The moving part of a scene."""

    def light(self, warp: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """float32 (h, w) light for the (2, 3) pixel warp from t = 0."""
        ...


def photo(name: str) -> np.ndarray:
    """A grey public-domain sample image: scikit-image's bundled data by name, or drivers.sim's gravel."""
    if name == "gravel_rig":
        return cv2.imread(str(SAMPLE), cv2.IMREAD_GRAYSCALE)
    import skimage.data
    img = getattr(skimage.data, name)()
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2GRAY)
    if img.dtype != np.uint8:  # float or 16-bit data (hubble, cells): stretched to 8 bits
        img = cv2.normalize(img.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img


def _centred(sample_shape: tuple[int, int], zoom: float, size: tuple[int, int]) -> np.ndarray:
    """3x3 map from sample pixel to camera pixel: the sample's centre on the frame's, zoomed."""
    (sh, sw), (w, h) = sample_shape, size
    return np.array([[zoom, 0, (w - 1) / 2 - zoom * (sw - 1) / 2], [0, zoom, (h - 1) / 2 - zoom * (sh - 1) / 2],
                     [0, 0, 1]])


@dataclass
class Warped:
    """A sampled image (float light) fixed to the sample: zoom camera px per sample px at t = 0."""

    sample: np.ndarray
    zoom: float

    def light(self, warp: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        m = np.vstack([warp, [0, 0, 1]]) @ _centred(self.sample.shape, self.zoom, size)
        return warp_affine_exact(self.sample, m[:2], size)


def photo_layer(name: str, size: tuple[int, int], reach: float, contrast: float = 0.85, floor: float = 0.12,
                pad: int = 0) -> Warped:
    """A photograph zoomed so that it covers every pixel the view reaches: a disc of `reach`
    camera px about the frame's centre (no reflected edge ever shows); pad: a margin of `floor`
    around it instead (a sample that can slide out of view)."""
    src = photo(name).astype(np.float32) / 255.0 * contrast + floor
    zoom = 1.03 * 2 * reach / min(src.shape) if not pad else 1.15 * max(size[0] / src.shape[1], size[1] / src.shape[0])
    if zoom < 1:  # coarser than the sample's pixels: filter, or it aliases
        src = cv2.GaussianBlur(src, (0, 0), 0.7 / zoom)
    if pad:
        src = np.pad(src, pad, constant_values=floor)
    return Warped(src, zoom)


def noise_layer(size: tuple[int, int], reach: float, contrast: float, smooth: float, seed: int) -> Warped:
    """Smooth random texture of relative contrast `contrast` (std), correlation ~`smooth` px,
    covering a disc of `reach` px about the frame's centre."""
    n = int(2 * reach) + 8
    rng = np.random.default_rng(seed)
    field = cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), smooth)
    field *= contrast / max(float(field.std()), 1e-9)
    return Warped((0.55 + field).astype(np.float32), 1.0)


@dataclass
class Grating:
    """Sinusoidal stripes of `period` px at `angle` (rad, of the stripes' normal), or two crossed."""

    period: float
    angle: float
    contrast: float = 0.35
    crossed: bool = False

    def light(self, warp: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        w, h = size
        inv = np.linalg.inv(np.vstack([warp, [0, 0, 1]]))
        cols, rows = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        sx = inv[0, 0] * cols + inv[0, 1] * rows + inv[0, 2] - (w - 1) / 2
        sy = inv[1, 0] * cols + inv[1, 1] * rows + inv[1, 2] - (h - 1) / 2
        k = 2 * math.pi / self.period
        out = np.cos(k * (math.cos(self.angle) * sx + math.sin(self.angle) * sy))
        if self.crossed:
            a2 = self.angle + math.pi / 2.6
            out = 0.5 * (out + np.cos(0.8 * k * (math.cos(a2) * sx + math.sin(a2) * sy)))
        return (0.5 + self.contrast * out).astype(np.float32)


@dataclass
class Beads:
    """Sparse fluorescent beads: Gaussian spots (sigma px) on a dark field, fixed to the sample."""

    centres: np.ndarray  # (N, 2) camera px at t = 0
    peaks: np.ndarray  # (N,) relative brightness
    sigma: float = 1.6
    background: float = 0.04

    @classmethod
    def scattered(cls, size: tuple[int, int], count: int, seed: int, sigma: float = 1.6) -> "Beads":
        w, h = size
        rng = np.random.default_rng(seed)
        margin = 0.25 * max(w, h)  # some start outside and drift in
        centres = np.c_[rng.uniform(-margin, w + margin, count), rng.uniform(-margin, h + margin, count)]
        return cls(centres, rng.uniform(0.35, 0.9, count), sigma)

    def light(self, warp: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        w, h = size
        out = np.full((h, w), self.background, np.float32)
        pts = self.centres @ warp[:, :2].T + warp[:, 2]
        r = int(math.ceil(4 * self.sigma))
        for (c, rw), peak in zip(pts, self.peaks):
            c0, c1, r0, r1 = max(int(c) - r, 0), min(int(c) + r + 2, w), max(int(rw) - r, 0), min(int(rw) + r + 2, h)
            if c0 >= c1 or r0 >= r1:
                continue
            yy, xx = np.mgrid[r0:r1, c0:c1]
            out[r0:r1, c0:c1] += peak * np.exp(-((xx - c) ** 2 + (yy - rw) ** 2) / (2 * self.sigma ** 2))
        return out


@dataclass
class Tip:
    """The micrometer tip of drivers.sim.scenes, its apex at `apex` (camera px at t = 0), its
    shank leaving through `border`; dark (transmission) or bright (dark field: it scatters light
    on a dark field); over `background` (static float light, None: an even field)."""

    apex: tuple[float, float]
    border: str
    bright: bool = False
    background: np.ndarray | None = None

    def light(self, warp: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        w, h = size
        apex = warp[:, :2] @ np.asarray(self.apex) + warp[:, 2]
        d = warp[:, :2] @ np.asarray(BORDERS[self.border])
        d /= np.hypot(*d)
        centre = apex + TIP_APEX_RADIUS * d
        cols, rows = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        tr = tip_transmission(cols - np.float32(centre[0]), rows - np.float32(centre[1]), d, h)
        if self.bright:
            return (0.05 + 0.8 * (1.0 - tr)).astype(np.float32)
        return tr if self.background is None else tr * self.background


def static_background(name: str, size: tuple[int, int], defocus: float = 3.0, contrast: float = 0.35) -> np.ndarray:
    """A textured, out-of-focus, motionless background (float light around 0.75)."""
    src = photo_layer(name, size, 0.5 * math.hypot(*size), contrast=contrast, floor=0.55).light(np.eye(2, 3), size)
    return cv2.GaussianBlur(src, (0, 0), defocus)


@dataclass
class Blank:
    """An even field: nothing to track."""

    level: float = 0.7

    def light(self, warp: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        w, h = size
        return np.full((h, w), self.level, np.float32)
