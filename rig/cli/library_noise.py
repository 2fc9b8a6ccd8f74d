"""Keep stderr for rig's own words: library warnings (numpy's RuntimeWarnings, OpenCV's log,
matplotlib's notices) are silenced for the command line unless --debug asks for everything."""
from __future__ import annotations

import os
import warnings


def quiet_warnings() -> None:
    """Ignore Python warnings here and in worker processes (they inherit the environment), and
    turn OpenCV's logging down to errors (read when cv2 loads, which is later: it loads lazily)."""
    warnings.simplefilter("ignore")
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")


# lines C libraries print straight to file descriptor 2, past Python: libpng's warnings (a PNG
# frame with an odd colour profile) and OpenCV's log lines
NATIVE_NOISE = (b"libpng warning:", b"libpng error:", b"[ WARN:", b"[ INFO:")


def filter_native_stderr() -> bool:
    """Route file descriptor 2 through a pipe that drops NATIVE_NOISE lines and passes the rest on,
    while Python's own stderr writes straight to the terminal (so a progress bar stays a
    terminal's). For the command line's process only (not in tests calling main()); False if it
    could not be set up, leaving stderr as it was."""
    import atexit
    import sys
    import threading

    try:
        sys.stderr.flush()
        terminal = os.dup(2)
        read_end, write_end = os.pipe()
        os.dup2(write_end, 2)
        os.close(write_end)
    except (OSError, ValueError, AttributeError):
        return False
    sys.stderr = os.fdopen(os.dup(terminal), "w", buffering=1, errors="backslashreplace")

    def pump() -> None:
        pending = b""
        while chunk := os.read(read_end, 65536):
            *lines, pending = (pending + chunk).split(b"\n")
            kept = b"".join(line + b"\n" for line in lines if not line.lstrip().startswith(NATIVE_NOISE))
            if kept:
                os.write(terminal, kept)
        if pending and not pending.lstrip().startswith(NATIVE_NOISE):
            os.write(terminal, pending)

    thread = threading.Thread(target=pump, daemon=True, name="stderr-filter")
    thread.start()

    def restore() -> None:  # what is still in the pipe gets out before the process ends
        try:
            sys.stderr.flush()
            os.dup2(terminal, 2)  # the pipe's last writer here closes: the pump drains and ends
        except (OSError, ValueError):
            return
        thread.join(timeout=1.0)

    atexit.register(restore)
    return True
