"""At most once per interval: the one rate limit for progress bars, plain progress lines and the
progress reports workers send."""
from __future__ import annotations

import time


class Throttle:
    """Calling it says whether `every` seconds have passed since it last said yes (the first call
    always does); `force` says yes regardless and restarts the interval."""

    def __init__(self, every: float) -> None:
        self.every = every
        self._last = -float("inf")

    def __call__(self, force: bool = False) -> bool:
        now = time.monotonic()
        if force or now - self._last >= self.every:
            self._last = now
            return True
        return False
