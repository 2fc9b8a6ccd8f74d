"""The catalogue attacked through its index and its logs: an index that is a link or another
program's database is never written, the row key is the path, bad entries are re-read, verdicts
read as `rig info` reads them, and nothing from a log reaches the terminal raw."""
from __future__ import annotations

import json
import sqlite3

import pytest

import rig
from tests.helpers.api_logs import synthetic_log
from rig.cli.main import main
from rig.offline.catalogue import INDEX_NAME, Catalogue, select_logs
from tests.helpers.tree_state import tree

GOOD = {"trustworthy": True, "reasons": [], "stats": {}}
BAD = {"trustworthy": False, "reasons": [{"code": "no_lock", "text": "tracking lost in 30% of frames"}], "stats": {}}


@pytest.fixture
def folder(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    synthetic_log(runs / "good.mcap", verdict=GOOD, user={"sample": "a"})
    synthetic_log(runs / "bad.mcap", verdict=BAD, user={"sample": "b"}, wall_start=1.8e9 + 60)
    synthetic_log(runs / "none.mcap", wall_start=1.8e9 + 120)
    return runs


def listed(capsys, *args) -> list[dict]:
    capsys.readouterr()
    assert main(["runs", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)["runs"]


def test_the_verdict_is_listed_filterable_and_what_rig_info_says(folder, capsys):
    runs = {r["path"].rsplit("/", 1)[-1]: r["verdict"] for r in listed(capsys, str(folder))}
    assert runs == {"good.mcap": "trustworthy", "bad.mcap": "untrustworthy", "none.mcap": None}
    found = listed(capsys, str(folder), "--where", "verdict=trustworthy")
    assert [r["path"].rsplit("/", 1)[-1] for r in found] == ["good.mcap"]
    for name in ("good", "bad"):
        capsys.readouterr()
        assert main(["info", str(folder / f"{name}.mcap")]) == 0
        shown = [line.strip() for line in capsys.readouterr().out.splitlines() if line.strip().startswith("verdict:")]
        assert shown == [f"verdict: {rig.open(folder / f'{name}.mcap').verdict.line()}"]
    assert rig.open(folder / "bad.mcap").verdict.reasons[0].code == "no_lock"
    assert rig.open(folder / "none.mcap").verdict is None


@pytest.mark.parametrize("target", ["missing", "empty", "other-db"])
def test_an_index_that_is_a_link_is_never_written_through(folder, tmp_path, capsys, target):
    victim = tmp_path / "victim.sqlite"
    if target == "empty":
        victim.write_bytes(b"")
    elif target == "other-db":
        with sqlite3.connect(victim) as db:
            db.execute("CREATE TABLE logs (x TEXT)")
            db.execute("INSERT INTO logs VALUES ('theirs')")
            db.execute("PRAGMA user_version = 7")
        db.close()
    (folder / INDEX_NAME).symlink_to(victim)
    before = tree(tmp_path)
    assert len(listed(capsys, str(folder))) == 3
    assert tree(tmp_path) == before


def test_another_programs_database_is_left_as_it_is_and_said(folder, capsys):
    with sqlite3.connect(folder / INDEX_NAME) as db:
        db.execute("CREATE TABLE logs (x TEXT)")
        db.execute("PRAGMA user_version = 7")
    db.close()
    before = tree(folder)
    capsys.readouterr()
    assert main(["runs", str(folder)]) == 0
    assert "a database rig did not make; left as it is" in capsys.readouterr().err
    assert tree(folder) == before


def test_a_link_index_is_said_on_stderr(folder, tmp_path, capsys):
    (folder / INDEX_NAME).symlink_to(tmp_path / "nowhere")
    capsys.readouterr()
    assert main(["runs", str(folder)]) == 0
    assert "not a regular file; the index is kept in memory" in capsys.readouterr().err
    assert not (tmp_path / "nowhere").exists()


def _rewrite_entries(folder, change) -> None:
    with sqlite3.connect(folder / INDEX_NAME) as db:
        for path, text in db.execute("SELECT path, entry FROM logs").fetchall():
            entry = json.loads(text)
            change(entry)
            db.execute("UPDATE logs SET entry = ? WHERE path = ?", (json.dumps(entry), path))
    db.close()


def test_the_row_key_is_the_path_never_the_stored_one(folder, tmp_path):
    outside = tmp_path / "outside.mcap"
    synthetic_log(outside, verdict=GOOD)
    with Catalogue(folder) as c:
        c.refresh()
    _rewrite_entries(folder, lambda e: e.update(path="../outside.mcap"))
    chosen = select_logs([str(folder)], ["verdict=trustworthy"])
    assert chosen == [folder / "good.mcap"]


@pytest.mark.parametrize("change", [lambda e: e.update(evil=1), lambda e: e.update(frames="many"),
                                    lambda e: e.update(verdict="perfect"), lambda e: e.clear(),
                                    lambda e: e.update(params=[1, 2])])
def test_a_bad_entry_is_dropped_and_its_log_read_again(folder, capsys, change):
    with Catalogue(folder) as c:
        c.refresh()
    _rewrite_entries(folder, change)
    runs = listed(capsys, str(folder))
    assert len(runs) == 3 and {r["verdict"] for r in runs} == {"trustworthy", "untrustworthy", None}
    with Catalogue(folder) as c:
        assert c.refresh().read == 0  # the re-read entries were stored again


def test_an_empty_folder_leaves_no_index(tmp_path, capsys):
    assert listed(capsys, str(tmp_path)) == []
    assert list(tmp_path.iterdir()) == []


def test_log_strings_are_escaped_in_the_listing(tmp_path, capsys):
    hostile = "\x1b]52;c;ZXZpbA==\x07\x1b[2J\rfake"
    synthetic_log(tmp_path / "x.mcap", user={"sample": hostile}, protocol=f"name{hostile}", verdict=GOOD,
                  params={f"k{hostile}": 1.0})
    capsys.readouterr()
    assert main(["runs", str(tmp_path)]) == 0
    out = capsys.readouterr()
    for stream in (out.out, out.err):
        assert "\x1b" not in stream and "\r" not in stream and "\x07" not in stream
    assert "fake" in out.out
