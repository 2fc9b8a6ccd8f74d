"""Folder tables name runs by their path in the folder given: one file name in two subfolders
stays two runs, in the text table and in the CSV's log column."""
from __future__ import annotations

import csv

from tests.helpers.api_logs import synthetic_log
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


def test_ctrl_c_over_a_folder_keeps_the_finished_logs_results(tmp_path, capsys, monkeypatch):
    """Interrupted once two of three logs are done (inline, --jobs 1): exit 130, and the two are
    printed and written as a partial table, marked interrupted."""
    from rig.cli.analyze import BatchProgress

    for k in range(3):
        synthetic_log(tmp_path / f"run_{k}.mcap", speed_px_s=4.0 + k)
    real = BatchProgress.task_done

    def interrupting(self, *a, **k):
        real(self, *a, **k)
        if self.logs_done == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(BatchProgress, "task_done", interrupting)
    table = tmp_path / "partial.csv"
    assert main(["analyze", str(tmp_path), "--jobs", "1", "--csv", str(table), "--quiet"]) == 130
    captured = capsys.readouterr()
    assert "interrupted: 2 of 3 logs finished" in captured.err
    assert "run_0.mcap" in captured.out and "run_1.mcap" in captured.out and "run_2.mcap" not in captured.out
    logs = {row["log"] for row in csv.DictReader(table.open())}
    assert logs == {"run_0.mcap", "run_1.mcap"}


def test_rig_info_full_shows_metadata_whole(tmp_path, capsys):
    log = synthetic_log(tmp_path / "one.mcap", user={"note": "x" * 300})
    assert main(["info", str(log)]) == 0
    cut = [line for line in capsys.readouterr().out.splitlines() if line.startswith("  [user]")]
    assert cut[0].endswith("... (--full for all)") and "x" * 300 not in cut[0]
    assert main(["info", str(log), "--full"]) == 0
    whole = [line for line in capsys.readouterr().out.splitlines() if line.startswith("  [user]")]
    assert "x" * 300 in whole[0]
