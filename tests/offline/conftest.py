"""Small rig logs shared by the offline tests: made once per session by `rig run` on the sim rig."""
from __future__ import annotations

from pathlib import Path

import pytest

from rig.cli.main import main

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"


@pytest.fixture(scope="session")
def run_logs(tmp_path_factory) -> Path:
    """A folder with a translation and a circle run (the demo protocols, seed 0)."""
    folder = tmp_path_factory.mktemp("logs")
    for name in ("nanocube_translation_x", "nanocube_circle"):
        assert main(["run", str(PROTOCOLS / f"{name}.py"), "--out", str(folder / f"{name}.mcap")]) == 0
    return folder
