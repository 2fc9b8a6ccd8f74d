"""What a protocol may ask for beyond its field types: finite numbers within caps, so every piece of
derived work (images, marks, waits) is bounded before anything is allocated or moves."""
from __future__ import annotations

import math
from typing import Any, Callable

MAX_MARKERS = 64  # marks a capture may track (each costs work every frame, online and offline)
MAX_NAME = 200  # characters of a protocol name
MAX_WAIT = 3600.0  # s of settle or transient
MAX_SCALE = 1e10  # px per m (0.1 nm a pixel)
MAX_DISTANCE = 100.0  # m from the camera to the sample plane


def _finite(*values: Any) -> bool:
    try:
        return all(math.isfinite(float(v)) for v in values)
    except (TypeError, ValueError):
        return False


def check_bounds(protocol: Any, bad: Callable[[str, object, str], Exception]) -> None:
    """Raise bad(field, value, why) for the first field out of its bounds."""
    if not isinstance(protocol.name, str) or not 0 < len(protocol.name) <= MAX_NAME:
        raise bad("name", protocol.name, f"must be text of 1..{MAX_NAME} characters")
    cap = protocol.capture
    markers = cap.markers
    try:
        count = len(markers)
        shaped = all(len(m) == 2 and _finite(*m) and abs(float(m[0])) < 1 and abs(float(m[1])) < 1 for m in markers)
    except TypeError:
        count, shaped = 0, False
    if not shaped or not 1 <= count <= MAX_MARKERS:
        raise bad("capture.markers", f"{count} offsets" if count > MAX_MARKERS else markers,
                  f"must be 1..{MAX_MARKERS} finite (x, y) offsets in m, each under 1 m")
    if not (_finite(cap.scale) and 0 < cap.scale <= MAX_SCALE):
        raise bad("capture.scale", cap.scale, f"must be positive px per m, at most {MAX_SCALE:g}")
    try:
        look_at_ok = len(cap.look_at) == 2 and _finite(*cap.look_at)
    except TypeError:
        look_at_ok = False
    if not look_at_ok:
        raise bad("capture.look_at", cap.look_at, "must be two finite numbers (x, y) in m")
    if not _finite(cap.rotation):
        raise bad("capture.rotation", cap.rotation, "must be a finite angle in rad")
    if not (_finite(cap.working_distance) and 0 < cap.working_distance <= MAX_DISTANCE):
        raise bad("capture.working_distance", cap.working_distance, f"must be in (0, {MAX_DISTANCE:g}] m")
    if not (_finite(cap.marker_radius_px) and 0 < cap.marker_radius_px <= 1000):
        raise bad("capture.marker_radius_px", cap.marker_radius_px, "must be in (0, 1000] px")
    if not isinstance(cap.features, dict):
        raise bad("capture.features", cap.features, "must be a dict of feature settings")
    for key in ("settle", "transient"):
        value = getattr(protocol, key)
        if not (_finite(value) and 0 <= value <= MAX_WAIT):
            raise bad(key, value, f"must be in 0..{MAX_WAIT:g} s")
