"""What the simulated camera sees, by name: `marks` (the camera's own dark discs), `tip` (the
thesis's micrometer tip under a microscope) and `texture` (a real photograph as the sample).

A scene renders one frame for a stage pose [x, y, z, yaw] (m, rad) at time t (s since the camera
opened). Stage-fixed things move with the pose through the camera's stage->image calibration;
illumination and dust stay put. Grey levels, read noise, vignetting and blur come from the
camera's settings (`background`, `noise_sigma`, `vignetting`, `blur_sigma`), so the camera's
`noise` option means the same in every scene.

- tip: an opaque tapered tip with a rounded apex (radius TIP_APEX_RADIUS px, half-angle
  TIP_HALF_ANGLE) whose apex is the first mark's point on the plate and whose shank runs off the
  image, on a gradient, uneven bright field with static dust, defocused, with shot and read noise.
- texture: drivers/sim/data/gravel.png (public domain, see its LICENSE.md) fixed to the plate,
  centred on the first mark's point, TEXTURE_ZOOM camera px per sample px, warped exactly by the
  pose (drivers.sim.warp), under the same illumination, dust and noise.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from ground.errors import BadInput, RigError
from drivers.sim.optics import NoisePool, dust, expose, illumination
from drivers.sim.warp import warp_affine_exact

SCENES = ("marks", "tip", "texture")
SAMPLE = Path(__file__).resolve().parent / "data" / "gravel.png"

TIP_APEX_RADIUS = 2.5  # px
TIP_HALF_ANGLE = 0.18  # rad, of the taper
TIP_SHANK = 0.16  # shank half-width as a fraction of the image height
TIP_TRANSMISSION = 0.12  # the tip's core lets this much light through (its rim a little more)
TIP_BODY_ANGLE = math.pi + 0.3  # rad: direction from the apex into the shank, on the plate (y up)
NEAR_TIP = 2.0  # px around the outline within which the tip is worked out (its anti-aliased edge reaches 0.5 px)
GRADIENT = 0.25  # relative peak-to-peak illumination gradient across the field
UNEVENNESS = 0.05  # relative amplitude of broad illumination bumps
DUST_SPECKS = 14
ELECTRONS_PER_LEVEL = 20.0  # shot noise: a grey level of 200 carries 4000 electrons
DRIFT = 0.03  # relative amplitude of the slow illumination drift
DRIFT_PERIOD = 17.0  # s
TEXTURE_ZOOM = 1.25  # camera px per sample px


class Scene(Protocol):
    def render(self, pose: np.ndarray, t: float) -> np.ndarray:
        """uint8 (height, width) frame for the stage pose at time t."""
        ...

    def truth_pixels(self, pose: np.ndarray) -> np.ndarray:
        """Pixel (col, row) of the scene's reference point(s) for the pose (tip: the apex)."""
        ...


def plate_to_pixels(pose: np.ndarray, stage_to_image: np.ndarray, principal_point: tuple[float, float]) -> np.ndarray:
    """(2, 3) affine map from plate coordinates (m, the stage's frame, y up) to pixel (col, row)."""
    c, s = math.cos(pose[3]), math.sin(pose[3])
    m = np.asarray(stage_to_image, dtype=float)
    lin = np.diag([1.0, -1.0]) @ m[:, :2] @ np.array([[c, -s], [s, c]])
    off = np.diag([1.0, -1.0]) @ (m[:, :2] @ np.asarray(pose[:2], dtype=float) + m[:, 2]) + principal_point
    return np.hstack([lin, off[:, None]])


def _apply(a: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return np.asarray(pts, dtype=float).reshape(-1, 2) @ a[:, :2].T + a[:, 2]


class _Lit:
    """Static illumination, dust and drift shared by the realistic scenes."""

    def __init__(self, settings, seed: int, noise: NoisePool | None = None):
        """noise: a real-time camera's NoisePool (None: fresh noise every frame, seeded)."""
        s = settings
        self.noise = noise
        rng = np.random.default_rng(seed + 104729)
        self.width, self.height = s.width, s.height
        self.field = illumination(s.width, s.height, s.background, s.vignetting, GRADIENT, UNEVENNESS, rng)
        self.field *= dust(s.width, s.height, DUST_SPECKS, rng)
        self.drift_phase = rng.uniform(0, 2 * math.pi)
        self.settings = s

    def gain(self, t: float) -> float:
        return 1.0 + DRIFT * math.sin(2 * math.pi * t / DRIFT_PERIOD + self.drift_phase)

    def expose(self, transmission: np.ndarray, t: float) -> np.ndarray:
        s = self.settings
        return expose(self.field * (self.gain(t) * transmission), s.blur_sigma, s.noise_sigma, ELECTRONS_PER_LEVEL,
                      self.noise)


class TipScene(_Lit):
    def __init__(self, settings, stage_to_image, principal_point, markers, seed: int = 0,
                 noise: NoisePool | None = None):
        super().__init__(settings, seed, noise)
        self._m, self._pp = np.asarray(stage_to_image, dtype=float), principal_point
        self._apex = np.asarray(markers, dtype=float).reshape(-1, 2)[0]
        self._rows = np.arange(settings.height, dtype=float)

    def truth_pixels(self, pose: np.ndarray) -> np.ndarray:
        return _apply(plate_to_pixels(pose, self._m, self._pp), self._apex)

    def _outline(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The centre of the rounded end (col, row) and the unit (col, row) from the apex into the shank."""
        a = plate_to_pixels(pose, self._m, self._pp)
        apex = _apply(a, self._apex)[0]
        body = a[:, :2] @ np.array([math.cos(TIP_BODY_ANGLE), math.sin(TIP_BODY_ANGLE)])
        d = body / np.hypot(*body)
        return apex + TIP_APEX_RADIUS * d, d

    def transmission(self, pose: np.ndarray) -> np.ndarray:
        """Light let through at each pixel: 1 off the tip, anti-aliased at its outline. Worked out
        only on the pixels near the tip (tip_transmission is exactly 1 everywhere else), so a
        frame costs what the tip covers, not the whole image."""
        centre, d = self._outline(pose)
        index = self._near_tip(centre, d)
        out = np.ones(self.height * self.width, np.float32)
        if index.size:
            dx = (index % self.width).astype(np.float32) - np.float32(centre[0])
            dy = (index // self.width).astype(np.float32) - np.float32(centre[1])
            out[index] = tip_transmission(dx, dy, d, self.height)
        return out.reshape(self.height, self.width)

    def _near_tip(self, centre: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Flat indices of the pixels in a convex superset of the tip (NEAR_TIP px around it): per
        row, the columns a few half-planes in (dx, dy) from the centre allow, p * dx <= q(dy)."""
        r, tan_a = TIP_APEX_RADIUS + NEAR_TIP, math.tan(TIP_HALF_ANGLE)
        shank = TIP_SHANK * self.height + NEAR_TIP
        d0, d1 = float(d[0]), float(d[1])
        dy = self._rows - centre[1]
        lo = np.full(dy.shape, -np.inf)
        hi = np.full(dy.shape, np.inf)
        empty = np.zeros(dy.shape, bool)
        for p, q in ((-d0, r + d1 * dy),  # behind the rounded end: along >= -r
                     (-d1, shank - d0 * dy), (d1, shank + d0 * dy),  # |across| <= the shank
                     # |across| <= the taper from r behind the apex, (r0 + NEAR_TIP) + tan_a (along + r)
                     (-d1 - tan_a * d0, r + tan_a * r - (d0 - tan_a * d1) * dy),
                     (d1 - tan_a * d0, r + tan_a * r + (d0 + tan_a * d1) * dy)):
            if p > 1e-12:
                hi = np.minimum(hi, q / p)
            elif p < -1e-12:
                lo = np.maximum(lo, q / p)
            else:
                empty |= q < 0
        w = self.width
        first = np.ceil(np.clip(centre[0] + lo, -1.0, w)).astype(np.int64).clip(0, w)
        last = np.floor(np.clip(centre[0] + hi, -1.0, w)).astype(np.int64).clip(-1, w - 1)
        counts = np.where(empty, 0, np.maximum(last - first + 1, 0))
        starts = np.arange(self.height) * w + first
        return np.arange(counts.sum()) + np.repeat(starts - np.cumsum(counts) + counts, counts)

    def render(self, pose: np.ndarray, t: float) -> np.ndarray:
        return self.expose(self.transmission(pose), t)


def tip_transmission(dx: np.ndarray, dy: np.ndarray, d: np.ndarray, height: int) -> np.ndarray:
    """float32 transmission of the tip at pixel offsets (dx, dy) from the centre of its rounded
    end, d the unit (col, row) into the shank: 1 off the tip, anti-aliased at its outline."""
    r0, tan_a, cos_a = TIP_APEX_RADIUS, math.tan(TIP_HALF_ANGLE), math.cos(TIP_HALF_ANGLE)
    along = dx * np.float32(d[0]) + dy * np.float32(d[1])
    across = np.abs(dx * np.float32(-d[1]) + dy * np.float32(d[0]))
    half = np.minimum(np.float32(r0) + np.maximum(along, 0) * np.float32(tan_a), np.float32(TIP_SHANK * height))
    flank = (across - half) * np.float32(cos_a)
    cap = np.sqrt(dx * dx + dy * dy) - np.float32(r0)
    dist = np.where(along >= 0, flank, np.maximum(cap, flank))
    cover = np.clip(0.5 - dist, 0.0, 1.0)
    rim = np.clip(across / np.maximum(half, 1e-3), 0.0, 1.0) ** 4  # a little more light at the edges
    inside = np.float32(TIP_TRANSMISSION) + np.float32(0.1) * rim
    return 1.0 - cover * (1.0 - inside)


class TextureScene(_Lit):
    def __init__(self, settings, stage_to_image, principal_point, markers, seed: int = 0,
                 sample: np.ndarray | None = None, noise: NoisePool | None = None):
        super().__init__(settings, seed, noise)
        self._m, self._pp = np.asarray(stage_to_image, dtype=float), principal_point
        self._centre = np.asarray(markers, dtype=float).reshape(-1, 2)[0]
        if sample is None:
            sample = cv2.imread(str(SAMPLE), cv2.IMREAD_GRAYSCALE)
            if sample is None:
                raise RigError(f"texture scene: cannot read its sample {SAMPLE}")
        self._sample = (0.12 + 0.88 * np.asarray(sample, dtype=np.float32) / 255.0).astype(np.float32)

    def sample_to_pixels(self, pose: np.ndarray) -> np.ndarray:
        """(2, 3) map from sample pixel (col, row) to camera pixel (col, row) for the pose."""
        a = plate_to_pixels(pose, self._m, self._pp)
        scale = math.sqrt(abs(np.linalg.det(a[:, :2])))  # camera px per m
        pitch = TEXTURE_ZOOM / scale  # m per sample px
        sh, sw = self._sample.shape
        s = np.array([[pitch, 0.0, self._centre[0] - pitch * (sw - 1) / 2],
                      [0.0, -pitch, self._centre[1] + pitch * (sh - 1) / 2]])  # sample px -> plate m, y up
        return np.hstack([a[:, :2] @ s[:, :2], (a[:, :2] @ s[:, 2] + a[:, 2])[:, None]])

    def truth_pixels(self, pose: np.ndarray) -> np.ndarray:
        return _apply(plate_to_pixels(pose, self._m, self._pp), self._centre)

    def render(self, pose: np.ndarray, t: float) -> np.ndarray:
        light = warp_affine_exact(self._sample, self.sample_to_pixels(pose), (self.width, self.height))
        return self.expose(light, t)


def make_scene(name: str, settings, stage_to_image, principal_point, markers, seed: int = 0,
               noise: NoisePool | None = None) -> Scene | None:
    """The scene called `name`; None for "marks", which the camera renders itself. noise: a
    real-time camera's NoisePool (None: fresh noise every frame, seeded)."""
    if name == "marks":
        return None
    if name == "tip":
        return TipScene(settings, stage_to_image, principal_point, markers, seed, noise=noise)
    if name == "texture":
        return TextureScene(settings, stage_to_image, principal_point, markers, seed, noise=noise)
    raise BadInput(f"unknown scene '{name}' (known: {', '.join(SCENES)})")
