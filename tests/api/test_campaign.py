"""Campaigns: protocol PARAMS, the grid checked before anything moves, interrupted and resumed."""
from __future__ import annotations

import json
import signal
import time
from collections import Counter

import pytest

import rig
from tests.helpers.api_logs import ROOT, SPEED_PROTOCOL
from rig.cli.main import main
from rig.run.campaign import MANIFEST, plan
from rig.run.protocol import ProtocolError, load_protocol, load_script


def test_params_build_the_protocol_with_the_defaults_types():
    loaded = load_protocol(SPEED_PROTOCOL, {"speed_um_s": "2"})
    assert loaded.params == {"speed_um_s": 2.0, "leg_s": 2.0}
    assert max(loaded.protocol.trajectory().velocity(1.5)[0]) == pytest.approx(2e-6)
    assert load_protocol(SPEED_PROTOCOL).params == {"speed_um_s": 6.0, "leg_s": 2.0}
    with pytest.raises(ProtocolError, match=r"unknown parameter 'speed'.*speed_um_s, leg_s"):
        load_protocol(SPEED_PROTOCOL, {"speed": "2"})
    with pytest.raises(ProtocolError, match="expected a float"):
        load_protocol(SPEED_PROTOCOL, {"speed_um_s": "fast"})
    with pytest.raises(ProtocolError, match="declares no PARAMS"):
        load_protocol(ROOT / "protocols" / "nanocube_circle.py", {"radius_um": "5"})


def test_plan_is_the_grid_repeated_and_shuffles_reproducibly():
    grid = plan(load_script(SPEED_PROTOCOL), {"speed_um_s": ["2", "4"], "leg_s": ["1", "2"]}, 2, False, 0, {})
    assert [(r.params["speed_um_s"], r.params["leg_s"], r.repeat) for r in grid.runs[:4]] == [
        ("2", "1", 1), ("2", "2", 1), ("4", "1", 1), ("4", "2", 1)]
    assert len(grid.runs) == 8 and len({r.log for r in grid.runs}) == 8
    a = plan(load_script(SPEED_PROTOCOL), {"speed_um_s": ["2", "4", "6"]}, 3, True, 7, {})
    b = plan(load_script(SPEED_PROTOCOL), {"speed_um_s": ["2", "4", "6"]}, 3, True, 7, {})
    assert [r.params for r in a.runs] == [r.params for r in b.runs]
    assert Counter(r.params["speed_um_s"] for r in a.runs) == {"2": 3, "4": 3, "6": 3}


def test_a_grid_point_over_the_limits_fails_before_anything_moves(tmp_path, capsys):
    out = tmp_path / "c"
    code = main(["run", str(SPEED_PROTOCOL), "--vary", "speed_um_s=2,50000", "--out-dir", str(out), "--quiet"])
    assert code == 2
    assert "run 2 (speed_um_s=50000)" in capsys.readouterr().err
    assert not list(out.glob("*.mcap"))  # the first run, which fits, never started either


@pytest.mark.slow  # whole simulated runs (the quick loop skips it)
def test_user_metadata_on_a_single_run(tmp_path):
    log = tmp_path / "one.mcap"
    assert main(["run", str(SPEED_PROTOCOL), "--param", "leg_s=0.5", "--md", "sample=tip-3", "--md",
                 "operator=ada", "-o", str(log), "--quiet", "--plot", str(tmp_path / "p.png")]) == 0
    run = rig.open(log)
    assert run.user == {"sample": "tip-3", "operator": "ada"} and run.params["leg_s"] == 0.5


@pytest.mark.slow  # whole simulated runs (the quick loop skips it)
def test_a_second_campaign_in_one_folder_is_refused(tmp_path):
    out = tmp_path / "c"
    assert main(["run", str(SPEED_PROTOCOL), "--vary", "leg_s=0.5", "--out-dir", str(out), "--quiet"]) == 0
    assert main(["run", str(SPEED_PROTOCOL), "--vary", "leg_s=0.5", "--out-dir", str(out), "--quiet"]) == 2
    assert main(["run", str(SPEED_PROTOCOL), "--out-dir", str(out), "--resume", "--quiet"]) == 0  # all done


@pytest.mark.slow
def test_campaign_interrupted_after_two_runs_and_resumed(tmp_path, rig_process, capsys):
    """3 speeds x 2 repeats; SIGINT once two are done (real-time runs, so the third is under
    way); --resume makes the other four: six logs, none twice, listed and found by parameter."""
    out = tmp_path / "campaign"
    # 0.5 s legs: each real-time run lasts 3 s, long enough to be under way when the signal comes
    args = ["run", str(SPEED_PROTOCOL), "--vary", "speed_um_s=2,4,6", "--vary", "leg_s=0.5", "--repeat", "2"]
    proc = rig_process(*args, "--out-dir", str(out), "--md", "sample=tip-3", "--realtime", "--quiet")
    manifest = out / MANIFEST
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if manifest.exists():
            try:
                runs = json.loads(manifest.read_text())["runs"]
            except ValueError:
                runs = []
            if sum(r["status"] == "done" for r in runs) >= 2:
                break
        assert proc.proc.poll() is None, proc.proc.stderr.read()
        time.sleep(0.05)
    proc.proc.send_signal(signal.SIGINT)
    code, err = proc.finish()
    assert code == 130, err
    assert "--resume" in err
    booked = json.loads(manifest.read_text())["runs"]
    assert sum(r["status"] == "done" for r in booked) == 2
    assert len(list(out.glob("*.mcap"))) == 2
    # the run cut short is kept aside if it had begun recording (a run stopped before that leaves nothing)
    assert len(list(out.glob("*.mcap.partial"))) <= 1

    assert main(["run", str(SPEED_PROTOCOL), "--out-dir", str(out), "--resume", "--quiet"]) == 0
    logs = sorted(out.glob("*.mcap"))
    assert len(logs) == 6
    runs = [rig.open(p) for p in logs]
    assert Counter(r.params["speed_um_s"] for r in runs) == {2.0: 2, 4.0: 2, 6.0: 2}
    assert sorted(r.metadata["campaign"]["run"] for r in runs) == [1, 2, 3, 4, 5, 6]  # none twice
    assert all(r.user == {"sample": "tip-3"} for r in runs)

    capsys.readouterr()
    assert main(["runs", str(out), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["runs"]
    assert len(listed) == 6 and all(r["status"] == "ok" and r["rmse"]["b1"] > 0 for r in listed)
    assert all(set(r["varied"]) == {"speed_um_s", "leg_s"} for r in listed)
    assert main(["runs", str(out), "--where", "speed_um_s=4", "--json"]) == 0
    found = json.loads(capsys.readouterr().out)["runs"]
    assert len(found) == 2 and {r["params"]["speed_um_s"] for r in found} == {4.0}
