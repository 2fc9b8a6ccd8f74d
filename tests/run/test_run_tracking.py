"""A run on the tip scene logs its tracker: the features dict with the tracker named, what auto
chose and why (estimator record and /events), the per-frame tracking state in /features; a model
the tracker cannot support, or a tracker with nothing to track at the start pose, exits 2 before the
trajectory starts (before anything moves where the camera shows it first); tracker keys reach analyze
via --set."""
from pathlib import Path

import pytest

from rig.cli.main import main
from rig.log.reader import LogReader

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tip_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("tip") / "tip.mcap"
    assert main(["run", str(ROOT / "protocols" / "nanocube_translation_x.py"), "--out", str(out), "--quiet"]) == 0
    return out


def test_the_log_says_which_tracker_ran_and_how_it_went(tip_log):
    with LogReader(tip_log) as r:
        meta = r.metadata()["estimator"]
        features = [m for _, m in r.messages("/features")]
        estimates = [m for _, m in r.messages("/estimate")]
        events = [m for _, m in r.messages("/events")]
    assert meta["features"] == {"tracker": "auto"}
    assert meta["features_chosen"]["tracker"] == "tip" and "border" in meta["features_chosen"]["why"]
    assert any("tracker auto chose tip" in str(e) for e in events)
    states = [f["tracking"] for f in features]
    assert {s["status"] for s in states} == {"locked"} and {s["tracker"] for s in states} == {"tip"}
    assert not any("tracking_lost" in e["flags"] for e in estimates)


TWO_MARKS, THREE_MARKS = "((0.0, 0.0), (5e-6, 0.0))", "((0.0, 0.0), (5e-6, 0.0), (0.0, 5e-6))"


def _variant(tmp_path, model: str, features: str, marks: str | None = None, scene: str = "tip",
             start: str = "um(20, 50, 50)", look_at: str = "um(32, 50)"):
    text = (ROOT / "protocols" / "nanocube_translation_x.py").read_text()
    text = text.replace('model="translation"', f'model="{model}"').replace('{"tracker": "auto"}', features)
    text = text.replace('scene="tip"', f'scene="{scene}"').replace("start=um(20, 50, 50)", f"start={start}")
    text = text.replace("look_at=um(32, 50))", f"look_at={look_at}" + (f", markers={marks})" if marks else ")"))
    path = tmp_path / f"{model}.py"
    path.write_text(text)
    return path


# the tip out of view where the stage stands before the run (the simulated stage's 50, 50, 50 um)
FAR = """
from rig.profiles import constant, dwell, ramp
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um, um_s

V = um_s(-2, 0, 0)
PROTOCOL = Protocol(
    name="tip_far", description="the tip is out of view until the stage is at the start",
    start=um(96, 50, 50),
    profile=dwell(0.2) + ramp((0, 0, 0), V, accel=1e-3) + constant(V, 0.5) + ramp(V, (0, 0, 0), accel=1e-3),
    capture=Capture(scene="tip", features={"tracker": "auto"}, scale=4.0e6, look_at=um(95, 50),
                    markers=((0.0, 0.0), (5e-6, 0.0))),
    estimator=EstimatorSpec("smo", model="rigid"),
)
"""


@pytest.mark.parametrize("model,features,marks,extra,needle", [
    # nothing to track, found where the stage already stands at the start pose
    ("translation", '{"tracker": "tip", "contrast": 0.95}', None,
     {"start": "um(50, 50, 50)", "look_at": "um(62, 50)"}, "at the start pose the tip tracker finds nothing to track"),
    ("rotation", '{"tracker": "auto", "warp": "translation"}', None, {"scene": "texture"},
     "cannot support the rotation model (it supports: translation)"),  # auto's choice, dense or texture, with that warp
    ("rigid", '{"tracker": "tip"}', TWO_MARKS, {}, "tracker 'tip' cannot support the rigid model"),  # by name
    ("rigid", '{"tracker": "auto"}', TWO_MARKS, {}, "auto chose tip"),  # from the camera's first frames
    ("affine", '{"tracker": "auto"}', THREE_MARKS, {}, "tracker 'tip' cannot support the affine model"),
])
def test_a_tracker_that_cannot_serve_the_model_exits_2_before_anything_moves(tmp_path, capsys, opened_stages,
                                                                           model, features, marks, extra, needle):
    path = _variant(tmp_path, model, features, marks, **extra)
    out = tmp_path / "x.mcap"
    capsys.readouterr()
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()
    assert all(stage.commands == [] for stage in opened_stages)


@pytest.mark.parametrize("far", [True, False])
def test_out_of_view_before_the_move_is_looked_at_at_the_start_before_the_trajectory(tmp_path, capsys,
                                                                                      opened_stages, far):
    """Where the stage stands the camera shows nothing; at the start pose auto's choice cannot support
    rigid (far), or the tracker finds nothing there: exit 2 with the stage moved to the start and
    the trajectory never started; the log says so."""
    if far:
        path, needle = tmp_path / "far.py", "tracker 'tip' cannot support the rigid model"
        path.write_text(FAR)
    else:
        path = _variant(tmp_path, "translation", '{"tracker": "tip", "contrast": 0.95}',
                        start="um(60, 50, 50)", look_at="um(72, 50)")
        needle = "at the start pose the tip tracker finds nothing to track (no elongated object darker or brighter than the field)"
    out = tmp_path / "x.mcap"
    capsys.readouterr()
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert [stage.commands for stage in opened_stages] == [["move_to"]]
    with LogReader(out) as r:
        assert r.metadata()["outcome"]["status"] == "aborted"
        events = [str(m) for _, m in r.messages("/events")]
    assert any("moving to start" in e for e in events) and any(needle in e for e in events)
    assert not any("profile started" in e for e in events)


def test_tracker_settings_reach_analyze_and_unknown_ones_exit_2(tip_log, capsys):
    capsys.readouterr()
    assert main(["analyze", str(tip_log), "--set", "template=12", "--quiet", "--json"]) == 0
    assert main(["analyze", str(tip_log), "--features", "tip", "--set", "roi_radius=9", "--quiet"]) == 2
    assert "unknown setting 'roi_radius' for tip" in capsys.readouterr().err
    assert main(["sweep", str(tip_log), "--set", "template=10,12", "--quiet"]) == 2
    assert "a tracker setting takes one value in a sweep" in capsys.readouterr().err
