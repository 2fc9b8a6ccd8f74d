"""The /rig/quality topic: is this run worth keeping? Frame rate, drops, running RMSE of the
estimate against the expected values per parameter, and whether the marks are being tracked.

Fed by the sender thread from the logged /estimate, /expected and /features payloads, so a replay
computes the same figures as the run did. The RMSE here is a running figure for the eye (every
frame so far, and the last second); the scored metrics of `rig analyze` skip the transients.
"""
from __future__ import annotations

import math
from collections import deque

from rig.log.topics import NUMBER, T_FIELD, json_topic

WINDOW_S = 1.0  # s of rig time for the frame rate and the recent RMSE

_COUNT = {"type": "integer"}
_BY_PARAM = {"type": "object", "additionalProperties": NUMBER}
QUALITY = json_topic(
    "/rig/quality", "rig.Quality",
    {"t": T_FIELD,
     "frames": {**_COUNT, "description": "frames estimated so far"},
     "frame_rate": {**NUMBER, "description": f"frames per s of rig time over the last {WINDOW_S:g} s"},
     "camera_dropped": {**_COUNT, "description": "frames the camera lost (gaps in seq)"},
     "live_dropped": {**_COUNT, "description": "messages the live view dropped (the log has them)"},
     "images_thinned": {**_COUNT, "description": "frames not sent live (--live-fps; the log has them)"},
     "clients": {**_COUNT, "description": "live clients connected"},
     "rmse": {**_BY_PARAM, "description": "estimate - expected, every frame so far"},
     "rmse_recent": {**_BY_PARAM, "description": f"estimate - expected, the last {WINDOW_S:g} s"},
     "error": {**_BY_PARAM, "description": "estimate - expected, this frame"},
     "tracked": {**_COUNT, "description": "marks found on this frame"},
     "markers": {**_COUNT, "description": "marks tracked for"},
     "tracking": {"type": "string", "enum": ["ok", "partial", "lost", "none"]},
     "flags": {"type": "array", "items": {"type": "string"}, "description": "estimator flags, this frame"}},
    "Live quality of the run, about twice a second",
)


class Quality:
    """Running figures over the frames seen; not thread-safe (the sender thread owns it)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.frames = 0
        self.camera_dropped = 0
        self._last_seq: int | None = None
        self._sums: dict[str, float] = {}
        self._counts: dict[str, int] = {}
        self._recent: deque[tuple[float, dict[str, float]]] = deque()
        self._times: deque[float] = deque()
        self._expected: dict[int, dict] = {}
        self._error: dict[str, float | None] = {}
        self.tracked = 0
        self.markers = 0
        self.flags: list[str] = []

    def features(self, payload: dict) -> None:
        points = payload.get("points") or []
        self.markers = len(points)
        self.tracked = sum(1 for p in points if p and None not in p)

    def expected(self, payload: dict) -> None:
        """Expected values of frame seq; the runner logs them after the frame's estimate."""
        self._expected[int(payload.get("seq", 0))] = payload.get("params") or {}
        self._pair(int(payload.get("seq", 0)))

    def estimate(self, payload: dict) -> None:
        seq = int(payload.get("seq", 0))
        t = float(payload.get("t", 0.0))
        if self._last_seq is not None and seq > self._last_seq + 1:
            self.camera_dropped += seq - self._last_seq - 1
        self._last_seq = seq
        self.t = t
        self.frames += 1
        self.flags = list(payload.get("flags") or [])
        self._times.append(t)
        while self._times and self._times[0] < t - WINDOW_S:
            self._times.popleft()
        self._estimate = (seq, t, payload.get("params") or {})
        self._pair(seq)

    def _pair(self, seq: int) -> None:
        """Score frame seq once both its estimate and expected values are in."""
        estimate = getattr(self, "_estimate", None)
        if estimate is None or estimate[0] != seq or seq not in self._expected:
            return
        expected = self._expected.pop(seq)
        self._expected.clear()
        _, t, params = estimate
        errors: dict[str, float] = {}
        self._error = {}
        for name, value in params.items():
            want = expected.get(name)
            if value is None or want is None:
                self._error[name] = None
                continue
            error = float(value) - float(want)
            self._error[name] = error
            errors[name] = error * error
            self._sums[name] = self._sums.get(name, 0.0) + errors[name]
            self._counts[name] = self._counts.get(name, 0) + 1
        self._recent.append((t, errors))
        while self._recent and self._recent[0][0] < t - WINDOW_S:
            self._recent.popleft()

    def payload(self, *, live_dropped: int, images_thinned: int, clients: int) -> dict:
        recent_sums: dict[str, float] = {}
        recent_counts: dict[str, int] = {}
        for _, errors in self._recent:
            for name, value in errors.items():
                recent_sums[name] = recent_sums.get(name, 0.0) + value
                recent_counts[name] = recent_counts.get(name, 0) + 1
        span = self._times[-1] - self._times[0] if len(self._times) > 1 else 0.0
        if self.markers == 0:
            tracking = "none"
        else:
            tracking = "ok" if self.tracked == self.markers else ("lost" if self.tracked == 0 else "partial")
        return {
            "t": self.t if self.t is not None else 0.0,
            "frames": self.frames,
            "frame_rate": (len(self._times) - 1) / span if span > 0 else None,
            "camera_dropped": self.camera_dropped,
            "live_dropped": live_dropped,
            "images_thinned": images_thinned,
            "clients": clients,
            "rmse": {n: math.sqrt(s / self._counts[n]) for n, s in self._sums.items()},
            "rmse_recent": {n: math.sqrt(s / recent_counts[n]) for n, s in recent_sums.items()},
            "error": dict(self._error),
            "tracked": self.tracked,
            "markers": self.markers,
            "tracking": tracking,
            "flags": self.flags,
        }
