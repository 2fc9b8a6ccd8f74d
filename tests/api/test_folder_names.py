"""Folder tables name runs by their path in the folder given: one file name in two subfolders
stays two runs, in the text table and in the CSV's log column."""
from __future__ import annotations

import csv

from api_logs import synthetic_log
from rig.cli.main import main
from rig.core.files import relative_names


def test_two_logs_of_one_name_in_two_subfolders_are_told_apart(tmp_path, capsys):
    runs = tmp_path / "runs"
    for sub, speed in (("speeds", 4.0), ("rt", 8.0)):
        (runs / sub).mkdir(parents=True)
        synthetic_log(runs / sub / "run_001.mcap", speed_px_s=speed, params={"speed_um_s": 4})
    table = tmp_path / "t.csv"
    main(["analyze", str(runs), "--where", "speed_um_s=4", "--csv", str(table), "--quiet"])
    printed = capsys.readouterr().out
    assert "rt/run_001.mcap" in printed and "speeds/run_001.mcap" in printed
    logs = [row["log"] for row in csv.DictReader(table.open())]
    assert sorted(set(logs)) == ["rt/run_001.mcap", "speeds/run_001.mcap"]
    main(["sweep", str(runs), "--set", "tau_p=0.05,0.1", "--csv", str(table), "--quiet", "--overwrite"])
    logs = [row["log"] for row in csv.DictReader(table.open())]
    assert sorted(set(logs)) == ["rt/run_001.mcap", "speeds/run_001.mcap"]


def test_names_are_relative_to_the_shared_folder(tmp_path):
    a, b = tmp_path / "x" / "one.mcap", tmp_path / "x" / "sub" / "two.mcap"
    assert relative_names([a, b]) == {a: "one.mcap", b: "sub/two.mcap"}
    assert relative_names([a]) == {a: "one.mcap"}
