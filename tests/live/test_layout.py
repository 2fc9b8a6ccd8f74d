"""The Foxglove layouts in docs/ are the ones their script makes, and show every live topic; the
Lichtblick one is in the form Lichtblick's importer takes (its validateLayoutData and panel ids)."""
import importlib.util
import json
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs" / "foxglove"
TOPICS = ["/camera/image", "/camera/calibration", "/camera/annotations", "/estimate.params.b1", "/expected.params.omega",
          "/stage/command.position[0]", "/stage/actual.position[1]", "/events", "/rig/quality"]
LICHTBLICK_PANELS = {"Image", "Plot", "RawMessages", "RosOut", "Tab"}  # Lichtblick's names of the panels used


def make_layout():
    spec = importlib.util.spec_from_file_location("make_layout", DOCS / "make_layout.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def leaves(node) -> list[str]:
    return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])


def test_layout_is_current_and_covers_the_topics():
    written = json.loads((DOCS / "rig-layout.json").read_text())
    assert written == json.loads(make_layout().layout().to_json())
    text = json.dumps(written)
    for topic in TOPICS:
        assert topic in text, topic


def test_lichtblick_layout_is_current_complete_and_importable():
    module = make_layout()
    written = json.loads((DOCS / "rig-layout-lichtblick.json").read_text())
    assert written == module.lichtblick_layout(json.loads(module.layout().to_json()))
    assert isinstance(written["configById"], dict) and isinstance(written["globalVariables"], dict)
    assert isinstance(written["playbackConfig"]["speed"], (int, float))
    tabs = [c for pid, c in written["configById"].items() if pid.startswith("Tab!")]
    placed = leaves(written["layout"]) + [p for tab in tabs for t in tab["tabs"] for p in leaves(t["layout"])]
    assert sorted(placed) == sorted(written["configById"]) and len(set(placed)) == len(placed)
    assert {pid.split("!")[0] for pid in placed} == LICHTBLICK_PANELS
    plots = [c for pid, c in written["configById"].items() if pid.startswith("Plot!")]
    assert len(plots) == 10 and all(path["enabled"] for c in plots for path in c["paths"])  # else hidden
    assert all(module.LICHTBLICK_TITLE in c for pid, c in written["configById"].items() if not pid.startswith("Tab!"))
    text = json.dumps(written)
    for topic in TOPICS:
        assert topic in text, topic
