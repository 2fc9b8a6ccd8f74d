"""Helpers shared by rig's tests, imported as `tests.helpers.NAME`: pyproject's pytest `pythonpath`
puts the repository root first on sys.path, so no test or conftest edits sys.path."""
from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def child_env() -> dict[str, str]:
    """os.environ with the repository root first on PYTHONPATH: a Python child a test starts with
    `-c CODE` imports `tests.helpers` (and this checkout's rig) through it, as the test does."""
    inherited = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [inherited])])}
