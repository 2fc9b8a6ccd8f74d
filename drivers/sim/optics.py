"""What a microscope camera adds to the light from the sample: uneven illumination, dust on the
optics, defocus, shot and read noise, 8-bit quantisation.

Everything static (illumination, dust) stays in image coordinates while the sample moves, which is
what a tracker must learn to ignore.
"""
from __future__ import annotations

import math

import cv2
import numpy as np


def illumination(width: int, height: int, level: float, vignetting: float, gradient: float,
                 unevenness: float, rng: np.random.Generator) -> np.ndarray:
    """float32 (h, w) bright field: a linear gradient (relative peak-to-peak `gradient` across the
    diagonal), a few broad bumps (relative `unevenness`) and radial fall-off (`vignetting`)."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    u, v = xx / max(width - 1, 1) - 0.5, yy / max(height - 1, 1) - 0.5
    angle = rng.uniform(0, 2 * math.pi)
    field = 1.0 + gradient * (math.cos(angle) * u + math.sin(angle) * v)
    for _ in range(4):
        cu, cv, s = rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.15, 0.35)
        field += unevenness * rng.uniform(-1, 1) * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * s * s))
    r2 = (2 * u) ** 2 + (2 * v) ** 2
    field *= 1.0 - vignetting * r2 / 2.0
    return (0.95 * level * field).astype(np.float32)


def dust(width: int, height: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """float32 (h, w) transmission of `count` static specks (radius 1-4 px, 15-60 % darker)."""
    t = np.ones((height, width), np.float32)
    for _ in range(count):
        col, row = rng.uniform(0, width), rng.uniform(0, height)
        radius, depth = rng.uniform(1.0, 4.0), rng.uniform(0.15, 0.6)
        pad = int(radius) + 3
        c0, c1 = max(int(col) - pad, 0), min(int(col) + pad + 1, width)
        r0, r1 = max(int(row) - pad, 0), min(int(row) + pad + 1, height)
        yy, xx = np.mgrid[r0:r1, c0:c1].astype(np.float32)
        cover = np.clip(radius + 0.5 - np.hypot(xx - col, yy - row), 0.0, 1.0)
        t[r0:r1, c0:c1] *= 1.0 - depth * cover
    return t


class NoisePool:
    """Unit Gaussian noise drawn once, POOL_FRAMES frames of it; each frame takes a window at a
    random offset. Within a frame the values are independent; from frame to frame they are the
    same draws shifted by a random offset, which no tracker or estimator can tell from fresh ones.
    For real-time runs, whose frames are never reproduced: a frame then costs an offset instead of
    a frame of normals. A virtual-clock run draws every frame from the seeded generator."""

    POOL_FRAMES = 4

    def __init__(self, width: int, height: int, seed: int = 0):
        self._rng = np.random.default_rng(seed + 52711)
        self._size, self._shape = width * height, (height, width)
        self._pool = self._rng.standard_normal(self._size * self.POOL_FRAMES + 1, dtype=np.float32)
        self._pool.flags.writeable = False

    def window(self) -> np.ndarray:
        """float32 (height, width) unit normals, read-only (a view into the pool)."""
        start = int(self._rng.integers(0, self._pool.size - self._size + 1))
        return self._pool[start:start + self._size].reshape(self._shape)


def unit_noise(shape: tuple[int, int], pool: NoisePool | None) -> np.ndarray:
    """float32 unit normals for one frame: a pool's window (read-only), else fresh from OpenCV's
    generator (seeded with cv2.setRNGSeed by the camera)."""
    if pool is not None:
        return pool.window()
    noise = np.empty(shape, np.float32)
    cv2.randn(noise, 0.0, 1.0)
    return noise


def expose(light: np.ndarray, blur_sigma: float, read_noise: float, electrons_per_level: float,
           pool: NoisePool | None = None, bits: int = 8) -> np.ndarray:
    """uint8 frame from float light (grey levels): defocus blur, shot noise (Poisson, as a Gaussian
    of variance level / electrons_per_level), read noise, rounding and saturation. The unit noise
    is unit_noise's (pool: a real-time camera's NoisePool). bits > 8: a uint16 frame of that depth
    (grey levels then count in its steps)."""
    img = cv2.GaussianBlur(light, (0, 0), blur_sigma) if blur_sigma > 0 else light.copy()
    if read_noise > 0 or electrons_per_level > 0:
        noise = unit_noise(img.shape, pool)
        var = np.float32(read_noise ** 2)
        if electrons_per_level > 0:  # sigma = sqrt(var + max(img, 0) / e), in place: no frame-sized temporaries
            sigma = np.maximum(img, 0.0)
            sigma /= np.float32(electrons_per_level)
            sigma += var
            np.sqrt(sigma, out=sigma)
            img += np.multiply(noise, sigma, out=sigma)
        else:
            img += noise * np.sqrt(var)
    np.maximum(img, 0.0, out=img)
    if bits > 8:
        return np.minimum(np.rint(img), 2**bits - 1).astype(np.uint16)
    return cv2.convertScaleAbs(img)
