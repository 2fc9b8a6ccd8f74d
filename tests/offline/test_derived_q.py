"""The Kalman filter's q follows from the motion, as the SMO gain M does (rig.core.estimator_config)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rig.offline.analysis import AnalysisOptions, estimate, prepare
from rig.core.estimator_config import Q_FLOOR, derive_settings, random_walk_intensity
from rig.run.protocol import load_protocol, marker_offsets

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"


def test_a_step_gives_its_square_per_duration():
    t = np.arange(0.0, 10.0, 0.1)
    step = np.where(t < 5.0, 0.0, 12.0)[:, None]
    assert random_walk_intensity(step, t) == pytest.approx(144.0 / t[-1])
    assert random_walk_intensity(np.column_stack([step[:, 0] / 12, step[:, 0]]), t) == pytest.approx(144.0 / t[-1])


def test_no_motion_or_no_expectations_give_the_floor():
    t = np.arange(0.0, 1.0, 0.1)
    assert random_walk_intensity(np.zeros((10, 2)), t) == Q_FLOOR
    assert random_walk_intensity(np.full((10, 1), np.nan), t) == Q_FLOOR


def test_a_kalman_protocol_logs_a_q_from_its_profile():
    protocol = load_protocol(PROTOCOLS / "nanocube_translation_x.py").protocol
    capture = protocol.capture
    settings = derive_settings("kalman", "translation", {}, protocol.trajectory(), marker_offsets(capture),
                               capture.calibration(), capture.fps)
    assert 20.0 < settings["q"] < 100.0  # 12 px/s steps over a ~20 s profile
    assert derive_settings("kalman", "translation", {"q": 0.5}, protocol.trajectory(), marker_offsets(capture),
                           capture.calibration(), capture.fps)["q"] == 0.5  # the protocol's own wins


def test_a_protocol_may_name_the_smo_gain_gain():
    """settings={"gain": 60} is M = 60, not a second gain beside a derived M."""
    protocol = load_protocol(PROTOCOLS / "nanocube_translation_x.py").protocol
    capture = protocol.capture
    args = (protocol.trajectory(), marker_offsets(capture), capture.calibration(), capture.fps)
    derived = derive_settings("smo", "translation", {}, *args)["M"]
    settings = derive_settings("smo", "translation", {"gain": 60}, *args)
    assert settings["M"] == 60 != derived and "gain" not in settings


def test_offline_kalman_gets_the_logs_q_and_follows_the_steps(run_logs):
    prepared = prepare(run_logs / "nanocube_translation_x.mcap", AnalysisOptions())
    derived = estimate(prepared, "kalman")
    assert derived.settings["q"] == random_walk_intensity(prepared.expected, prepared.track.t)
    fixed = estimate(prepared, "kalman", {"q": 0.1})  # the estimator's own default
    assert derived.metrics["b1"]["lag_s"] < 0.1 < fixed.metrics["b1"]["lag_s"]
    # (the demo images the tip: the tip's bar, 2 %, not the discs' 1 %)
    assert derived.metrics["b1"]["rmse_pct"] < 2.0 < fixed.metrics["b1"]["rmse_pct"]


def test_a_logged_kalman_run_is_reanalysed_with_its_own_settings(run_logs, tmp_path, capsys):
    import json

    from rig.cli.main import main

    log = tmp_path / "kalman_run.mcap"
    source = (PROTOCOLS / "nanocube_translation_x.py").read_text()
    protocol = tmp_path / "kalman_translation.py"
    protocol.write_text(source.replace('EstimatorSpec("smo"', 'EstimatorSpec("kalman"').replace(
        'settings={"tau_p": 0.1}', 'settings={"q": 0.1}'))
    assert main(["run", str(protocol), "--out", str(log), "--plot", str(tmp_path / "k.png")]) == 0
    capsys.readouterr()
    assert main(["analyze", str(log), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["estimator"] == "kalman" and summary["settings"]["q"] == 0.1  # not re-derived
