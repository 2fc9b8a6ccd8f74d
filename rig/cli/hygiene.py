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
