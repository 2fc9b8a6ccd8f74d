"""URSimulatorProcess runs this checkout's simulator, whatever else is installed or the caller's folder."""
from __future__ import annotations

import os
from pathlib import Path

from simulators.ur_sim.process import URSimulatorProcess

ROOT = Path(__file__).resolve().parents[2]


def test_the_child_runs_the_simulator_of_this_checkout():
    """`python -m simulators.ur_sim` resolves the package from the child's working folder first: a
    folder above the repository left it to whatever the environment installed (an editable install
    of another checkout ran that checkout's simulator, and a benchmark of an old commit measured
    the new simulator)."""
    with URSimulatorProcess() as sim:
        cwd = Path(os.readlink(f"/proc/{sim.proc.pid}/cwd"))
        assert cwd == ROOT and (cwd / "simulators" / "ur_sim" / "__main__.py").is_file()
