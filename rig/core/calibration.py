"""Stage (x, y) in m -> image-plane px, as a 2x3 affine map, plus the principal point in pixels.

Image plane (docs/architecture.md): origin at the principal point, x right, y UP (rows flipped), so
omega > 0 is counter-clockwise on screen. Pixel (col, row) = (cx + x, cy - y).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

CORNER_ORIGIN = 0.5
"""Pixel (col, row) here has pixel centres at integers (OpenCV); viewers (Foxglove's annotations,
its camera model) put (0, 0) at the top-left corner of the top-left pixel: add this to go there."""


@dataclass(frozen=True)
class Calibration:
    matrix: np.ndarray  # (2, 3): [A | offset], px per m and px
    principal_point: tuple[float, float]  # pixel column, row of the image-plane origin

    @classmethod
    def from_view(cls, scale: float, look_at: Sequence[float], *, rotation: float = 0.0,
                  mirror: bool = False, principal_point: tuple[float, float]) -> "Calibration":
        """A camera looking straight down: `scale` px/m, stage point `look_at` at the principal point."""
        c, s = math.cos(rotation), math.sin(rotation)
        a = scale * np.array([[c, -s], [s, c]])
        if mirror:
            a = a @ np.diag([1.0, -1.0])
        look = np.asarray(look_at, dtype=float)[:2]
        return cls(np.hstack([a, (-a @ look)[:, None]]), (float(principal_point[0]), float(principal_point[1])))

    @property
    def linear(self) -> np.ndarray:
        return self.matrix[:, :2]

    def to_image(self, xy: np.ndarray) -> np.ndarray:
        """Stage positions (..., 2) m -> image-plane px (..., 2)."""
        return np.asarray(xy)[..., :2] @ self.linear.T + self.matrix[:, 2]

    def velocity_to_image(self, v: np.ndarray) -> np.ndarray:
        """Stage velocities (..., 2) m/s -> image-plane px/s."""
        return np.asarray(v)[..., :2] @ self.linear.T

    def to_pixels(self, image_plane: np.ndarray) -> np.ndarray:
        """Image-plane px (..., 2) -> pixel (col, row)."""
        p = np.asarray(image_plane, dtype=float)
        cx, cy = self.principal_point
        return np.stack([cx + p[..., 0], cy - p[..., 1]], axis=-1)

    @property
    def scale(self) -> float:
        """Mean px per m (geometric mean of the singular values)."""
        return float(math.sqrt(abs(np.linalg.det(self.linear))))

    def as_dict(self) -> dict:
        return {"matrix": self.matrix.tolist(), "principal_point": list(self.principal_point),
                "units": "image-plane px per m (x right, y up); principal point in pixels (col, row)"}

    @classmethod
    def from_dict(cls, d: dict) -> "Calibration":
        return cls(np.asarray(d["matrix"], dtype=float), tuple(d["principal_point"]))
