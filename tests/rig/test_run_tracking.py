"""A run on the tip scene logs its tracker: the features dict with the tracker named, what auto
chose and why (estimator record and /events), the per-frame tracking state in /features; a model
the tracker cannot support exits 2 before anything moves; tracker keys reach analyze via --set."""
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


def test_a_model_the_tip_cannot_support_exits_2_before_anything_moves(tmp_path, capsys):
    text = (ROOT / "protocols" / "nanocube_translation_x.py").read_text()
    text = text.replace('model="translation"', 'model="rigid"').replace('{"tracker": "auto"}', '{"tracker": "tip"}')
    text = text.replace("look_at=um(32, 50))", "look_at=um(32, 50), markers=((0.0, 0.0), (5e-6, 0.0)))")
    path = tmp_path / "rigid_tip.py"
    path.write_text(text)
    out = tmp_path / "x.mcap"
    capsys.readouterr()
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tracker 'tip' cannot support the rigid model" in err[0], err
    assert not out.exists()


def test_tracker_settings_reach_analyze_and_unknown_ones_exit_2(tip_log, capsys):
    capsys.readouterr()
    assert main(["analyze", str(tip_log), "--set", "template=12", "--quiet", "--json"]) == 0
    assert main(["analyze", str(tip_log), "--features", "tip", "--set", "roi_radius=9", "--quiet"]) == 2
    assert "unknown setting 'roi_radius' for tip" in capsys.readouterr().err
    assert main(["sweep", str(tip_log), "--set", "template=10,12", "--quiet"]) == 2
    assert "a tracker setting takes one value in a sweep" in capsys.readouterr().err
