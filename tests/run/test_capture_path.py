"""rig.run.capture: the grab buffer hands frames on in order, counts and reports what it drops and
every stall, passes a camera's error on after the frames before it; the queued recorder writes in
call order and surfaces a write failure on the frame loop's next call."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.interfaces import CameraError, Frame
from rig.run.capture import BufferedCamera, CaptureCounters, CountedCamera, QueuedRecorder


class ListCamera:
    """Frames at the given times (30 fps nominal), then None or an error."""

    name, width, height, fps = "list", 4, 3, 30.0

    def __init__(self, times, error: Exception | None = None):
        self._times = list(times)
        self._error = error
        self.grabs = 0

    def grab(self, timeout: float = 2.0):
        if self.grabs < len(self._times):
            self.grabs += 1
            return Frame(np.zeros((3, 4), np.uint8), self._times[self.grabs - 1], self.grabs - 1)
        if self._error is not None:
            raise self._error
        return None

    def describe(self) -> dict:
        return {"driver": "list"}


def drained(camera, buffer_s: float):
    counters, warnings = CaptureCounters(), []
    buffered = BufferedCamera(camera, counters, buffer_s, lambda t, message: warnings.append((t, message)))
    buffered.start()
    buffered._thread.join(5.0)  # every frame is in (or past) the buffer before the loop takes one
    return buffered, counters, warnings


def test_overflow_drops_the_oldest_frames_and_says_when():
    camera = ListCamera(np.arange(100) / 30.0)
    buffered, counters, warnings = drained(camera, buffer_s=1.0)  # 30 frames
    seqs = []
    while (frame := buffered.grab(timeout=1.0)) is not None:
        seqs.append(frame.seq)
    assert seqs == list(range(70, 100))
    assert counters.frames == 100 and counters.dropped == 70 and counters.buffer_frames == 30
    assert [t for t, _ in warnings] == pytest.approx(np.arange(70) / 30.0)
    assert "seq 0 dropped" in warnings[0][1] and buffered.describe() == {"driver": "list"}


def test_stalls_are_counted_with_and_without_missing_numbers():
    times = [0.0, 1 / 30, 2 / 30, 0.2, 0.2 + 1 / 30]
    buffered, counters, warnings = drained(ListCamera(times), buffer_s=2.0)
    assert counters.stalls == 1 and counters.stalls_without_missing == 1
    assert counters.longest_stall_s == pytest.approx(0.2 - 2 / 30)
    assert "before seq 3" in warnings[0][1]


def test_the_camera_s_own_drops_and_the_longest_interval_are_counted_on_either_path():
    times = [0.0, 1 / 30, 4 / 30, 5 / 30, 0.5]  # numbers 2, 3 never delivered; then a pause, numbered on
    seqs = [0, 1, 4, 5, 6]

    class Numbered(ListCamera):
        def grab(self, timeout: float = 2.0):
            frame = super().grab(timeout)
            if frame is not None:
                frame.seq = seqs[frame.seq]
            return frame

    buffered, counters, _ = drained(Numbered(times), buffer_s=2.0)
    direct = CaptureCounters()
    counted = CountedCamera(Numbered(times), direct)
    assert [counted.grab().seq for _ in times] == seqs and counted.grab() is None
    for c in (counters, direct):
        assert (c.frames, c.camera_dropped, c.dropped, c.stalls, c.stalls_without_missing) == (5, 2, 0, 2, 1)
        assert c.longest_interval_s == pytest.approx(0.5 - 5 / 30)
    assert counters.decoupled is False and CaptureCounters.from_dict(direct.as_dict()) == direct
    assert direct.line() == ("5 frames delivered, dropped 2 by the camera (frame numbers missing), none buffered "
                             "(virtual clock); 2 stalls (1 with no number missing), longest interval 333.3 ms")
    counters.decoupled = True
    assert "dropped 2 by the camera (frame numbers missing), 0 by the capture buffer;" in counters.line()
    assert CaptureCounters.from_dict({"frames": 3, "note": "x"}).frames == 3  # an older record's keys


def test_a_camera_error_comes_after_the_frames_delivered_before_it():
    buffered, _, _ = drained(ListCamera([0.0, 1 / 30], CameraError("unplugged")), buffer_s=1.0)
    assert buffered.grab(1.0).seq == 0 and buffered.grab(1.0).seq == 1
    with pytest.raises(CameraError, match="unplugged"):
        buffered.grab(1.0)


class ListRecorder:
    def __init__(self, fail_on: str | None = None):
        self.calls = []
        self.fail_on = fail_on

    def event(self, t, level, message):
        if message == self.fail_on:
            raise OSError("disk full")
        self.calls.append(("event", t, message))

    def features(self, t, seq, points):
        self.calls.append(("features", t, seq, points))


def test_queued_writes_keep_their_order_and_own_their_arguments():
    recorder = ListRecorder()
    writer = QueuedRecorder(recorder, CaptureCounters(), maxsize=4)
    points = np.zeros((2, 2))
    for k in range(50):
        points[:] = k  # the caller reuses its buffer
        writer.features(k / 30.0, k, points)
        writer.event(k / 30.0, "info", f"frame {k}")
    writer.close()
    assert [c[2] for c in recorder.calls if c[0] == "features"] == list(range(50))
    assert all(np.all(c[3] == c[2]) for c in recorder.calls if c[0] == "features")
    assert recorder.calls[1] == ("event", 0.0, "frame 0")


def test_a_failed_write_surfaces_on_the_next_call():
    writer = QueuedRecorder(ListRecorder(fail_on="boom"), CaptureCounters(), maxsize=4)
    writer.event(0.0, "info", "boom")
    writer.close()
    assert isinstance(writer.failure, OSError)
    with pytest.raises(RuntimeError, match="disk full"):
        writer.event(1.0, "info", "after")


def test_the_gil_changes_hands_within_the_switch_interval_while_the_threads_run():
    """Python's 5 ms default would let the frame loop's Python keep the grab thread waiting a frame."""
    import sys
    from types import SimpleNamespace

    from rig.run.capture import SWITCH_INTERVAL, capture_path

    class Recorder(ListRecorder):
        def metadata(self, name, values):
            self.calls.append(("metadata", name, values))

    recorder = Recorder()
    before = sys.getswitchinterval()
    with capture_path(ListCamera([0.0, 1 / 30]), recorder, SimpleNamespace(is_virtual=False), None,
                      lambda t: t) as path:
        assert sys.getswitchinterval() == min(before, SWITCH_INTERVAL) <= 0.001
        assert [path.camera.grab(1.0).seq for _ in range(2)] == [0, 1]
        assert path.recorder is not recorder  # the queued recorder in front of it, while the loop runs
    counters = path.counters
    assert sys.getswitchinterval() == before and counters.decoupled and counters.frames == 2
    assert recorder.calls[-1][:2] == ("metadata", "capture_path")


def test_a_real_time_capture_path_records_its_loops_priority_and_collector():
    from types import SimpleNamespace

    from rig.run.capture import capture_path

    class Recorder(ListRecorder):
        def metadata(self, name, values):
            self.calls.append(("metadata", name, values))

    recorder = Recorder()
    with capture_path(ListCamera(np.arange(6) / 30), recorder, SimpleNamespace(is_virtual=False), None,
                      lambda t: t) as path:
        for _ in range(6):
            path.camera.grab(1.0)
            path.recorder.event(0.0, "info", "work")
    counters = path.counters
    record = recorder.calls[-1][2]
    assert set(record["overruns"]) == {"grab", "frame_loop", "writer"}
    assert record["overruns"]["grab"]["cycles"] == 6 and record["overruns"]["frame_loop"]["cycles"] == 5
    assert record["overruns"]["writer"]["cycles"] == 6
    assert set(record["priority"]) == {"grab", "frame_loop"}
    assert record["collector"]["thresholds"] and record["collector"]["frozen"] > 0
    assert CaptureCounters.from_dict(record) == counters  # read back from a log whole


def test_starved_loops_are_said_in_an_event_and_in_the_stall_reasons_of_the_verdict():
    from types import SimpleNamespace

    from rig.core.verdict import FrameData, judge
    from rig.run.capture import _record

    class Recorder(ListRecorder):
        def metadata(self, name, values):
            self.calls.append(("metadata", name, values))

    counters = CaptureCounters(decoupled=True, overruns={"grab": {"starved": 4, "longest_starved_s": 0.25},
                                                        "frame_loop": {"starved": 1, "longest_starved_s": 0.1}})
    recorder = Recorder()
    _record(recorder, counters, lambda: 2.0)
    said = "the host missed 5 frame deadlines, longest 250 ms: other programs were using the CPU"
    assert recorder.calls[0] == ("event", 2.0, said) and recorder.calls[1][1] == "capture_path"
    assert counters.line().endswith("longest interval 0.0 ms; " + said)
    t = np.arange(100) / 30.0
    t[50:] += 0.25  # one frame interval of 283 ms, and two of 93 ms, no number missing
    t[20:] += 0.06
    t[80:] += 0.06
    data = FrameData(t=t, seq=np.arange(100), flags=[()] * 100, params=("b1",), estimated=np.zeros((100, 1)),
                     fps=30.0, starved=counters.starved())
    reasons = {r.code: r.text for r in judge(data).reasons}
    assert reasons["stall"].endswith(said) and reasons["stalls"].endswith(said)
    assert not any(said in text for code, text in reasons.items() if code not in ("stall", "stalls"))
    dropped = FrameData(**{**data.__dict__, "seq": np.r_[np.arange(50), np.arange(50) + 60]})  # 10 numbers missing
    assert {r.code: r.text for r in judge(dropped).reasons}["dropped_frames"].endswith(said)
    unstarved = {r.code: r.text for r in judge(FrameData(**{**data.__dict__, "starved": (0, 0.0)})).reasons}
    assert "host" not in unstarved["stall"]


def test_the_switch_interval_is_restored_when_the_run_fails_inside():
    import sys

    from rig.run.capture import shorter_switch_interval

    before = sys.getswitchinterval()
    with pytest.raises(KeyError):
        with shorter_switch_interval(1e-4):
            assert sys.getswitchinterval() == pytest.approx(min(before, 1e-4))
            raise KeyError("a fault in the frame loop")
    assert sys.getswitchinterval() == before
