"""Protocol scripts: the shipped ones load and fit the NanoCube; broken ones fail in one clear line."""
from pathlib import Path

import pytest

from drivers.sim.stage import SimStage
from drivers.clock import VirtualClock
from rig.run.protocol import ProtocolError, load_protocol
from rig.run.stage_limits import check_profile
from rig.run.protocol import as_start_pose

ROOT = Path(__file__).resolve().parents[2]
NANOCUBE = ["nanocube_translation_x.py", "nanocube_circle.py", "nanocube_circle_slow.py", "nanocube_sine_y.py"]


@pytest.mark.parametrize("name", NANOCUBE)
def test_shipped_nanocube_protocols_fit_the_stage(name):
    loaded = load_protocol(ROOT / "protocols" / name)
    p = loaded.protocol
    check_profile(p.profile, as_start_pose(p.start), SimStage(VirtualClock()).limits())
    assert len(loaded.sha256) == 64 and "PROTOCOL" in loaded.source


def test_circle_protocol_is_thesis_circle():
    p = load_protocol(ROOT / "protocols" / "nanocube_circle.py").protocol
    names = [s.name for s in p.profile.segments]
    assert names[:3] == ["circle:spin-up", "circle", "circle:spin-down"]
    c = p.profile.segments[1]
    assert c.radius == pytest.approx(10e-6) and c.rate_from == c.rate_to == pytest.approx(3.141592653589793)
    assert c.direction == 1  # counter-clockwise
    assert c.duration * c.rate_to >= 3 * 2 * 3.141592653589793


@pytest.mark.parametrize("text, needle", [
    (None, "no such protocol file"),
    ("PROTOCOL = (\n", ":1: syntax error"),
    ("x = 1\n", "defines no PROTOCOL"),
    ("PROTOCOL = 42\n", "PROTOCOL is a int, not a rig Protocol"),
    ("from rig.run.profiles import constant\n\nconstant((1, 0), -2.0)\n", ":3: BadInput: constant: duration must be"),
    ("from rig.run.profiles import dwell\nfrom rig.run.protocol import Protocol, Capture\n"
     "PROTOCOL = Protocol(name='x', profile=dwell(1.0), start=(1e-5,), capture=Capture(fps=-1))\n",
     "start=(1e-05,): must be 2 to 4 finite numbers"),
    ("from rig.run.profiles import dwell\nfrom rig.run.protocol import Protocol, Capture\n"
     "PROTOCOL = Protocol(name='x', profile=dwell(1.0), start=(1e-5, 1e-5), capture=Capture(fps=-1))\n",
     "capture.fps=-1: must be in"),
    ("from rig.run.profiles import dwell\nfrom rig.run.protocol import Protocol, Capture\n"
     "PROTOCOL = Protocol(name='x', profile=dwell(1.0), start=(1e-5, 1e-5), capture=Capture(working_distance=0))\n",
     "capture.working_distance=0: must be in (0, 100] m"),
])
def test_broken_protocols_name_file_line_and_cause(tmp_path, text, needle):
    path = tmp_path / "broken.py"
    if text is not None:
        path.write_text(text)
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    message = str(info.value)
    assert needle in message and str(path) in message and "\n" not in message
