"""Recorder -> LogReader: every topic, metadata and attachments come back exactly."""
import math
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from drivers.clock import VirtualClock
from drivers.interfaces import StageSample
from rig.log.reader import LogReader
from rig.log.writer import Recorder

OFFSET = 1_765_000_000.123456789  # a Unix wall time, as the runner picks it


def test_every_topic_round_trips(tmp_path, make_frame):
    path = tmp_path / "run.mcap"
    frames = [make_frame(0, device_t=12.5), make_frame(1), make_frame(3, device_t=12.6)]
    with Recorder(path, time_offset=OFFSET) as rec:
        rec.record_clock(VirtualClock(), note="sim")
        rec.metadata("rig", {"version": "0.1.0", "git_revision": "0123456", "python": "3.11"})
        rec.metadata("params", {"matrix": np.array([[2e6, 0.0, 1.0], [0.0, 2e6, -1.0]]),  # free fields: every
                                "principal_point": (159.5, 119.5), "scale": 2e6,  # JSON kind round-trips
                                "valid": True, "missing": float("nan")})
        rec.attach("protocol.py", b"PROTOCOL = 1\n", "text/x-python", 0.0)
        for frame in frames:
            rec.image(frame)
        rec.annotations(0.0, 0, np.array([[10.0, 20.0], [np.nan, np.nan], [30.5, 40.25]]))
        rec.command(0.01, [1e-6, 2e-6, 0.0, 0.0], np.array([6e-6, 0.0, 0.0, 0.0]), "ramp")
        rec.actual(StageSample(0.02, (1e-6, 2e-6, 3e-6, 0.0), device_t=7.25))
        rec.actual(StageSample(0.03, (1e-6, 2e-6, 3e-6, 0.0)))
        rec.features(0.0, 0, np.array([[1.5, -2.0], [np.nan, np.nan]]))
        rec.estimate(0.0, 0, "rigid", "smo", {"omega": 0.5, "b1": np.float64(1.0), "b2": math.nan},
                     ("ill-conditioned",))
        rec.expected(0.0, 0, {"omega": 0.5, "b1": 1.0, "b2": 2.0})
        rec.event(0.04, "warning", "1 frame(s) dropped before seq 3", name="runner")

    with LogReader(path) as log:
        meta = log.metadata()
        assert meta["clock"] == {"time_offset": OFFSET, "time_offset_ns": round(OFFSET * 1e9),
                                 "clock": "VirtualClock", "virtual": True, "note": "sim"}
        assert meta["rig"] == {"version": "0.1.0", "git_revision": "0123456", "python": "3.11"}
        assert meta["params"] == {"matrix": [[2e6, 0.0, 1.0], [0.0, 2e6, -1.0]],
                                  "principal_point": [159.5, 119.5], "scale": 2e6, "valid": True, "missing": None}
        assert log.attachments() == [("protocol.py", "text/x-python", b"PROTOCOL = 1\n")]

        read = list(log.frames())
        assert [f.seq for f in read] == [0, 1, 3]
        for original, back in zip(frames, read):
            assert back.encoding == "mono8" and back.image.dtype == np.uint8
            np.testing.assert_array_equal(back.image, original.image)
            assert back.t == pytest.approx(original.t, abs=1e-9)
            assert back.device_t is None  # publish_time is the event's wall time, as log_time
        assert read[0].image.flags.writeable

        def payloads(topic):
            return [(round(t, 9), m) for t, m in log.messages(topic)]

        assert payloads("/stage/command") == [
            (0.01, {"t": 0.01, "position": [1e-6, 2e-6, 0.0, 0.0], "velocity": [6e-6, 0.0, 0.0, 0.0],
                    "segment": "ramp"})]
        assert payloads("/stage/actual") == [
            (0.02, {"t": 0.02, "position": [1e-6, 2e-6, 3e-6, 0.0], "device_t": 7.25}),
            (0.03, {"t": 0.03, "position": [1e-6, 2e-6, 3e-6, 0.0], "device_t": None})]
        assert payloads("/features") == [(0.0, {"t": 0.0, "seq": 0, "points": [[1.5, -2.0], [None, None]]})]
        assert payloads("/estimate") == [
            (0.0, {"t": 0.0, "seq": 0, "model": "rigid", "estimator": "smo",
                   "params": {"omega": 0.5, "b1": 1.0, "b2": None}, "flags": ["ill-conditioned"]})]
        assert payloads("/expected") == [(0.0, {"t": 0.0, "seq": 0, "params": {"omega": 0.5, "b1": 1.0, "b2": 2.0}})]

        [(t, event)] = log.messages("/events")
        assert t == pytest.approx(0.04, abs=1e-9)
        assert (event["level"], event["message"], event["name"]) == (
            "WARNING", "1 frame(s) dropped before seq 3", "runner")

        [(_, drawn)] = log.messages("/camera/annotations")
        # lost points are not drawn; OpenCV pixel centres move to Foxglove's (+0.5 px)
        assert [(c["position"]["x"], c["position"]["y"]) for c in drawn["circles"]] == [
            (10.5, 20.5), (31.0, 40.75)]
        assert len(drawn["points"][0]["points"]) == 2

        summary = log.summary()
        assert summary["complete"] is True
        counts = {t["topic"]: (t["schema"], t["count"]) for t in summary["topics"]}
        assert counts == {
            "/camera/image": ("foxglove.RawImage", 3), "/camera/annotations": ("foxglove.ImageAnnotations", 1),
            "/stage/command": ("rig.StageCommand", 1), "/stage/actual": ("rig.StageActual", 2),
            "/features": ("rig.Features", 1), "/estimate": ("rig.Estimate", 1),
            "/expected": ("rig.Expected", 1), "/events": ("foxglove.Log", 1)}
        assert summary["messages"] == 11
        assert summary["start"] == pytest.approx(0.0, abs=1e-9)
        assert summary["end"] == pytest.approx(0.1, abs=1e-9)  # frame seq 3 at t = 3/30
        assert summary["duration"] == pytest.approx(0.1, abs=1e-9)
        assert summary["time_offset"] == pytest.approx(OFFSET)


def test_log_times_are_rig_time_plus_offset(tmp_path, make_frame):
    path = tmp_path / "run.mcap"
    with Recorder(path, time_offset=OFFSET) as rec:
        rec.image(make_frame(0, t=2.5, device_t=0.75))
    with open(path, "rb") as f:
        [(_, _, message)] = list(make_reader(f).iter_messages())
    assert message.log_time == round(2.5e9) + round(OFFSET * 1e9)
    assert message.publish_time == message.log_time  # the exposure's wall time, not the raw device stamp
    assert message.sequence == 0


def test_rgb8_frames_round_trip_bit_exact(tmp_path, make_frame):
    path = tmp_path / "rgb.mcap"
    frames = [make_frame(i, channels=3, width=64, height=48) for i in range(3)]
    with Recorder(path) as rec:
        for frame in frames:
            rec.image(frame)
    with LogReader(path) as log:
        read = list(log.frames("/camera/image"))
    assert [f.encoding for f in read] == ["rgb8"] * 3
    for original, back in zip(frames, read):
        np.testing.assert_array_equal(back.image, original.image)


def test_bad_arguments_raise_before_writing(tmp_path, make_frame):
    path = tmp_path / "bad.mcap"
    with Recorder(path) as rec:
        rec.command(0.0, [0, 0, 0, 0], [0, 0, 0, 0], "hold")
        bad_frame = make_frame(1)
        bad_frame.image = bad_frame.image.astype(np.float32)
        calls = [
            (lambda: rec.image(bad_frame), "uint8"),
            (lambda: rec.command(0.1, [0, 0, 0], [0, 0, 0, 0], "x"), "position must have 4"),
            (lambda: rec.features(0.1, 1, np.zeros((3, 3))), r"\(N, 2\)"),
            (lambda: rec.event(0.1, "fatal", "x"), "event level"),
            (lambda: rec.expected(0.1, -1, {"b1": 0.0}), "seq"),
            (lambda: rec.command(-1.0, [0] * 4, [0] * 4, "x"), "before 1970"),
            (lambda: rec.metadata("x", {"_json": 1}), "reserved"),
        ]
        for call, message in calls:
            with pytest.raises(ValueError, match=message):
                call()
        rec.command(0.2, [0, 0, 0, 0], [0, 0, 0, 0], "hold")
    with LogReader(path) as log:
        assert [t for t, _ in log.messages("/stage/command")] == [0.0, 0.2]
        assert log.summary()["messages"] == 2


def test_close_is_idempotent_and_the_context_manager_closes_on_error(tmp_path):
    path = tmp_path / "err.mcap"
    with pytest.raises(KeyError):
        with Recorder(path) as rec:
            rec.event(0.0, "info", "started")
            raise KeyError("driver fault")
    rec.close()
    with pytest.raises(RuntimeError, match="closed"):
        rec.event(1.0, "info", "too late")
    with LogReader(path) as log:
        assert log.complete
        assert [m["message"] for _, m in log.messages("/events")] == ["started"]


def test_open_log_is_readable_after_a_rig_time_flush(tmp_path):
    """A flush_interval of rig time closes the chunk, even in a virtual-clock run far faster than
    real time; a reader can follow the log while it is written."""
    path = tmp_path / "live.mcap"
    with Recorder(path, chunk_size=1 << 30, flush_interval=1.0) as rec:
        for t in (0.0, 0.5, 1.0):
            rec.command(t, [0] * 4, [0] * 4, "hold")
        with LogReader(path) as live:
            assert not live.complete
            assert [t for t, _ in live.messages("/stage/command")] == [0.0, 0.5, 1.0]


def test_idle_recorder_flushes_on_wall_time(tmp_path):
    path = tmp_path / "idle.mcap"
    with Recorder(path, chunk_size=1 << 30, flush_interval=0.2) as rec:
        rec.event(0.0, "info", "waiting for the stage")
        time.sleep(0.6)  # nothing written meanwhile: only the background flush can save it
        with LogReader(path) as live:
            assert [m["message"] for _, m in live.messages("/events")] == ["waiting for the stage"]
