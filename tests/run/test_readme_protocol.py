"""The README's protocol example runs as written: copied into a file, it loads and passes the checks."""
from __future__ import annotations

import re
from pathlib import Path

from drivers.clock import VirtualClock
from drivers.sim.stage import SimStage
from rig.protocol import load_protocol
from rig.run.protocol import as_start_pose
from rig.run.stage_limits import check_profile

README = Path(__file__).resolve().parents[2] / "README.md"


def test_the_readme_protocol_example_loads_as_copied(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    example = next(b for b in blocks if "PROTOCOL = Protocol(" in b)
    script = tmp_path / "copied.py"
    script.write_text(example)
    loaded = load_protocol(script)
    assert loaded.protocol.profile.duration > 7.0
    clock = VirtualClock()
    stage = SimStage(clock)
    stage.connect()
    check_profile(loaded.protocol.profile, as_start_pose(loaded.protocol.start), stage.limits())  # within limits
