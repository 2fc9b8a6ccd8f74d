"""A campaign's result: runs grouped by the varied parameters (RMSE mean and spread over repeats,
lag, verdicts), as a table, CSV, JSON, PNG and one HTML page; progress and run lines apart."""
from __future__ import annotations

import csv
import io
import json
import os
import pty
import re
import subprocess
import sys
import time
from html.parser import HTMLParser

import numpy as np
import pytest

from tests.helpers.api_logs import ROOT, SPEED_PROTOCOL
from rig.cli.main import main
from rig.offline.catalogue import Entry
from rig.offline.folder_summary import csv_text, summarize, table_rows


def _entry(path, speed, repeat, b1, lag=0.05, verdict="trustworthy", varied=("speed_um_s",)):
    return Entry(path, "ok", params={"speed_um_s": speed, "leg_s": 2.0}, varied=list(varied),
                 campaign={"repeat": repeat}, verdict=verdict, rmse={"b1": b1, "b2": b1 / 10},
                 lag_s={"b1": lag})


def test_groups_are_the_grid_points_with_mean_and_sample_spread():
    entries = [_entry(f"r{s}_{r}.mcap", s, r, b1) for s, r, b1 in
               [(6.0, 1, 0.6), (2.0, 1, 0.2), (4.0, 1, 0.4), (2.0, 2, 0.3), (4.0, 2, 0.5), (6.0, 2, 0.9)]]
    entries.append(Entry("broken.mcap", "unreadable", "bad magic"))
    entries[0].verdict = "untrustworthy"
    summary = summarize(entries)
    assert summary.varied == ["speed_um_s"] and summary.params == ["b1", "b2"]
    assert [g.values["speed_um_s"] for g in summary.groups] == [2.0, 4.0, 6.0]  # numeric order
    mean, spread = summary.groups[2].rmse("b1")
    assert mean == pytest.approx(0.75) and spread == pytest.approx(np.std([0.6, 0.9], ddof=1))
    assert summary.groups[2].verdicts == {"trustworthy": 1, "untrustworthy": 1}
    assert [r.path for r in summary.unreadable] == ["broken.mcap"]
    rows = table_rows(summary)
    assert rows[0][:4] == ["speed_um_s", "runs", "b1 RMSE (px/s)", "b1 lag (ms)"]
    assert rows[1][:4] == ["2", "2", "0.25 +- 0.071", "50.0"]
    table = list(csv.DictReader(io.StringIO(csv_text(summary))))
    assert float(table[1]["b1_rmse_px_s_mean"]) == pytest.approx(0.45)
    assert float(table[1]["b1_rmse_px_s_spread"]) == pytest.approx(np.std([0.4, 0.5], ddof=1))
    assert table[1]["logs"] == "r4.0_1.mcap r4.0_2.mcap"


def test_a_folder_of_runs_from_no_campaign_varies_what_differs():
    entries = [_entry(f"{s}.mcap", s, 1, 0.1 * s, varied=()) for s in (2.0, 4.0)]
    summary = summarize(entries)
    assert summary.varied == ["speed_um_s"] and len(summary.groups) == 2
    one = summarize(entries[:1])  # nothing differs: one group, no plot axis
    assert one.varied == [] and len(one.groups) == 1 and table_rows(one)[1][0] == "1"


def test_csv_and_plot_belong_to_the_summary(tmp_path, capsys):
    assert main(["runs", str(tmp_path), "--csv", str(tmp_path / "s.csv")]) == 2
    assert "add --summary" in capsys.readouterr().err


class Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.hrefs: list[str] = []
        self.images = 0

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "a":
            self.hrefs.append(attrs["href"])
        if tag == "img" and attrs.get("src", "").startswith("data:image/png;base64,"):
            self.images += 1


@pytest.mark.slow
def test_campaign_of_three_speeds_twice_ends_with_its_summary(tmp_path, capsys):
    """Over the simulated stage: the table at the end matches each run's own RMSE (from `rig runs
    --json`), the CSV and PNG are written, `rig report DIR` links every run's report."""
    out = tmp_path / "c"
    assert main(["run", str(SPEED_PROTOCOL), "--vary", "speed_um_s=2,4,6", "--vary", "leg_s=0.5",
                 "--repeat", "2", "--out-dir", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert re.search(r"^speed_um_s\s+leg_s\s+runs\s+b1 RMSE \(px/s\)", printed, re.M)
    assert main(["runs", str(out), "--json", "--quiet"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    by_speed: dict[str, list[float]] = {}
    for r in runs:
        by_speed.setdefault(r["params"]["speed_um_s"], []).append(r["rmse"]["b1"])
    table = list(csv.DictReader((out / "summary.csv").open()))
    assert [float(row["speed_um_s"]) for row in table] == [2.0, 4.0, 6.0]
    for row in table:
        rmses = by_speed[float(row["speed_um_s"])]
        assert row["runs"] == "2" and float(row["b1_rmse_px_s_mean"]) == pytest.approx(np.mean(rmses), rel=1e-12)
        assert float(row["b1_rmse_px_s_spread"]) == pytest.approx(np.std(rmses, ddof=1), rel=1e-9)
        assert 0.0 < float(row["b1_lag_s_mean"]) < 0.5
    assert (out / "summary.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    assert main(["runs", str(out), "--summary", "--json", "--quiet"]) == 0
    groups = json.loads(capsys.readouterr().out)["groups"]
    assert [g["values"]["speed_um_s"] for g in groups] == [2.0, 4.0, 6.0]
    assert all(len(g["runs"]) == 2 for g in groups)
    for g in groups:  # every run's logged verdict read back as a word
        assert set(g["verdicts"]) <= {"trustworthy", "untrustworthy"} and sum(g["verdicts"].values()) == 2

    assert main(["report", str(out), "--quiet"]) == 0
    page = Links()
    page.feed((out / "summary.html").read_text())
    assert len(page.hrefs) == 6 and page.images == 1
    for href in page.hrefs:
        assert (out / href).exists() and "<h1>" in (out / href).read_text()[:20000]


@pytest.mark.slow
def test_progress_bar_and_run_lines_never_share_a_line(tmp_path):
    """On a terminal (a pty), each finished run's line starts a line of its own after the bar."""
    main_fd, child_fd = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", str(SPEED_PROTOCOL), "--vary", "leg_s=0.5,0.6",
                             "--out-dir", str(tmp_path / "c")], stdin=child_fd, stdout=child_fd, stderr=child_fd, cwd=ROOT,
                            env={**os.environ, "COLUMNS": "100"}, close_fds=True)
    os.close(child_fd)
    chunks = []
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        try:
            data = os.read(main_fd, 65536)
        except OSError:  # the child closed its end
            break
        if not data:
            break
        chunks.append(data)
    os.close(main_fd)
    assert proc.wait(30) == 0
    text = b"".join(chunks).decode(errors="replace")
    lines = text.replace("\r\n", "\n").split("\n")  # the pty turns each newline into CR LF
    run_lines = [line.split("\r")[-1] for line in lines if "repeat 1:" in line]
    assert len(run_lines) == 2, text
    for line in run_lines:
        assert line.startswith("run ") and "[" not in line and "%" not in line, line
