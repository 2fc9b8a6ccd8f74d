"""A recorder killed mid-write (SIGKILL) leaves a log readable up to its last flush."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from drivers.interfaces import Frame
from tests.helpers import child_env
from tests.helpers.log_frames import noisy_image
from rig.log.reader import LogReader
from rig.log.writer import Recorder


WRITER = """
import sys, time
from tests.helpers.log_frames import noisy_image
from drivers.interfaces import Frame
from rig.log.writer import Recorder

rec = Recorder({path!r}, time_offset=1.7e9, flush_interval={interval})
rec.metadata("protocol", {{"name": "crash", "duration_s": 10.0}})
rec.attach("crash.py", b"PROTOCOL = None", "text/x-python", 0.0)
mode = {mode!r}
if mode == "frames":
    for i in range(100000):
        rec.image(Frame(noisy_image(i % 50, 160, 120), t=i / 30, seq=i))
        rec.features(i / 30, i, [[float(i), 0.0]])
        print(i, flush=True)
else:  # write a little, then sit idle: only the wall-clock flush can save it
    for i in range(3):
        rec.event(0.0, "info", f"event {{i}}")
    rec.image(Frame(noisy_image(0, 160, 120), t=0.0, seq=0))
    print("ready", flush=True)
    time.sleep(60)
"""


def start_writer(tmp_path: Path, mode: str, interval: float) -> tuple[subprocess.Popen, Path]:
    path = tmp_path / f"{mode}.mcap"
    script = WRITER.format(path=str(path),
                           interval=interval, mode=mode)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=child_env())
    return proc, path


def kill(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL


def test_killed_writer_keeps_everything_but_the_last_second(tmp_path):
    proc, path = start_writer(tmp_path, "frames", interval=1.0)
    try:
        last = -1
        for line in proc.stdout:
            last = int(line)
            if last >= 150:
                break
    finally:
        kill(proc)
    assert last >= 150

    with LogReader(path) as log:
        assert not log.complete
        frames = list(log.frames())
        n = len(frames)
        # a flush at least every 30 frames (1 s of rig time at 30 fps): frames up to there survive
        assert n >= last - 29
        assert [f.seq for f in frames] == list(range(n))
        for frame in frames[:: max(1, n // 10)]:
            np.testing.assert_array_equal(frame.image, noisy_image(frame.seq % 50, 160, 120))
            assert frame.t == pytest.approx(frame.seq / 30, abs=1e-9)
        features = list(log.messages("/features"))
        assert len(features) >= n - 1  # written after each frame, so at most one behind

        summary = log.summary()
        assert summary["complete"] is False
        counts = {t["topic"]: t["count"] for t in summary["topics"]}
        assert counts == {"/camera/image": n, "/features": len(features)}
        assert summary["start"] == pytest.approx(0.0, abs=1e-9)
        assert summary["end"] == pytest.approx(frames[-1].t, abs=1e-6)
        assert log.metadata()["protocol"] == {"name": "crash", "duration_s": 10.0}
        assert log.attachments() == [("crash.py", "text/x-python", b"PROTOCOL = None")]


def test_killed_idle_writer_was_flushed_by_the_wall_clock(tmp_path):
    proc, path = start_writer(tmp_path, "idle", interval=0.25)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.8)
    finally:
        kill(proc)
    with LogReader(path) as log:
        assert [m["message"] for _, m in log.messages("/events")] == ["event 0", "event 1", "event 2"]
        [frame] = log.frames()
        np.testing.assert_array_equal(frame.image, noisy_image(0, 160, 120))
        assert log.summary()["messages"] == 4


def test_a_log_cut_at_any_byte_reads_exactly_its_complete_chunks(tmp_path):
    whole = tmp_path / "whole.mcap"
    with Recorder(whole, chunk_size=10_000) as rec:
        rec.metadata("protocol", {"name": "cut"})
        for i in range(60):
            rec.image(Frame(noisy_image(i, 64, 48), t=i / 30, seq=i))
    data = whole.read_bytes()
    with open(whole, "rb") as f:
        reader = make_reader(f)
        chunks = reader.get_summary().chunk_indexes
        log_times = [m.log_time for _, _, m in reader.iter_messages()]
    assert len(chunks) > 10

    cut = tmp_path / "cut.mcap"
    # from the first chunk on (header and metadata come before it) to past the last one
    end = chunks[-1].chunk_start_offset + chunks[-1].chunk_length
    for size in range(chunks[0].chunk_start_offset, end + 50, 997):
        cut.write_bytes(data[:size])
        expected = sum(1 for c in chunks if c.chunk_start_offset + c.chunk_length <= size
                       for t in log_times if c.message_start_time <= t <= c.message_end_time)
        with LogReader(cut) as log:
            assert not log.complete
            frames = list(log.frames()) if expected else []
            assert [f.seq for f in frames] == list(range(expected)), f"cut at {size} bytes"
            assert log.summary()["messages"] == expected
            assert log.metadata()["protocol"] == {"name": "cut"}
