"""A sinusoidal velocity (protocols/nanocube_sine_y.py, 0.5 Hz): the causal run lags by most of
its error, and its verdict says so; `rig analyze` (its smoother `auto`) then re-analyses it with
the zero-lag smoother (offline only), as `--smooth zero-lag` does: its lag drops to within the lag
search's step and its RMSE agrees with the causal run's lag-aligned RMSE. `--smooth causal` keeps
the causal estimate. On the foreign corpus's circle and sine the default is within 2 %."""
import json
from pathlib import Path

import pytest

from rig.cli.main import main
from simulators.foreign.cases import select
from tests.helpers import unseen_scoring as us

ROOT = Path(__file__).resolve().parents[2]
SINE = ROOT / "protocols" / "nanocube_sine_y.py"
pytestmark = pytest.mark.slow


def analysed(capsys, *args) -> tuple[int, dict]:
    code = main(["analyze", *map(str, args), "--json", "--quiet"])
    return code, json.loads(capsys.readouterr().out)


def test_zero_lag_smoothing_takes_the_lag_out_of_a_sine(tmp_path, capsys):
    log = tmp_path / "sine.mcap"
    assert main(["run", str(SINE), "--out", str(log), "--quiet"]) == 3  # 17 % off, mostly lag: not trustworthy
    capsys.readouterr()
    code, causal = analysed(capsys, log, "--smooth", "causal")
    assert code == 3
    b2 = causal["metrics"]["b2"]
    assert b2["lag_s"] > 0.05 and b2["rmse_pct"] > 10  # the run's own lag and error
    assert causal["verdict"]["stats"]["lag_s"] == pytest.approx(b2["lag_s"])
    assert causal["verdict"]["stats"]["lag_source"] == "measured"
    assert {"disagrees", "lags"} <= {r["code"] for r in causal["verdict"]["reasons"]}
    aligned_pct = 100 * b2["rmse_aligned"] / b2["scale"]
    for asked in ([], ["--smooth", "zero-lag"]):  # the default chooses it, as the causal verdict says `lags`
        code, smooth = analysed(capsys, log, *asked)
        assert code == 0
        b2_smooth = smooth["metrics"]["b2"]
        assert b2_smooth["lag_s"] <= 1 / 30 / 4 + 1e-9  # at most one step (a quarter frame) of the lag search
        assert abs(b2_smooth["rmse_pct"] - aligned_pct) < 1.0 and b2_smooth["rmse_pct"] < 2.0
        assert smooth["verdict"]["stats"]["lag_s"] <= 1 / 30 / 4 + 1e-9
        assert smooth["smoother"] == "zero-lag" and causal["smoother"] == "causal"
        chose = [n for n in smooth["notes"] if n.startswith("smoother auto chose zero-lag")]
        assert len(chose) == (0 if asked else 1) and (not chose or "--smooth causal" in chose[0])
    # a filter too slow for the sine (tau_p 0.2 s): every run the smoother fuses trails it, and its verdict says so
    code, slow = analysed(capsys, log, "--set", "tau_p=0.2")
    assert slow["smoother"] == "zero-lag" and slow["metrics"]["b2"]["rmse_pct"] > 5
    assert code == 3 and "unfollowed" in {r["code"] for r in slow["verdict"]["reasons"]}
    assert main(["analyze", str(log), "--quiet", "--set", "smoother=rts"]) == 2
    assert "unknown smoother 'rts' (known: auto, causal, zero-lag, fit)" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["coffee-640-circle-pi", "grass-320-sine-focus-drift"])
def test_the_default_takes_the_lag_out_of_a_foreign_circle_and_sine(name, tmp_path, monkeypatch):
    """The corpus's scoring (worst parameter's RMSE % of its peak against the exact truth): the
    causal estimate is about 15 % off, all lag, and says `lags`; the default re-analysis is within 2 %."""
    case, = select([name])
    log = us.log_for(case, ROOT / "logs")
    default = us.run_rig(case, log, tmp_path)
    assert default.worst <= us.CLOSE and default.lag_s is not None and abs(default.lag_s) < 1 / 30, default
    assert "lags" not in default.verdict, default
    plain = us.rig_args
    monkeypatch.setattr(us, "rig_args", lambda *args: plain(*args) + ["--smooth", "causal"])
    causal = us.run_rig(case, log, tmp_path)
    assert causal.worst > 10 and causal.lag_s > 0.05 and "lags" in causal.verdict, causal
