"""A sinusoidal velocity (protocols/nanocube_sine_y.py, 0.5 Hz): the causal run lags by most of
its error, and its verdict says so; `rig analyze --smooth zero-lag` (offline only) takes the lag
out: its lag drops to within the lag search's step and its RMSE agrees with the causal run's
lag-aligned RMSE."""
import json
from pathlib import Path

import pytest

from rig.cli.main import main

SINE = Path(__file__).resolve().parents[2] / "protocols" / "nanocube_sine_y.py"
pytestmark = pytest.mark.slow


def test_zero_lag_smoothing_takes_the_lag_out_of_a_sine(tmp_path, capsys):
    log = tmp_path / "sine.mcap"
    assert main(["run", str(SINE), "--out", str(log), "--quiet"]) == 3  # 17 % off, mostly lag: not trustworthy
    capsys.readouterr()
    assert main(["analyze", str(log), "--json", "--quiet"]) == 3
    causal = json.loads(capsys.readouterr().out)
    assert main(["analyze", str(log), "--json", "--quiet", "--smooth", "zero-lag"]) == 0
    smooth = json.loads(capsys.readouterr().out)
    b2, b2_smooth = causal["metrics"]["b2"], smooth["metrics"]["b2"]
    assert b2["lag_s"] > 0.05 and b2["rmse_pct"] > 10  # the run's own lag and error
    assert causal["verdict"]["stats"]["lag_s"] == pytest.approx(b2["lag_s"])
    assert causal["verdict"]["stats"]["lag_source"] == "measured"
    assert "disagrees" in [r["code"] for r in causal["verdict"]["reasons"]]
    assert b2_smooth["lag_s"] <= 1 / 30 / 4 + 1e-9  # at most one step (a quarter frame) of the lag search
    aligned_pct = 100 * b2["rmse_aligned"] / b2["scale"]
    assert abs(b2_smooth["rmse_pct"] - aligned_pct) < 1.0 and b2_smooth["rmse_pct"] < 2.0
    assert smooth["verdict"]["stats"]["lag_s"] <= 1 / 30 / 4 + 1e-9
    assert smooth["smoother"] == "zero-lag" and causal["smoother"] == "causal"
    assert main(["analyze", str(log), "--quiet", "--set", "smoother=rts"]) == 2
    assert "unknown smoother 'rts' (known: causal, zero-lag)" in capsys.readouterr().err
