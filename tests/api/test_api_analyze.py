"""rig.analyze and rig.compare: result objects with the metrics, the run's own numbers repeated."""
from __future__ import annotations

import numpy as np
import pytest

import rig
import rig.api.analysis


@pytest.fixture
def preparations(monkeypatch) -> list:
    """The log path of every preparation (reading and tracking the frames) rig.analyze and
    rig.compare start during the test: a reused preparation adds none."""
    made: list = []
    real = rig.api.analysis.prepare

    def spy(path, *args, **kwargs):
        made.append(path)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(rig.api.analysis, "prepare", spy)
    return made


def test_analyze_repeats_the_run_exactly(speed_run):
    path, outcome = speed_run
    run = rig.open(path)
    result = rig.analyze(run)
    assert result.estimator == "smo" and result.params == ("b1", "b2")
    assert np.array_equal(result.estimated, run.estimates.to_numpy("b1_px_s", "b2_px_s"))
    assert result.metrics["b1"]["rmse"] == pytest.approx(outcome.metrics["b1"]["rmse"], rel=1e-12)
    df = result.to_pandas()
    assert list(df.columns) == [c for c in run.to_pandas().columns if c != "wall_time_ns"]
    assert list(result.metrics_frame()["param"]) == ["b1", "b2"]


def test_settings_and_estimators_reuse_the_prepared_log(speed_run, tmp_path, preparations):
    run = rig.open(speed_run[0])
    smooth = rig.analyze(run, tau_p=0.3)
    assert smooth.overrides == {"tau_p": 0.3} and smooth.settings["tau_p"] == 0.3
    comparison = rig.compare(run, ["smo", "kalman"])
    assert len(preparations) == 1  # the frames were read once, for the analysis and the comparison
    assert list(comparison.results) == ["smo", "kalman"]
    table = comparison.to_pandas()
    assert set(table["estimator"]) == {"smo", "kalman"} and (table["rmse"] > 0).all()
    assert comparison.metrics["kalman"]["b1"]["rmse"] == comparison.results["kalman"].metrics["b1"]["rmse"]
    png = smooth.plot(tmp_path / "plot.png")
    assert png.stat().st_size > 10_000


def test_analyze_takes_a_path_and_rejects_an_unknown_estimator(speed_run):
    assert rig.analyze(speed_run[0], estimator="fdls").estimator == "fdls"
    with pytest.raises(ValueError):
        rig.analyze(speed_run[0], estimator="nope")


def test_a_tracker_setting_works_from_python_as_with_set_on_the_command_line(speed_run, capsys, preparations):
    """rig.analyze(run, method=...) re-tracks the frames with that tracker setting, exactly as
    `rig analyze --set method=...` does; it is not taken for an estimator setting."""
    import json

    from rig.cli.main import main

    path = speed_run[0]
    run = rig.open(path)
    thesis = rig.analyze(run, method="thesis", tau_p=0.3)
    assert thesis.overrides == {"tau_p": 0.3}  # the tracker's setting went to the tracker
    assert len(preparations) == 1
    rig.analyze(run, method="thesis")
    assert len(preparations) == 1  # the same tracker settings: the prepared log is reused
    assert not np.array_equal(rig.analyze(run, tau_p=0.3).estimated, thesis.estimated)  # tracked otherwise
    assert len(preparations) == 2
    capsys.readouterr()
    code = main(["analyze", str(path), "--set", "method=thesis", "--set", "tau_p=0.3", "--json", "--quiet"])
    assert code in (0, 3)  # analysed (3: its verdict is not trustworthy); the numbers are compared below
    cli = json.loads(capsys.readouterr().out)
    assert cli["settings"] == thesis.settings
    for param, metrics in thesis.metrics.items():
        assert cli["metrics"][param]["rmse"] == pytest.approx(metrics["rmse"], rel=1e-12)
    with pytest.raises(ValueError, match="roi_size"):  # unknown to the estimator and to the tracker
        rig.analyze(run, roi_size=3)
