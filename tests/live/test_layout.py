"""The Foxglove layout in docs/ is the one its script makes, and shows every live topic."""
import importlib.util
import json
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs" / "foxglove"


def test_layout_is_current_and_covers_the_topics():
    spec = importlib.util.spec_from_file_location("make_layout", DOCS / "make_layout.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    written = json.loads((DOCS / "rig-layout.json").read_text())
    assert written == json.loads(module.layout().to_json())
    text = json.dumps(written)
    for topic in ["/camera/image", "/camera/calibration", "/camera/annotations", "/estimate.params.b1", "/expected.params.omega",
                  "/stage/command.position[0]", "/stage/actual.position[1]", "/events", "/rig/quality"]:
        assert topic in text, topic
