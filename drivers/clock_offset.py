"""Host-minus-device clock offset from timestamped messages, for any device with its own clock.

Each message's host-clock arrival time minus its device timestamp is an upper bound of the clock
offset (the message cannot arrive before it was stamped). The estimate follows the minimum over a
window of device time (the least-delayed message): down at once (a message that fast is proof), up
by at most `slew` s per s of device time. A plain window minimum steps up by the delay of a busy
spell when the fast message before it ages out (a few ms on a loaded host); the clocks themselves
drift far slower (quartz: tens of ppm). The UR driver maps RTDE packets with it, the pylon camera
its frames.
"""
from __future__ import annotations

from collections import deque

OFFSET_SLEW = 200e-6  # s/s: fastest rise of the offset estimate (clock drift is tens of ppm)


class OffsetTracker:
    """Host-minus-device clock offset: the minimum of (arrival - timestamp) over a window, which
    the estimate follows down at once and up at no more than `slew` s/s."""

    def __init__(self, window: float, slew: float = OFFSET_SLEW) -> None:
        self.window = window
        self.slew = slew
        self._candidates: deque[tuple[float, float]] = deque()  # (device_t, offset), offsets increasing
        self._estimate: float | None = None
        self._last_t = 0.0
        self.samples = 0

    def add(self, device_t: float, host_t: float) -> None:
        offset = host_t - device_t
        self.samples += 1
        while self._candidates and self._candidates[-1][1] >= offset:
            self._candidates.pop()
        self._candidates.append((device_t, offset))
        while self._candidates[0][0] < device_t - self.window:
            self._candidates.popleft()
        minimum = self._candidates[0][1]
        if self._estimate is None or minimum <= self._estimate:
            self._estimate = minimum
        else:
            self._estimate = min(minimum, self._estimate + self.slew * max(device_t - self._last_t, 0.0))
        self._last_t = device_t

    @property
    def offset(self) -> float:
        return self._estimate

    @property
    def known(self) -> bool:
        return bool(self._candidates)

    def state(self) -> dict:
        """For a log's metadata: the estimate (s, None before the first message) and how it is made."""
        return {"offset_s": self._estimate, "samples": self.samples, "window_s": self.window,
                "slew_s_per_s": self.slew, "method": "minimum of arrival - device stamp"}
