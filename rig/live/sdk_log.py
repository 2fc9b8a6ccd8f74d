"""The foxglove SDK's own log lines (a client's bad message, a dropped connection) routed through
Python logging, escaped and rate-limited, so no client can write to rig's terminal.

The SDK logs what clients send it (a malformed message's text is in its error line): written raw,
ESC sequences, OSC 52 clipboard writes and `\\r` from any client reached the terminal, one line per
bad message. Here each line goes through rig.log.text.printable, and at most one line per
INTERVAL is written; the ones held back are counted into the next line written.
"""
from __future__ import annotations

import logging
import sys
import threading

from rig.core.throttle import Throttle
from rig.log.text import printable

INTERVAL = 5.0  # s between two SDK lines written to stderr
MAX_LINE = 300  # characters of one SDK line kept
_routed = threading.Lock()
_done = False


class EscapedRateLimited(logging.Handler):
    """Writes a record's message escaped and cut to MAX_LINE, at most once per INTERVAL."""

    def __init__(self, stream=None, every: float = INTERVAL) -> None:
        super().__init__(logging.WARNING)
        self.stream = stream
        self._throttle = Throttle(every)
        self.held = 0  # lines held back since the last one written

    def emit(self, record: logging.LogRecord) -> None:
        with self.lock:
            if not self._throttle():
                self.held += 1
                return
            held, self.held = self.held, 0
        text = printable(record.getMessage())[:MAX_LINE]
        more = f" (and {held} more SDK line(s) held back)" if held else ""
        stream = self.stream or sys.stderr
        try:
            stream.write(f"rig live: {record.levelname.lower()}: {text}{more}\n")
            stream.flush()
        except (OSError, ValueError):  # a closed stderr must not stop the server
            pass


def route_sdk_logs() -> None:
    """Once per process, before the first server starts (the SDK takes its log level only then):
    the SDK's records go to the `foxglove` logger, which writes through EscapedRateLimited only."""
    global _done
    import foxglove

    with _routed:
        if _done:
            return
        logger = logging.getLogger("foxglove")
        logger.setLevel(logging.WARNING)
        logger.propagate = False  # never to a root handler that writes raw
        logger.addHandler(EscapedRateLimited())
        root, placeholder = logging.getLogger(), logging.NullHandler()
        root.addHandler(placeholder)  # so the SDK's logging.basicConfig leaves the root logger alone
        try:
            foxglove.set_log_level(logging.WARNING)
        finally:
            root.removeHandler(placeholder)
        _done = True
