"""Measure the stage -> image calibration: step the stage over a grid and fit the 2x3 affine map.

At each grid point the stage stands still, a few frames are averaged, and the centroid of the
tracked marks is recorded; least squares over the grid gives the linear part (scale, rotation,
mirroring) and the offset. The residual says how well an affine map explains the view (lens
distortion, a bad mark, a stage that did not get there all show up in it).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ground.errors import BadInput, RigError
from drivers.interfaces import Camera, Clock, LimitError, Stage
from rig.core.calibration import Calibration

FRAMES_PER_POINT = 5
SETTLE = 0.2  # s standing still before the frames are taken


@dataclass(frozen=True)
class CalibrationResult:
    calibration: Calibration
    residual_px: float  # RMS of the fit over the grid
    stage_points: np.ndarray  # (N, 2) m
    image_points: np.ndarray  # (N, 2) image-plane px (centroid of the marks)

    def summary(self) -> str:
        a = self.calibration.linear
        scale = self.calibration.scale
        rotation = math.degrees(math.atan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1]))
        mirrored = np.linalg.det(a) < 0
        return (f"scale {scale * 1e-6:.4f} px/um, rotation {rotation:+.2f} deg"
                f"{', mirrored' if mirrored else ''}, residual {self.residual_px:.3f} px RMS over "
                f"{len(self.stage_points)} points")

    def save(self, path: Path | str, hardware: dict) -> None:
        Path(path).write_text(json.dumps({
            **self.calibration.as_dict(), "residual_px": self.residual_px,
            "stage_points_m": self.stage_points.tolist(), "image_points_px": self.image_points.tolist(),
            "hardware": hardware}, indent=2, default=str))


def load_calibration(path: Path | str) -> Calibration:
    """A calibration file written by `rig calibrate` (ValueError naming the file if it is not one)."""
    try:
        return Calibration.from_dict(json.loads(Path(path).read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BadInput(f"{path}: not a rig calibration file ({exc})") from None


def grid(centre: np.ndarray, span: float, n: int) -> np.ndarray:
    """n x n stage poses [x, y, z, yaw] spanning `span` m around centre, in a serpentine order."""
    offsets = np.linspace(-span / 2, span / 2, n) if n > 1 else np.zeros(1)
    poses = []
    for i, dy in enumerate(offsets):
        for dx in (offsets if i % 2 == 0 else offsets[::-1]):
            poses.append(centre + np.array([dx, dy, 0.0, 0.0]))
    return np.array(poses)


def fit_affine(stage_xy: np.ndarray, image_xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares 2x3 map image = [A | b] @ [x, y, 1]; returns it and the RMS residual (px)."""
    design = np.hstack([stage_xy, np.ones((len(stage_xy), 1))])
    solution, *_ = np.linalg.lstsq(design, image_xy, rcond=None)
    residual = image_xy - design @ solution
    return solution.T, float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))


def measure(stage: Stage, camera: Camera, clock: Clock, extractor, poses: np.ndarray,
            markers: np.ndarray, principal_point: tuple[float, float]) -> CalibrationResult:
    """Visit every pose, average the marks' centroid, fit. The stage must be connected."""
    limits = stage.limits()
    for pose in poses:
        if any(not lo <= p <= hi for p, lo, hi in zip(pose[:3], limits.travel_min, limits.travel_max)):
            raise LimitError(f"calibration grid point {np.round(pose[:3] * 1e6, 3)} um is outside the stage travel")
    stage_xy, image_xy = [], []
    camera.open()
    try:
        for pose in poses:
            stage.move_to(pose)
            clock.sleep_until(clock.now() + SETTLE)
            camera.grab()  # may be exposed during the move: discard
            seen = []
            for _ in range(FRAMES_PER_POINT):
                frame = camera.grab()
                points = extractor.extract(frame.image)
                if np.all(np.isfinite(points)):
                    seen.append(points.mean(axis=0))
            if seen:
                stage_xy.append(pose[:2])
                image_xy.append(np.mean(seen, axis=0))
    finally:
        camera.close()
    if len(stage_xy) < 3:
        raise RigError(f"calibration: the marks were found at only {len(stage_xy)} of {len(poses)} grid points")
    stage_xy, image_xy = np.array(stage_xy), np.array(image_xy)
    matrix, residual = fit_affine(stage_xy, image_xy)
    # the centroid sits at the marks' mean offset from the stage point: move the offset back to the point
    matrix[:, 2] -= matrix[:, :2] @ markers.mean(axis=0)
    return CalibrationResult(Calibration(matrix, principal_point), residual, stage_xy, image_xy)
