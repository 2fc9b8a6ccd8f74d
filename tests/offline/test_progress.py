"""Progress of long analyses: a bar with frames, logs and an ETA on a terminal; silent for scripts."""
from __future__ import annotations

import io

from rig.cli.common import Progress
from rig.cli.main import main
from rig.log.reader import LogReader


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_eta_from_the_rate_so_far(monkeypatch):
    now = [100.0]
    monkeypatch.setattr("rig.cli.common.time.monotonic", lambda: now[0])
    out = Terminal()
    bar = Progress("analyze", stream=out)
    bar(0.0, None, "0 frames, 0/4 logs")  # the first report: the rate's origin
    now[0] += 10.0
    bar(0.25, None, "300 frames, 0/4 logs")
    line = out.getvalue()
    assert "25.0%" in line and "ETA   30 s" in line and "300 frames, 0/4 logs" in line
    now[0] += 30.0
    bar(1.0, None, "")
    assert "40.0 s" in out.getvalue().split("\r")[-1]  # done: the time it took


def test_no_eta_before_there_is_a_rate(monkeypatch):
    out = Terminal()
    Progress("x", stream=out)(0.01, None, "")
    assert "ETA" not in out.getvalue()


def test_progress_is_off_when_not_a_terminal_or_quiet():
    assert not Progress("x", stream=io.StringIO()).enabled
    assert not Progress("x", stream=Terminal(), enabled=False).enabled


def test_batch_progress_on_a_terminal_and_quiet(run_logs, capsys, monkeypatch):
    terminal = Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    assert main(["analyze", str(run_logs), "--jobs", "1"]) == 0
    shown = terminal.getvalue()
    assert "analyze [" in shown and "2/2 logs" in shown and "670 frames" in shown
    terminal.seek(0), terminal.truncate()
    assert main(["analyze", str(run_logs), "--jobs", "1", "--quiet"]) == 0
    assert terminal.getvalue() == ""


def test_pool_workers_report_frames_while_they_work(run_logs, capsys, monkeypatch, tmp_path):
    import os

    batch = tmp_path / "batch"
    batch.mkdir()
    for i in range(2):
        os.link(run_logs / "nanocube_circle.mcap", batch / f"run{i}.mcap")
    terminal = Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    assert main(["analyze", str(batch), "--jobs", "2"]) == 0
    shown = [part for part in terminal.getvalue().split("\r") if "analyze [" in part]
    counts = [int(part.split(" frames")[0].split()[-1]) for part in shown]
    assert counts[-1] == 2 * 297 and "2/2 logs" in shown[-1]
    # a worker reports its first frames at once, then once a second: seen before any log is done
    assert any(0 < c < 2 * 297 and "0/2 logs" in p for c, p in zip(counts, shown)), shown


LONG_CIRCLE = """
import math
from rig.profiles import circle, circle_start, dwell
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um

CENTRE = um(50, 50, 50)
PROTOCOL = Protocol(name="long_circle", start=circle_start(CENTRE, um(10), phase=0.0),
                    profile=circle(um(10), math.pi, revolutions=20, spin_up=0.5) + dwell(0.5),
                    capture=Capture(scene="marks", look_at=CENTRE[:2]),
                    estimator=EstimatorSpec("smo", model="rotation"))
"""


def test_dask_workers_report_frames_while_they_work(run_logs, capsys, monkeypatch, tmp_path):
    """Through a queue on the scheduler: the bar moves before a log is done, as with the pool."""
    import os

    import pytest

    distributed = pytest.importorskip("distributed")
    # logs long enough (1200 frames) that a report through the scheduler comes before either is done
    protocol = tmp_path / "long_circle.py"
    protocol.write_text(LONG_CIRCLE)
    assert main(["run", str(protocol), "--out", str(tmp_path / "long.mcap"), "--quiet"]) == 0
    with LogReader(tmp_path / "long.mcap") as reader:
        frames = sum(1 for _ in reader.messages("/estimate"))
    batch = tmp_path / "batch"
    batch.mkdir()
    for i in range(2):
        os.link(tmp_path / "long.mcap", batch / f"run{i}.mcap")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        terminal = Terminal()
        monkeypatch.setattr("sys.stderr", terminal)
        assert main(["analyze", str(batch), "--scheduler", cluster.scheduler_address]) == 0
    shown = [part for part in terminal.getvalue().split("\r") if "analyze [" in part]
    counts = [int(part.split(" frames")[0].split()[-1]) for part in shown]
    assert counts[-1] == 2 * frames and "2/2 logs" in shown[-1]
    assert any(0 < c < 2 * frames and "0/2 logs" in p for c, p in zip(counts, shown)), shown
