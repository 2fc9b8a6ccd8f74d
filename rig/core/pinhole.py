"""A pinhole camera that reproduces rig's affine calibration exactly on the sample plane.

rig's calibration (rig.core.calibration) is an affine map from stage (x, y) to pixels: the view of
a telecentric-like microscope, in which height changes nothing. Viewers such as Foxglove know only
pinhole cameras (an intrinsic matrix K and the camera's pose). The one plane rig knows is the
sample plane, stage z = 0; a pinhole camera at a nominal working distance Z, looking straight at
that plane, maps it by an affine map too, and K and the pose are chosen so that map is rig's:

    pixel (u, v) = (1/Z) K2 (R2 (x, y) + t2) + (cx, cy)   for stage points (x, y, 0),

where K2 = [[fx, skew], [0, fy]] and R2 is the camera's in-plane rotation (an RQ decomposition of
the linear part). Off the plane the pinhole's perspective (scale Z / depth) is an artefact: the
real view is orthographic. Z itself is a convention (Capture.working_distance): it sets where the
camera is drawn in 3D and scales fx, fy and skew with it, never the image of the plane.

Conventions, checked numerically against plain pinhole math in tests/log/test_log_camera.py:
- pixels are the viewer's: x right, y down, (0, 0) the top-left corner of the top-left pixel, so
  a pixel centre (OpenCV's integer col, row) is at (col + CORNER_ORIGIN, row + CORNER_ORIGIN);
  rig's image plane has y up, so the map from stage to these pixels is diag(1, -1) A.
- the camera frame is the viewer's: x right and y down in the image, z along the optical axis.
  When the stage-to-pixel map keeps handedness (det > 0) the camera's z is the stage's z (the
  camera sits at stage z = -Z); when it flips it (rig's usual case: stage y up on screen, image
  rows down) the camera is turned by pi about its x axis as well, which flips y and z: it sits at
  stage z = +Z looking down -z. (A mirrored view is then the one from below, as an inverted
  microscope sees the sample.)
- K's skew is zero unless the calibration has shear; Foxglove's camera model reads fx, fy, cx, cy
  only, so there a sheared calibration is off by skew * (v - cy) / fy px.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ground.errors import BadInput
from rig.core.calibration import CORNER_ORIGIN, Calibration

WORKING_DISTANCE = 0.02
"""m from the pinhole to the sample plane when the protocol does not say (Capture.working_distance):
an ordinary microscope objective's working distance."""


@dataclass(frozen=True)
class PinholeView:
    """K (3x3, viewer pixels), and the stage -> camera map X_cam = rotation @ X_stage + translation."""

    K: np.ndarray
    rotation: np.ndarray  # (3, 3) proper rotation, stage frame -> camera frame
    translation: np.ndarray  # (3,) m
    distance: float  # m, the working distance Z: depth of the sample plane in the camera frame

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The camera's pose in the stage frame (rotation, position): X_stage = rot @ X_cam + pos,
        which is what a parent -> child frame transform (stage -> camera) carries."""
        rot = self.rotation.T
        return rot, -rot @ self.translation


def pinhole_view(calibration: Calibration, distance: float = WORKING_DISTANCE) -> PinholeView:
    """The pinhole camera at `distance` m that images the sample plane exactly as `calibration` does."""
    if not (math.isfinite(distance) and distance > 0):
        raise BadInput(f"working distance must be a positive number of m, got {distance}")
    flip = np.diag([1.0, -1.0])  # image plane (y up) -> pixel rows (y down)
    m = flip @ calibration.linear  # stage (x, y) m -> viewer pixels, the linear part
    if not abs(np.linalg.det(m)) > 0:
        raise BadInput("calibration is singular: its linear part has no inverse")
    # RQ of the 2x2 map: m = U @ Q, U upper triangular with positive diagonal, Q orthogonal
    fy_z = float(np.hypot(*m[1]))
    q2 = m[1] / fy_z
    skew_z = float(m[0] @ q2)
    rest = m[0] - skew_z * q2
    fx_z = float(np.hypot(*rest))
    q = np.vstack([rest / fx_z, q2])
    upper = np.array([[fx_z, skew_z], [0.0, fy_z]])
    cx, cy = (p + CORNER_ORIGIN for p in calibration.principal_point)
    K = np.array([[distance * fx_z, distance * skew_z, cx], [0.0, distance * fy_z, cy], [0.0, 0.0, 1.0]])
    rotation = np.zeros((3, 3))
    rotation[:2, :2] = q
    rotation[2, 2] = 1.0 if np.linalg.det(q) > 0 else -1.0  # a reflection in-plane: pi about camera x
    # K's principal point is the calibration's, so the offset goes into the camera's position: the
    # optical axis meets the plane at the stage point imaged there (the same at any distance)
    t2 = np.linalg.solve(upper, flip @ calibration.matrix[:, 2])
    translation = np.array([t2[0], t2[1], distance])
    return PinholeView(K, rotation, translation, float(distance))


def quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a proper rotation matrix, w >= 0 (the larger-pivot method, stable near pi)."""
    r = np.asarray(rotation, dtype=float)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (r[j, i] + r[i, j]) / s
        v[k] = (r[k, i] + r[i, k]) / s
        q = (v[0], v[1], v[2], (r[k, j] - r[j, k]) / s)
    x, y, z, w = q
    sign = -1.0 if w < 0 else 1.0
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    return (sign * x / norm, sign * y / norm, sign * z / norm, sign * w / norm)


def logged_view(metadata: dict) -> PinholeView | None:
    """The pinhole view of a rig log from its metadata records (`calibration`, and `capture`'s
    working_distance_m where the log has one, else WORKING_DISTANCE); None without a usable calibration."""
    try:
        calibration = Calibration.from_dict(metadata["calibration"])
        distance = float(metadata.get("capture", {}).get("working_distance_m", WORKING_DISTANCE))
        return pinhole_view(calibration, distance)
    except (KeyError, TypeError, ValueError, IndexError, np.linalg.LinAlgError):
        return None
