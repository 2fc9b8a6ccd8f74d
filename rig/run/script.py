"""Running a protocol script's top level so that nothing it does ends rig itself.

`sys.exit()` or `raise KeyboardInterrupt` in a script is the script's fault, reported like any
other (ScriptExit); a real Ctrl-C or terminating signal that arrives while the script runs still
interrupts rig. The two are told apart by the signal handlers: while the script runs, each one
notes that a signal came before passing it on.
"""
from __future__ import annotations

import signal
import threading
from typing import Any

from ground.errors import RigError

SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT") if hasattr(signal, name))


class ScriptExit(RigError):
    """The script tried to end the process (sys.exit, exit(), KeyboardInterrupt of its own)."""


def run_script(code: Any, namespace: dict[str, Any]) -> None:
    """exec(code, namespace); SystemExit and a KeyboardInterrupt no signal caused become ScriptExit
    (its traceback kept, for the line)."""
    arrived: list[int] = []
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for signum in SIGNALS:
            handler = signal.getsignal(signum)
            if callable(handler):
                def noting(n, frame, handler=handler):
                    arrived.append(n)
                    handler(n, frame)

                previous[signum] = handler
                signal.signal(signum, noting)
    try:
        exec(code, namespace)
    except SystemExit as exc:
        raise ScriptExit(f"calls sys.exit({'' if exc.code is None else repr(exc.code)}); a protocol defines "
                         "PROTOCOL and returns").with_traceback(exc.__traceback__) from None
    except KeyboardInterrupt as exc:
        if arrived:
            raise
        raise ScriptExit("raises KeyboardInterrupt itself").with_traceback(exc.__traceback__) from None
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
