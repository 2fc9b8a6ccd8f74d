"""What the microscope and camera do to the light: static illumination, dust and dirt, flicker,
gain steps, focus drift, motion blur, low light, 12-bit data; and the frames of a case.

Static things (the illumination field, dust and dirt on the optics) stay in image coordinates
while the sample moves. drivers.sim.optics makes the field, the specks and the exposure (blur,
shot and read noise, quantisation); this module adds what varies with time and the large dirt.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from drivers.sim import optics
from simulators.foreign.motions import Motion, warps
from simulators.foreign.scenes import Layer


@dataclass(frozen=True)
class Conditions:
    """The optics of one case. level: full-scale fraction the brightest light reaches."""

    level: float = 0.84
    vignetting: float = 0.15
    gradient: float = 0.2
    dust: int = 12  # small static specks (drivers.sim.optics.dust)
    dirt: float = 0.0  # fraction of the field under large static smudges
    flicker: float = 0.0  # relative std of a per-frame gain (lamp flicker)
    gain_steps: tuple[tuple[float, float], ...] = ()  # (t, factor): exposure or gain changes
    blur: float = 1.0  # px, defocus at t = 0
    blur_end: float | None = None  # px at the end (focus drift), None: constant
    motion_blur: int = 1  # sub-frame samples over the exposure (1: none)
    exposure: float = 1.0  # of a frame period, with motion_blur
    read_noise: float = 2.0  # grey levels (8-bit)
    electrons_per_level: float = 20.0  # shot noise (8-bit levels)
    bits: int = 8
    seed: int = 0
    lens_cap: tuple[float, float] | None = None  # s: the view goes dark in [t0, t1)


def dirt(width: int, height: int, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """float32 transmission of large out-of-focus smudges on the optics covering ~fraction of the
    field: a smooth random field thresholded at its (1 - fraction) quantile, soft-edged, 30-65 %
    dark with a blotchy inside."""
    blob = cv2.GaussianBlur(rng.standard_normal((height, width)).astype(np.float32), (0, 0), 0.06 * max(width, height))
    cover = np.clip((blob - np.quantile(blob, 1.0 - fraction)) / (0.3 * blob.std()), 0.0, 1.0)
    grain = cv2.GaussianBlur(rng.standard_normal((height, width)).astype(np.float32), (0, 0), 5.0)
    depth = np.clip(0.45 + 0.1 * grain / max(float(grain.std()), 1e-9), 0.3, 0.65)
    return (1.0 - cover * depth).astype(np.float32)


class Optics:
    """The static part of the optics for one frame size, and the exposure of a frame."""

    def __init__(self, c: Conditions, size: tuple[int, int], duration: float):
        w, h = size
        rng = np.random.default_rng(c.seed + 7919)
        self.c, self.size, self.duration = c, size, duration
        self.full = 2**c.bits - 1
        self.field = optics.illumination(w, h, c.level * self.full / 0.95, c.vignetting, c.gradient, 0.04, rng)
        self.field *= optics.dust(w, h, c.dust, rng)
        if c.dirt > 0:
            self.field *= dirt(w, h, c.dirt, rng)
        self.flicker = np.random.default_rng(c.seed + 31)

    def gain(self, t: float) -> float:
        g = 1.0 + (self.c.flicker * float(self.flicker.standard_normal()) if self.c.flicker else 0.0)
        for at, factor in self.c.gain_steps:
            if t >= at:
                g *= factor
        return g

    def blur(self, t: float) -> float:
        if self.c.blur_end is None:
            return self.c.blur
        return self.c.blur + (self.c.blur_end - self.c.blur) * min(t / max(self.duration, 1e-9), 1.0)

    def expose(self, light: np.ndarray, t: float) -> np.ndarray:
        c = self.c
        if c.lens_cap and c.lens_cap[0] <= t < c.lens_cap[1]:
            light = np.full_like(light, 0.01)
        per_level = c.electrons_per_level * 255.0 / self.full  # the same photons in finer steps
        return optics.expose(self.field * (self.gain(t) * light), self.blur(t), c.read_noise * self.full / 255.0,
                             per_level, bits=c.bits)


def pixel_warp(plane: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(2, 3) pixel warp of a 3x3 image-plane warp (plane: y up, origin at the frame's centre)."""
    w, h = size
    f = np.array([[1.0, 0.0, -(w - 1) / 2], [0.0, -1.0, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return (np.linalg.inv(f) @ plane @ f)[:2]


def render(layer: Layer, motion: Motion, conditions: Conditions, size: tuple[int, int], t: np.ndarray):
    """Yield the frames (uint8, or uint16 for bits > 8) of layer moving by motion at times t, the
    motion blur averaged over sub-frame samples centred on each frame's time."""
    n = max(conditions.motion_blur, 1)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    offsets = (np.arange(n) / max(n - 1, 1) - 0.5) * conditions.exposure * dt if n > 1 else np.zeros(1)
    sub = np.maximum(t[:, None] + offsets[None, :], 0.0).reshape(-1)
    plane = warps(motion, np.maximum.accumulate(sub))
    optics_ = Optics(conditions, size, float(t[-1]) if len(t) else 0.0)
    cv2.setRNGSeed(conditions.seed + 1)
    for i, ti in enumerate(t):
        light = sum(layer.light(pixel_warp(plane[i * n + j], size), size) for j in range(n)) / n
        yield optics_.expose(np.asarray(light, np.float32), float(ti))
