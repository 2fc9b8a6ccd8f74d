"""rig runs: the catalogue of a folder, its SQLite index kept in step with the logs, filters."""
from __future__ import annotations

import json
import os
import sqlite3

import pytest

import rig
from tests.helpers.api_logs import synthetic_log
from rig.cli.main import main
from rig.offline.catalogue import INDEX_NAME, Catalogue, select


@pytest.fixture
def folder(tmp_path):
    """Four synthetic runs (two samples, two speeds, a day apart), one cut short, one not MCAP."""
    day = 86400.0
    for i, (sample, speed) in enumerate([("tip-3", 4.0), ("tip-3", 8.0), ("tip-4", 4.0), ("tip-4", 8.0)]):
        synthetic_log(tmp_path / f"run{i}.mcap", speed_px_s=2 * speed, user={"sample": sample},
                      params={"speed_um_s": speed}, wall_start=1.8e9 + i * day, seed=i)
    sub = tmp_path / "sub"
    sub.mkdir()
    whole = (tmp_path / "run0.mcap").read_bytes()
    (sub / "cut.mcap").write_bytes(whole[: len(whole) // 2])
    (sub / "junk.mcap").write_bytes(b"not a log at all")
    return tmp_path


def _listed(capsys, *args) -> list[dict]:
    capsys.readouterr()
    assert main(["runs", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)["runs"]


def test_lists_every_log_with_damaged_and_unreadable_ones(folder, capsys):
    runs = _listed(capsys, str(folder))
    by_name = {os.path.basename(r["path"]): r for r in runs}
    assert set(by_name) == {"run0.mcap", "run1.mcap", "run2.mcap", "run3.mcap", "cut.mcap", "junk.mcap"}
    assert by_name["junk.mcap"]["status"] == "unreadable" and by_name["junk.mcap"]["note"]
    assert by_name["cut.mcap"]["status"] == "damaged"
    good = by_name["run1.mcap"]
    assert good["status"] == "ok" and good["params"] == {"speed_um_s": 8.0} and good["user"] == {"sample": "tip-3"}
    assert good["protocol"] == "synthetic" and good["rmse"]["b1"] == pytest.approx(0.01, rel=0.5)
    assert (folder / INDEX_NAME).exists()
    capsys.readouterr()
    assert main(["runs", str(folder)]) == 0  # the text table too
    text = capsys.readouterr().out
    assert "speed_um_s=8" in text and "sample=tip-3" in text and "unreadable" in text


def test_where_since_and_sort(folder, capsys):
    found = _listed(capsys, str(folder), "--where", "sample=tip-3")  # the cut copy of run0 says tip-3 too
    assert [os.path.basename(r["path"]) for r in found] == ["run0.mcap", "cut.mcap", "run1.mcap"]
    both = _listed(capsys, str(folder), "--where", "sample=tip-4", "--where", "speed_um_s=4")
    assert [os.path.basename(r["path"]) for r in both] == ["run2.mcap"]
    either = _listed(capsys, str(folder), "--where", "sample=tip-3|tip-4", "--where", "status=ok")
    assert len(either) == 4
    since = (rig.open(folder / "run2.mcap").wall_start.astimezone().replace(tzinfo=None))
    later = _listed(capsys, str(folder), "--since", since.isoformat(timespec="seconds"), "--where", "status=ok")
    assert [os.path.basename(r["path"]) for r in later] == ["run2.mcap", "run3.mcap"]
    ordered = _listed(capsys, str(folder), "--where", "status=ok", "--sort=-speed_um_s")
    assert [r["params"]["speed_um_s"] for r in ordered] == [8.0, 8.0, 4.0, 4.0]
    assert main(["runs", str(folder), "--since", "yesterday"]) == 2


def test_index_is_reused_refreshed_and_rebuilt(folder):
    with Catalogue(folder) as c:
        first = c.refresh()
        assert first.read == 6 and first.reused == 0
        again = c.refresh()
        assert again.read == 0 and again.reused == 6
    synthetic_log(folder / "run0.mcap", speed_px_s=100.0, user={"sample": "tip-9"})  # rewritten: stale
    (folder / "run3.mcap").unlink()
    synthetic_log(folder / "new.mcap", user={"sample": "new"})
    with Catalogue(folder) as c:
        stats = c.refresh()
        assert (stats.read, stats.dropped) == (2, 1)
        samples = {e.path: e.user.get("sample") for e in c.entries()}
    assert samples["run0.mcap"] == "tip-9" and samples["new.mcap"] == "new" and "run3.mcap" not in samples
    (folder / INDEX_NAME).write_bytes(b"this is not sqlite" * 100)  # a damaged index is made anew
    with Catalogue(folder) as c:
        assert c.refresh().read == 6
    with sqlite3.connect(folder / INDEX_NAME) as db:
        assert db.execute("SELECT count(*) FROM logs").fetchone()[0] == 6


def test_python_runs_and_select(folder):
    df = rig.runs(folder, where={"sample": "tip-4"})
    assert list(df["params.speed_um_s"]) == [4.0, 8.0] and (df["status"] == "ok").all()
    with Catalogue(folder) as c:
        c.refresh()
        assert len(select(c.entries(), ["rmse.b1=-1"])) == 0


def test_analyze_a_folder_through_the_filters(folder, capsys):
    capsys.readouterr()
    # the synthetic logs' two blank frames hold nothing to track: analysed, and judged untrustworthy (3)
    assert main(["analyze", str(folder), "--where", "sample=tip-4", "--json", "--quiet", "--jobs", "1"]) == 3
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert all(r["verdict"]["reasons"][0]["code"] == "no_lock" for r in runs)
    assert sorted(os.path.basename(r["path"]) for r in runs) == ["run2.mcap", "run3.mcap"]
    assert main(["analyze", str(folder), "--where", "sample=nobody", "--quiet"]) == 2
