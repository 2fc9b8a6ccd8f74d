"""rig.open: a run's metadata, time base, frames and tables, for rig's own and foreign logs."""
from __future__ import annotations

import subprocess
import sys
import types

import numpy as np
import pytest

import rig
from tests.helpers.api_logs import ROOT, foreign_log
from rig.log.reader import LogReader


def test_import_rig_stays_light():
    code = ("import sys, rig; heavy = [m for m in ('numpy', 'pandas', 'rig.api', 'rig.offline') if m in sys.modules];"
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    assert out.strip() == "[]"
    assert {"open", "analyze", "compare", "run_protocol", "runs"} <= set(dir(rig))
    with pytest.raises(AttributeError):
        rig.no_such_name  # noqa: B018


def test_metadata_params_user_and_calibration(speed_run):
    path, outcome = speed_run
    run = rig.open(path)
    assert run.is_rig_log and run.protocol == "nanocube_translation_speed" and run.complete
    assert run.params == {"speed_um_s": 4.0, "leg_s": 1.0}  # converted to the defaults' types
    assert run.user == {"sample": "tip-3", "operator": "ada"}
    assert run.calibration.scale == pytest.approx(outcome.calibration.scale)
    assert run.outcome is None or isinstance(run.outcome, dict)  # logged by runs that record one


def test_one_time_base_across_tables(speed_run):
    path, outcome = speed_run
    run = rig.open(path)
    start = run.metadata["run"]["profile_start_s"]
    offset_ns = run.metadata["clock"]["time_offset_ns"]
    with LogReader(path) as reader:
        logged = [(t, m["seq"]) for t, m in reader.messages("/estimate")]
        commands = [t for t, _ in reader.messages("/stage/command")]
    est = run.estimates
    assert np.array_equal(est["t_s"], np.array([t for t, _ in logged]) - start)
    assert np.array_equal(est["wall_time_ns"], np.array([round(t * 1e9) + offset_ns for t, _ in logged]))
    assert np.array_equal(run.commands["t_s"], np.array(commands) - start)
    assert run.time_base.source == "profile start"
    assert run.wall_start.timestamp() == pytest.approx((offset_ns + start * 1e9) / 1e9)
    # the run's own scoring series is on the same base: profile time, frame for frame
    assert np.allclose(est["t_s"], outcome.series.t)


def test_estimates_table_joins_expected_error_and_flags(speed_run):
    path, outcome = speed_run
    run = rig.open(path)
    df = run.to_pandas()
    assert list(df.columns) == ["t_s", "wall_time_ns", "seq", "b1_px_s", "b2_px_s", "b1_expected_px_s",
                                "b2_expected_px_s", "b1_error_px_s", "b2_error_px_s", "flags"]
    assert np.array_equal(df["b1_px_s"].to_numpy(), outcome.series.estimated[:, 0])
    assert np.array_equal(df["b1_expected_px_s"].to_numpy(), outcome.series.expected[:, 0])
    assert np.array_equal(df["b1_error_px_s"], df["b1_px_s"] - df["b1_expected_px_s"])
    assert df["flags"].iloc[0] != "" and (df["flags"] == "").any()
    assert run.errors.columns == ["t_s", "wall_time_ns", "seq", "b1_error_px_s", "b2_error_px_s"]
    assert run.flags.columns[-1] == "flags" and len(run.flags) == len(df)
    assert run.estimates.to_numpy("b1_px_s", "b2_px_s").shape == (len(df), 2)


def test_other_tables_have_units_in_their_names(speed_run):
    run = rig.open(speed_run[0])
    assert run.commands.columns == ["t_s", "wall_time_ns", "x_m", "y_m", "z_m", "yaw_rad", "vx_m_s", "vy_m_s",
                                    "vz_m_s", "yaw_rate_rad_s", "segment"]
    assert run.actual.columns == ["t_s", "wall_time_ns", "x_m", "y_m", "z_m", "yaw_rad", "device_t_s"]
    assert run.features.columns == ["t_s", "wall_time_ns", "seq", "p0_x_px", "p0_y_px"]
    assert run.expected.columns == ["t_s", "wall_time_ns", "seq", "b1_px_s", "b2_px_s"]
    events = run.to_pandas("events")
    assert "profile started" in set(events["message"]) and set(events["level"]) <= {"info", "warning", "error"}
    top = run.commands["vx_m_s"].max()
    assert top == pytest.approx(4e-6)  # SI inside: 4 um/s
    with pytest.raises(ValueError, match="tables: estimates"):
        run.table("nope")


def test_frames_stream_lazily_on_the_same_base(speed_run):
    run = rig.open(speed_run[0])
    frames = run.frames()
    assert isinstance(frames, types.GeneratorType)
    first = next(frames)
    assert first.image.shape == (240, 320) and first.t_s == pytest.approx(run.estimates["t_s"][0])
    assert first.wall_time_ns == run.estimates["wall_time_ns"][0]
    frames.close()


def test_a_foreign_log_opens_and_analyses(tmp_path):
    run = rig.open(foreign_log(tmp_path / "foreign.mcap"))
    assert not run.is_rig_log and run.protocol is None and run.calibration is None and run.params == {}
    assert run.time_base.source == "first frame"
    assert len(run.estimates) == 0 and run.estimates.columns[:2] == ["t_s", "wall_time_ns"]
    first = next(run.frames())
    assert first.t_s == 0.0 and first.wall_time_ns == 1_700_000_000_000_000_000
    result = rig.analyze(run, estimator="fdls", model="translation", scale=1e6, center="39.5,29.5")
    assert result.metrics == {} and result.expected is None
    late = result.to_pandas().query("t_s > 0.5")
    assert late["b1_px_s"].mean() == pytest.approx(20.0, rel=0.1)


def test_missing_log_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such log"):
        rig.open(tmp_path / "none.mcap")
