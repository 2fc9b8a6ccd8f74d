"""Check before anything moves that every mark stays inside the image for the whole trajectory.

A mark that leaves the frame is lost to the tracker and, near the border, biased; like a limit
violation that is a fault of the protocol (or of the calibration it is run with), found at once
rather than after minutes of a run whose verdict would only say "no lock".
"""
from __future__ import annotations

import numpy as np

from rig.core.calibration import Calibration
from rig.run.profiles import Profile
from rig.run.protocol import ProtocolError

MARGIN_PX = 2.0  # beyond the marks' radius: a mark this close to the border counts as leaving


class FieldOfViewError(ProtocolError):
    """A mark leaves the image during the trajectory; names which, when and where."""


def check_field_of_view(profile: Profile, start: np.ndarray, markers: np.ndarray, calibration: Calibration,
                        width: int, height: int, radius_px: float, *, where: str = "protocol") -> None:
    """Raise FieldOfViewError if any mark, at any sampled point of the profile (every extreme
    included), comes within radius_px + MARGIN_PX of the image border (or beyond it)."""
    profile = profile.as_profile()
    t = profile.sample_times()
    poses = np.asarray(start, dtype=float) + profile.displacement(t)
    c, s = np.cos(poses[:, 3]), np.sin(poses[:, 3])
    margin = float(radius_px) + MARGIN_PX
    lo = np.array([margin, margin])
    hi = np.array([width - 1 - margin, height - 1 - margin])
    for m, (mx, my) in enumerate(np.asarray(markers, dtype=float).reshape(-1, 2)):
        world = poses[:, :2] + np.stack([c * mx - s * my, s * mx + c * my], axis=1)
        pixels = calibration.to_pixels(calibration.to_image(world))
        outside = np.nonzero(np.any((pixels < lo) | (pixels > hi), axis=1))[0]
        if outside.size:
            k = outside[0]
            col, row = pixels[k]
            raise FieldOfViewError(
                f"{where}: mark {m} leaves the image at t={t[k]:.3f} s (pixel {col:.1f}, {row:.1f}; the "
                f"{width}x{height} image keeps marks within {margin:g} px of its border): move the start or "
                f"the view (capture.look_at), or shorten the motion")
