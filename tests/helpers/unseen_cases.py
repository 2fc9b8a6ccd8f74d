"""Scenes where a tracker can stay locked on the wrong thing, with their known motion: the failing
cases of issue 19 rebuilt from tests/helpers/known_motion.py's frames (real images under the
simulated optics) and the simulated tip, plus what must stay trustworthy beside them."""
from __future__ import annotations


import cv2
import numpy as np

from tests.helpers import known_motion as km


def static_layer(width: int, height: int, cover: float, seed: int = 0) -> np.ndarray:
    """float32 transmission of dirt on the optics: a textured, darker patch over `cover` of the
    field (a real image's texture, blurred as out of focus), 1 elsewhere."""
    src = km.sample_image("coins").astype(np.float32) / 255.0
    patch = cv2.resize(src, (width, height))
    patch = cv2.GaussianBlur(patch, (0, 0), 0.7)
    mask = np.zeros((height, width), np.float32)
    side_w, side_h = int(width * np.sqrt(cover)), int(height * np.sqrt(cover))
    mask[:side_h, width - side_w:] = 1.0
    mask = cv2.GaussianBlur(mask, (0, 0), 2.0)
    return (1.0 - mask * (0.9 - 0.8 * patch)).astype(np.float32)


def blurred_background(width: int, height: int, sigma: float = 3.0) -> np.ndarray:
    """float32 transmission of a static, out-of-focus textured background (0.6..1)."""
    src = cv2.resize(km.sample_image("brick").astype(np.float32) / 255.0, (width, height))
    src = cv2.GaussianBlur(src, (0, 0), sigma)
    src = (src - src.min()) / max(float(np.ptp(src)), 1e-6)
    return (0.6 + 0.4 * src).astype(np.float32)


def with_transmission(frames: list[np.ndarray], transmission: np.ndarray) -> list[np.ndarray]:
    return [np.clip(f.astype(np.float32) * transmission + 0.5, 0, 255).astype(np.uint8) for f in frames]


def dirt_frames(width: int = 320, cover: float = 0.2) -> tuple[list[np.ndarray], str, dict]:
    theta = {"b1": 12.0 * width / 640, "b2": -7.0 * width / 640}
    frames = km.texture_frames("camera", theta, km.Look(width=width, height=width * 3 // 4), km.times())
    return with_transmission(frames, static_layer(width, width * 3 // 4, cover)), "translation", theta


def tip_over_background() -> tuple[list[np.ndarray], str, dict]:
    frames, model, theta = km.tip_frames("x", km.times())
    return with_transmission(frames, blurred_background(320, 240)), model, theta


def dim_noisy(model: str = "rotation") -> tuple[list[np.ndarray], str, dict]:
    theta = dict(km.MOTIONS[model])
    look = km.Look(width=320, height=240, read_noise=9.0, electrons_per_level=1.0, blur=1.5)
    frames = km.texture_frames("immunohistochemistry", theta, look, km.times())
    return [np.clip(f.astype(np.float32) * 0.25, 0, 255).astype(np.uint8) for f in frames], model, theta


def good_texture(model: str = "translation", width: int = 320) -> tuple[list[np.ndarray], str, dict]:
    theta = {k: v * (width / 640 if k.startswith("b") else 1.0) for k, v in km.MOTIONS[model].items()}
    return km.texture_frames("camera", theta, km.Look(width=width, height=width * 3 // 4), km.times()), model, theta
