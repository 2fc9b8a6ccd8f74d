"""Several logs, sweeps, and where the work runs: inline, a process pool, a Dask cluster."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from rig.offline.analysis import AnalysisOptions, estimate, prepare
from rig.cli.main import main
from rig.core.assignments import parse_grid, parse_variant


def _json(capsys, argv: list[str], code: int = 0) -> dict:
    capsys.readouterr()
    assert main(argv) == code
    return json.loads(capsys.readouterr().out)


def test_analyze_a_folder_prints_one_table(run_logs, capsys):
    capsys.readouterr()
    assert main(["analyze", str(run_logs), "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "nanocube_circle.mcap" in out and "nanocube_translation_x.mcap" in out
    rows = {line.split()[0] + " " + line.split()[4]: line for line in out.splitlines()[2:] if line.strip()}
    assert {"nanocube_circle.mcap omega", "nanocube_translation_x.mcap b1",
            "nanocube_translation_x.mcap b2"} <= set(rows)


def test_batch_rows_equal_single_log_analysis(run_logs, capsys):
    runs = _json(capsys, ["analyze", str(run_logs), "--json", "--jobs", "1"])["runs"]
    for run in runs:
        single = _json(capsys, ["analyze", run["path"], "--json"])
        assert single["metrics"] == run["metrics"] and single["settings"] == run["settings"]


def test_an_unreadable_log_fails_its_row_not_the_batch(run_logs, tmp_path, capsys):
    bad = tmp_path / "not_a_log.mcap"
    bad.write_bytes(b"hello")
    capsys.readouterr()
    code = main(["analyze", str(run_logs / "nanocube_circle.mcap"), str(bad), "--jobs", "1"])
    out = capsys.readouterr().out
    assert code == 2  # bad input, but the good log was still analysed
    assert "nanocube_circle.mcap" in out and "omega" in out
    assert "not_a_log.mcap: failed:" in out and "not an MCAP file" in out


def test_plot_and_out_take_one_log(run_logs, capsys):
    capsys.readouterr()
    assert main(["analyze", str(run_logs), "--plot", "x.png"]) == 2
    assert "take one log" in capsys.readouterr().err


def test_sweep_runs_the_whole_grid_and_matches_analyze(run_logs, capsys):
    log = str(run_logs / "nanocube_translation_x.mcap")
    runs = _json(capsys, ["sweep", log, "--set", "tau_p=0.01,0.1", "--set", "M=40,80", "--json", "--jobs", "1"])["runs"]
    assert [r["overrides"] for r in runs] == [{"tau_p": "0.01", "M": "40"}, {"tau_p": "0.01", "M": "80"},
                                              {"tau_p": "0.1", "M": "40"}, {"tau_p": "0.1", "M": "80"}]
    assert [r["settings"]["tau_p"] for r in runs] == [0.01, 0.01, 0.1, 0.1]
    one = _json(capsys, ["analyze", log, "--set", "tau_p=0.01", "--set", "M=80", "--json"])
    assert runs[1]["metrics"] == one["metrics"]
    # the heavier output filter is smoother on the constant segments (the trade-off a sweep shows)
    assert runs[2]["metrics"]["b1"]["rmse"] < runs[0]["metrics"]["b1"]["rmse"]


def test_the_issues_sweep_line_runs_as_written(run_logs, capsys):
    """`rig sweep LOG... --set tau_p=0.01,0.03,0.1 --set gain=20,40`: gain is the SMO's M, in a pool."""
    log = str(run_logs / "nanocube_circle.mcap")
    # gains of 20 and 40 px/s are below the circle's 63 px/s: every run's verdict says so, exit 3
    runs = _json(capsys, ["sweep", log, "--set", "tau_p=0.01,0.03,0.1", "--set", "gain=20,40", "--json",
                          "--jobs", "2"], code=3)["runs"]
    assert all(r["verdict"]["reasons"][0]["code"] == "sliding_lost" for r in runs)
    assert [(r["overrides"]["tau_p"], r["overrides"]["gain"]) for r in runs] == [
        (tp, g) for tp in ("0.01", "0.03", "0.1") for g in ("20", "40")]
    assert [r["settings"]["M"] for r in runs] == [20.0, 40.0] * 3
    same = _json(capsys, ["analyze", log, "--set", "tau_p=0.03", "--set", "M=40", "--json"], code=3)
    assert runs[3]["metrics"] == same["metrics"]


def test_pool_workers_run_this_rig_even_beside_a_folder_named_rig(run_logs, tmp_path):
    """Python 3.11's fork server puts the working directory first on its path: a rig/ folder
    there must not replace the rig the command runs (rig.offline.executors._ensure_fork_server)."""
    import subprocess
    import sys

    shadow = tmp_path / "rig"
    shadow.mkdir()
    (shadow / "__init__.py").write_text("raise ImportError('the rig/ folder in the working directory')\n")
    import os

    script = Path(sys.executable).with_name("rig")  # the console script: its path starts at bin/, not here
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONSAFEPATH", "PYTHONPATH")}
    result = subprocess.run([str(script), "sweep", str(run_logs / "nanocube_circle.mcap"), "--set", "tau_p=0.05,0.1",
                             "--jobs", "2", "--quiet", "--json"],
                            cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 0, result.stderr
    assert len(json.loads(result.stdout)["runs"]) == 2


def test_sweep_text_table_and_csv(run_logs, tmp_path, capsys):
    csv_path = tmp_path / "sweep.csv"
    capsys.readouterr()
    assert main(["sweep", str(run_logs), "--set", "tau_p=0.02,0.05", "--csv", str(csv_path), "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[0].split()
    assert header[:4] == ["log", "estimator", "model", "tau_p"]
    lines = csv_path.read_text().splitlines()
    assert lines[0].startswith("log,estimator,model,tau_p,frames,param,unit,rmse")
    assert len(lines) == 1 + 2 * (1 + 2)  # two values x (circle omega + translation b1, b2)


@pytest.mark.parametrize("bad", ["tau_p", "tau_p=", "=1,2"])
def test_sweep_rejects_malformed_grids(bad, run_logs, capsys):
    capsys.readouterr()
    assert main(["sweep", str(run_logs), "--set", bad]) == 2
    assert "--set" in capsys.readouterr().err


def test_grid_and_variant_parsing():
    assert parse_grid(["a=1,2", "b=x"]) == [{"a": "1", "b": "x"}, {"a": "2", "b": "x"}]
    assert parse_grid([]) == [{}]  # one point: the settings as they are
    assert parse_variant("smo:D=100:tau_p=0.05") == ("smo", {"D": "100", "tau_p": "0.05"})
    assert parse_variant("kalman") == ("kalman", {})


def test_process_pool_gives_the_inline_numbers(run_logs, capsys):
    argv = ["sweep", str(run_logs), "--set", "tau_p=0.01,0.03,0.1", "--json"]
    inline = _json(capsys, argv + ["--jobs", "1"])
    pooled = _json(capsys, argv + ["--jobs", "2"])
    assert pooled == inline


def test_one_log_many_variants_splits_over_workers(run_logs, capsys):
    argv = ["sweep", str(run_logs / "nanocube_circle.mcap"), "--set", "tau_p=0.01,0.02,0.05,0.1", "--json"]
    assert _json(capsys, argv + ["--jobs", "2"]) == _json(capsys, argv + ["--jobs", "1"])


def test_dask_cluster_gives_the_same_numbers(run_logs, capsys):
    distributed = pytest.importorskip("distributed")
    argv = ["sweep", str(run_logs), "--set", "tau_p=0.03,0.1", "--json"]
    local = _json(capsys, argv + ["--jobs", "2"])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        remote = _json(capsys, argv + ["--scheduler", cluster.scheduler_address])
    assert remote == local


def test_an_unreachable_scheduler_is_a_clear_error(run_logs, capsys):
    capsys.readouterr()
    assert main(["analyze", str(run_logs), "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1",
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "Dask scheduler at tcp://127.0.0.1:9" in err and "Traceback" not in err


def test_compare_prints_the_line_up_and_the_matched_lag_table(run_logs, tmp_path, capsys):
    png = tmp_path / "tradeoff.png"
    capsys.readouterr()
    assert main(["compare", str(run_logs / "nanocube_circle.mcap"), "--plot", str(png), "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    assert "best RMSE within a lag budget" in out and png.stat().st_size > 10_000
    table = out.split("best RMSE within a lag budget")[1].splitlines()
    assert table[1].split()[4:] == ["smo", "smo:D=100", "stsmo", "kalman", "fdls"]
    # each estimator's own setting is in its sweep: no budget at or over its lag finds worse
    lineup = {tuple(line.split()[:2]): line.split() for line in out.splitlines()
              if line.split()[:1] and line.split()[0] in ("smo", "kalman", "stsmo", "fdls")}
    names = table[1].split()[4:]
    checked = 0
    for row in table[3:]:
        parts = row.split(None, 2)
        if len(parts) < 3 or not re.fullmatch(r"[\d.]+", parts[1]):  # the table ended
            break
        param, budget, rest = parts
        cells = re.findall(r"(\S+)(?:\s+\([^)]*\))?", rest)
        for name, cell in zip(names, cells):
            own = lineup.get((name, param))
            if own is None or own[6] == "-" or cell == "-" or float(budget) + 0.5 < float(own[6]):
                continue
            assert float(cell) <= float(own[2]) * (1 + 1e-3), (name, param, budget, cell, own)
            checked += 1
    assert checked >= 5


def test_compare_jobs_do_not_change_the_numbers(run_logs, capsys):
    argv = ["compare", str(run_logs / "nanocube_translation_x.mcap"), "--json"]
    assert _json(capsys, argv + ["--jobs", "1"]) == _json(capsys, argv + ["--jobs", "2"])


def test_prepare_once_estimate_many_is_what_analyze_does(run_logs):
    prepared = prepare(run_logs / "nanocube_circle.mcap", AnalysisOptions())
    a = estimate(prepared, "kalman", {"q": "0.01"})
    b = estimate(prepared, "kalman", {"q": 0.01})
    assert a.settings["q"] == b.settings["q"] == 0.01
    assert (a.estimated == b.estimated).all()


def descendants(pid: int) -> list[str]:
    import subprocess

    found, todo = [], [str(pid)]
    while todo:
        kids = subprocess.run(["pgrep", "-P", todo.pop()], capture_output=True, text=True).stdout.split()
        found += kids
        todo += kids
    return found


def test_sigterm_during_a_pooled_batch_stops_the_workers_and_exits_130(run_logs, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    batch = tmp_path / "batch"
    batch.mkdir()
    for i in range(80):  # ~15 s of work on 2 cores: still running, not finishing, when the signal comes
        os.link(run_logs / "nanocube_circle.mcap", batch / f"run{i}.mcap")
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "sweep", str(batch), "--set", "tau_p=0.01,0.1",
                             "--jobs", "2", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            process_group=0)
    try:
        # the pool is up and working: resource tracker, fork server, worker (its preload takes
        # seconds on a busy machine; waiting is not what is tested)
        deadline = time.monotonic() + 60.0
        while len(children := descendants(proc.pid)) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(0.5)
        assert len(children) >= 3, children
        assert proc.poll() is None, "the batch ended before it could be interrupted"
        start = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:  # a failed check must not leave an 80-log batch running beside the rest of the suite
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    assert time.monotonic() - start < 5.0
    time.sleep(0.5)
    alive = [c for c in children if os.path.exists(f"/proc/{c}")
             and "zombie" not in open(f"/proc/{c}/status").read().lower()]
    assert not alive, f"worker processes left running: {alive}"


def test_a_malformed_scheduler_address_is_a_usage_error_at_once(run_logs, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["analyze", str(run_logs), "--scheduler", "garbage"])
    assert exit_.value.code == 2
    assert "expected tcp://HOST:PORT" in capsys.readouterr().err


def test_compare_of_a_folder_of_several_logs_says_it_takes_one(run_logs, capsys):
    assert main(["compare", str(run_logs)]) == 2
    assert "rig compare takes one log" in capsys.readouterr().err


@pytest.mark.parametrize("lineup, words", [(",", "name at least one estimator"),
                                           ("smo:tau_p=1,2", "'2' is not an estimator name")])
def test_a_malformed_line_up_is_bad_input(run_logs, capsys, lineup, words):
    assert main(["compare", str(run_logs / "nanocube_circle.mcap"), "--estimators", lineup]) == 2
    assert words in capsys.readouterr().err


def test_compare_gives_each_estimator_its_verdict(run_logs, capsys):
    capsys.readouterr()
    assert main(["compare", str(run_logs / "nanocube_circle.mcap"), "--estimators", "smo,smo:M=30",
                 "--jobs", "1"]) == 0  # the gain below the marks' speed: that variant is not trustworthy,
    # its row says so, and the comparison stands on the trustworthy one (exit 3 only when none is)
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split()[-1] for line in out.splitlines() if line.startswith("smo")}
    assert rows["smo"] == "trustworthy" and rows["smo:M=30"] == "sliding_lost", out

