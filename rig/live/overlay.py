"""The live /camera/annotations: tracked marks, the expected marks, and velocities as arrows.

Expected marks come from the commanded pose and velocity (the latest /stage/command, carried
forward to the frame's time) through the calibration, as rig.expected computes the expected
parameters; the estimated velocity at each tracked mark comes from the model and the frame's
estimate; the expected velocity is drawn from the expected mark. Arrows show ARROW_S seconds of
motion, on one scale for both, so their lengths compare. Pixels follow Foxglove's convention
((0, 0) is the top-left corner of the top-left pixel), as the logged annotations do.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.CircleAnnotation_pb2 import CircleAnnotation
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
from google.protobuf.timestamp_pb2 import Timestamp

from rig.core.calibration import CORNER_ORIGIN, Calibration
from rig.core.expected import marker_states

ARROW_S = 1.0  # s of motion an arrow shows
TRACKED = Color(r=0.1, g=0.9, b=0.2, a=1.0)
EXPECTED = Color(r=1.0, g=0.55, b=0.0, a=1.0)
ESTIMATED = Color(r=0.2, g=0.8, b=1.0, a=1.0)
_WHITE = Color(r=1.0, g=1.0, b=1.0, a=1.0)
_SHADE = Color(r=0.0, g=0.0, b=0.0, a=0.6)
_HEAD = 0.25  # arrow head length, fraction of the arrow
LEGEND = ("green: tracked  orange: expected", f"blue: estimated  arrows: {ARROW_S:g} s")
"""The legend, two short lines: one line of it ran past the right edge of a 320 px wide image."""


@dataclass(frozen=True)
class Scene:
    """What the overlay needs besides the messages: the calibration, the marks' offsets on the
    stage (M, 2) m, and the motion model (None: no estimated arrows)."""

    calibration: Calibration
    markers: np.ndarray
    model: object | None = None


def scene_for(calibration: Calibration, markers: np.ndarray, model) -> Scene:
    """The overlay's scene of a run or a log: the one place a Scene is built, so a live run, a
    re-analysis and a replay draw the same overlay. model: a name or a MotionModel."""
    from estimator.models import get_model

    return Scene(calibration, markers, get_model(model))


def _stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _points(rows) -> np.ndarray:
    """JSON points ([x, y] or [null, null]) -> (N, 2) floats with NaN for lost ones."""
    return np.array([[np.nan, np.nan] if p is None or None in p else p for p in rows], dtype=float).reshape(-1, 2)


def _arrows(starts: np.ndarray, deltas: np.ndarray) -> list[Point2]:
    """LINE_LIST segments: a shaft and two head strokes per arrow (pixel coordinates)."""
    out: list[Point2] = []
    for (x, y), (dx, dy) in zip(starts.tolist(), deltas.tolist()):
        if not all(np.isfinite([x, y, dx, dy])) or dx * dx + dy * dy < 1e-6:
            continue
        tip = (x + dx, y + dy)
        for side in (1.0, -1.0):  # head strokes: back along the shaft, turned 25 degrees each way
            c, s = 0.906, 0.423 * side
            hx, hy = -(c * dx - s * dy) * _HEAD, -(s * dx + c * dy) * _HEAD
            out += [Point2(x=tip[0], y=tip[1]), Point2(x=tip[0] + hx, y=tip[1] + hy)]
        out += [Point2(x=x, y=y), Point2(x=tip[0], y=tip[1])]
    return out


def _velocity_to_screen(velocity: np.ndarray) -> np.ndarray:
    """Image-plane px/s (y up) -> pixel displacement over ARROW_S (rows down)."""
    return np.stack([velocity[:, 0], -velocity[:, 1]], axis=1) * ARROW_S


@dataclass(frozen=True)
class Marks:
    """What the overlay draws on one frame, in pixel (col, row) with pixel centres at integers
    (OpenCV's convention; add CORNER_ORIGIN for Foxglove's): the tracked marks found (N, 2), the
    expected marks (M, 2) and their arrows, the estimated arrows from the tracked marks (deltas:
    pixel displacement over ARROW_S, rows down)."""

    tracked: np.ndarray
    expected: np.ndarray
    expected_arrows: np.ndarray
    estimated_arrows: np.ndarray


_NONE = np.zeros((0, 2))


def marks(scene: Scene, t: float, features: dict, estimate: dict | None, command: dict | None) -> Marks:
    """The overlay's marks for the frame at rig time t: the one computation the live view and a
    video export (rig.api.video_export) draw from."""
    cal = scene.calibration
    tracked = _points(features.get("points") or [])
    found = np.isfinite(tracked).all(axis=1)
    tracked_px = cal.to_pixels(tracked[found]).reshape(-1, 2)
    expected_px, expected_arrows, estimated_arrows = _NONE, _NONE, _NONE
    if command is not None and len(scene.markers):
        pose = np.asarray(command["position"], dtype=float)
        velocity = np.asarray(command["velocity"], dtype=float)
        pose = pose + velocity * (t - float(command["t"]))  # the 100 Hz command carried to the frame
        where, moving = marker_states(pose, velocity, scene.markers, cal)
        expected_px = cal.to_pixels(where).reshape(-1, 2)
        expected_arrows = _velocity_to_screen(moving)
    params = (estimate or {}).get("params") or {}
    if scene.model is not None and found.any() and params and None not in params.values():
        theta = np.array([float(params[name]) for name in scene.model.params])
        estimated_arrows = _velocity_to_screen(scene.model.velocities(tracked[found], theta))
    return Marks(tracked_px, expected_px, expected_arrows, estimated_arrows)


def build(scene: Scene, log_ns: int, t: float, features: dict, estimate: dict | None,
          command: dict | None) -> bytes:
    """Serialized foxglove.ImageAnnotations for the frame logged at log_ns (rig time t)."""
    stamp = _stamp(log_ns)
    drawn = marks(scene, t, features, estimate, command)
    tracked_px, expected_px = drawn.tracked + CORNER_ORIGIN, drawn.expected + CORNER_ORIGIN
    circles: list[CircleAnnotation] = []
    lines: list[PointsAnnotation] = []
    for x, y in tracked_px.tolist():
        circles.append(CircleAnnotation(timestamp=stamp, position=Point2(x=x, y=y), diameter=12.0, thickness=2.0,
                                        outline_color=TRACKED))
    for x, y in expected_px.tolist():
        circles.append(CircleAnnotation(timestamp=stamp, position=Point2(x=x, y=y), diameter=20.0,
                                        thickness=1.5, outline_color=EXPECTED))
    for starts, deltas, color in ((expected_px, drawn.expected_arrows, EXPECTED),
                                  (tracked_px, drawn.estimated_arrows, ESTIMATED)):
        segments = _arrows(starts, deltas)
        if segments:
            lines.append(PointsAnnotation(timestamp=stamp, type=PointsAnnotation.LINE_LIST, points=segments,
                                          outline_color=color, thickness=2.0))
    legend = [TextAnnotation(timestamp=stamp, position=Point2(x=4.0, y=14.0 * (1 + row)), font_size=11.0,
                             text_color=_WHITE, background_color=_SHADE, text=text)
              for row, text in enumerate(LEGEND)]
    return ImageAnnotations(circles=circles, points=lines, texts=legend).SerializeToString()
