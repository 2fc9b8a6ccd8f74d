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


def expose(light: np.ndarray, blur_sigma: float, read_noise: float, electrons_per_level: float) -> np.ndarray:
    """uint8 frame from float light (grey levels): defocus blur, shot noise (Poisson, as a Gaussian
    of variance level / electrons_per_level), read noise, rounding and saturation. Uses OpenCV's
    generator (seeded with cv2.setRNGSeed by the camera)."""
    img = cv2.GaussianBlur(light, (0, 0), blur_sigma) if blur_sigma > 0 else light.copy()
    if read_noise > 0 or electrons_per_level > 0:
        noise = np.empty_like(img)
        cv2.randn(noise, 0.0, 1.0)
        var = np.float32(read_noise ** 2)
        if electrons_per_level > 0:  # sigma = sqrt(var + max(img, 0) / e), in place: no frame-sized temporaries
            sigma = np.maximum(img, 0.0)
            sigma /= np.float32(electrons_per_level)
            sigma += var
            noise *= np.sqrt(sigma, out=sigma)
        else:
            noise *= np.sqrt(var)
        img += noise
    np.maximum(img, 0.0, out=img)
    return cv2.convertScaleAbs(img)
