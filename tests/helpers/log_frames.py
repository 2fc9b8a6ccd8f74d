"""Deterministic camera-like frames for the log tests (also imported by the crash test's writer)."""
import numpy as np


def noisy_image(seed: int, width: int = 320, height: int = 240, channels: int = 1) -> np.ndarray:
    """A smooth bright field with a few dark marks and sensor noise, the same for the same seed."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    field = 200.0 - 20.0 * ((xx - width / 2) ** 2 + (yy - height / 2) ** 2) / (width * height / 4)
    for cx, cy in rng.uniform((0, 0), (width, height), size=(3, 2)):
        field -= 150.0 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / 40.0)
    shape = (height, width) if channels == 1 else (height, width, channels)
    noise = rng.normal(0.0, 2.0, size=shape)
    image = (field if channels == 1 else field[..., None]) + noise
    return np.clip(image, 0, 255).astype(np.uint8)
