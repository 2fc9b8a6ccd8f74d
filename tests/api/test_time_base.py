"""One time base in every table rig writes: the analyze CSV, the sweep CSV's log and settings, the
export and the API's DataFrames name the same frame at the same t_s (s from the profile start),
with units in the column names."""
from __future__ import annotations

import csv

import numpy as np
import pandas as pd
import pytest

import rig
from tests.helpers.api_logs import SPEED_PROTOCOL
from rig.cli.main import main


def test_the_same_frame_at_the_same_t_s_in_every_table(speed_run, tmp_path, capsys):
    log, _ = speed_run
    analyzed, swept, exported = tmp_path / "a.csv", tmp_path / "s.csv", tmp_path / "export"
    main(["analyze", str(log), "--csv", str(analyzed), "--quiet"])
    main(["sweep", str(log), "--set", "tau_p=0.1", "--csv", str(swept), "--quiet"])
    assert main(["export", str(log), "-o", str(exported), "--quiet"]) == 0
    capsys.readouterr()
    a = pd.read_csv(analyzed)
    e = pd.read_csv(exported / "estimates.csv")
    opened = rig.open(log).to_pandas()
    api = rig.analyze(log).to_pandas()
    assert list(a.columns[:4]) == ["t_s", "seq", "b1_px_s", "b2_px_s"] and "b1_error_px_s" in a.columns
    assert list(a.columns) == list(api.columns)
    assert a.t_s.iloc[0] < 0 < a.t_s.iloc[-1]  # frames before the profile start are at negative t_s
    for seq in (a.seq.iloc[0], a.seq.iloc[len(a) // 2], a.seq.iloc[-1]):
        t = a.t_s[a.seq == seq].item()
        assert e.t_s[e.seq == seq].item() == pytest.approx(t, abs=1e-9)
        assert opened.t_s[opened.seq == seq].item() == pytest.approx(t, abs=1e-9)
        assert api.t_s[api.seq == seq].item() == pytest.approx(t, abs=1e-9)
    # the log's own settings re-run the online chain: the analysis CSV's estimates are the logged ones
    both = a.merge(e, on="seq", suffixes=("", "_logged"))
    np.testing.assert_allclose(both.b1_px_s, both.b1_px_s_logged, rtol=0, atol=1e-9)
    rows = list(csv.DictReader(swept.open()))
    assert {"unit", "rmse", "rmse_pct", "bias", "lag_ms"} <= set(rows[0]) and rows[0]["log"] == log.name
    b1 = next(r for r in rows if r["param"] == "b1")
    assert b1["unit"] == "px/s" and float(b1["rmse"]) > 0


def test_run_outcome_repr_is_one_line_without_arrays(speed_run):
    _, outcome = speed_run
    text = repr(outcome)
    assert "\n" not in text and "array" not in text and len(text) < 400
    assert f"frames={outcome.frames}" in text and "rmse=(b1=" in text and "verdict=" in text


def test_a_second_run_to_one_log_tells_python_its_keyword(speed_run, tmp_path):
    from ground.errors import BadInput

    log, _ = speed_run
    with pytest.raises(BadInput, match=r"exists; give --overwrite \(from Python: overwrite=True\)"):
        rig.run_protocol(SPEED_PROTOCOL, out=log)
