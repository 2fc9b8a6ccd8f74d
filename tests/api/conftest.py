"""A short simulated run with parameters and user metadata, made once for the API tests."""
from __future__ import annotations

import pytest

import rig
from tests.helpers.api_logs import SPEED_PROTOCOL


@pytest.fixture(scope="session")
def speed_run(tmp_path_factory):
    """(log path, RunOutcome) of the speed protocol at 4 um/s, 1 s legs, with --md-like metadata."""
    folder = tmp_path_factory.mktemp("api_run")
    outcome = rig.run_protocol(SPEED_PROTOCOL, out=folder / "speed.mcap", params={"speed_um_s": "4", "leg_s": 1},
                               metadata={"sample": "tip-3", "operator": "ada"})
    return folder / "speed.mcap", outcome
