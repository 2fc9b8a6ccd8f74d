"""The capture path of a real-time run: grabbing and logging off the frame loop, so a slow write, a
compression spike or a slow estimate costs no frame.

- A grab thread takes every frame from the camera into a bounded buffer of `buffer_s` seconds of
  frames; the runner's frame loop takes them oldest first and estimates on every one. When the
  buffer is full the oldest frame goes: counted, and logged as an /events warning with its time.
  Its sequence number is missing downstream, so the runner's own drop count includes it.
- Everything the frame loop logs goes through a bounded queue to a writer thread that calls the
  Recorder; MCAP's zstd compression runs in the Recorder's chunk flush, on that thread. A full
  queue makes the frame loop wait (the grab buffer keeps filling meanwhile), so no message is lost.
- Frame intervals over 1.5x nominal (drivers.frame_timing) are counted and logged as stalls, even
  when no frame number is missing.
- While the threads run, a thread waiting for the GIL gets it within SWITCH_INTERVAL: with
  Python's default (5 ms, more than a frame at 200 fps and up) the grab thread, back from a
  GIL-free render step or sleep, could wait a whole frame behind the frame loop's Python.
- The grab thread and the frame loop ask for real-time scheduling or a raised priority
  (rig.core.host), and each loop (grab, frame loop, writer) counts its overruns: cycles past their
  deadline, the longest, and those the host starved (the thread waited for a CPU). The garbage
  collector runs frozen and rarer, every collection timed (rig.core.collector). All of it goes
  into the `capture_path` record, and starvation into an /events warning.

The counters (CaptureCounters) are what a verdict reads, and what the run's outcome and summary
show: frames the camera delivered, numbers missing in them (the camera's own drops), frames the
buffer dropped, stalls and the longest interval. A run on a virtual clock keeps the direct path:
there is no real time to keep up with, and its log and estimates stay bit for bit the same; its
frames are counted as they pass (no warnings, no record), so its outcome says the same things.
"""
from __future__ import annotations

import queue
import sys
import threading
from collections import deque
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Callable, Iterator

import numpy as np

from drivers.frame_timing import STALL_FACTOR, Stall, StallDetector
from drivers.interfaces import Camera, CameraError, Frame
from drivers.realtime import RT_PRIORITY, raised_priority
from rig.core.collector import quiet_collector
from rig.core.host import Overruns, starvation, starvation_line

BUFFER_SECONDS = 2.0  # s of frames between the grab thread and the frame loop
QUEUE_SECONDS = 2.0  # s of frame loop output (a few messages a frame) before the loop waits
MESSAGES_PER_FRAME = 8  # image, annotations, features, estimate, expected, stage samples
JOIN_TIMEOUT = 5.0  # s to wait for the grab thread (a camera's own grab timeout is shorter)
FRAME_RT_PRIORITY = RT_PRIORITY // 2  # the grab and frame loops: below the driver child, whose motion comes first
SWITCH_INTERVAL = 0.0005  # s a thread may keep the GIL while another waits for it (sys.setswitchinterval)


@dataclass
class CaptureCounters:
    """What the capture path saw; `decoupled` False: the direct path of a virtual-clock run."""

    decoupled: bool = False
    buffer_frames: int = 0  # capacity of the grab buffer
    frames: int = 0  # frames the camera delivered
    camera_dropped: int = 0  # frame numbers missing in what the camera delivered (its own drops)
    dropped: int = 0  # frames the full buffer lost
    stalls: int = 0  # frame intervals over 1.5x nominal
    stalls_without_missing: int = 0  # of those, with every frame number present
    longest_stall_s: float = 0.0
    longest_interval_s: float = 0.0  # between two frames the camera delivered
    max_buffered: int = 0  # deepest the grab buffer got
    write_waits: int = 0  # times the frame loop waited for the writer's queue
    after_end: int = 0  # frames still buffered when the frame loop ended: logged as images, not estimated
    overruns: dict = field(default_factory=dict)  # loop (grab, frame_loop, writer, live_sender) -> OverrunCounts
    priority: dict = field(default_factory=dict)  # thread -> the scheduling it got (drivers.realtime)
    collector: dict = field(default_factory=dict)  # what the garbage collector did (rig.core.collector)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> "CaptureCounters":
        """From a logged `capture_path` record (keys a record lacks keep their defaults)."""
        kinds = {f.name: dict if f.name in _RECORDS else (int, float) for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in kinds and isinstance(v, kinds[k])})

    def starved(self) -> tuple[int, float]:
        """(frame deadlines the host missed, the longest such cycle in s) (rig.core.host.starvation)."""
        return starvation(self.overruns)

    def line(self) -> str:
        """'N frames delivered, dropped A by the camera (frame numbers missing), B by the buffer; S stalls, ...'
        and, when the host starved the loops, that too."""
        buffer = f"{self.dropped} by the capture buffer" if self.decoupled else "none buffered (virtual clock)"
        hidden = f" ({self.stalls_without_missing} with no number missing)" if self.stalls else ""
        late = f" ({self.after_end} after the run's end, logged as images only)" if self.after_end else ""
        starved = starvation_line(*self.starved())
        return (f"{self.frames} frames delivered{late}, dropped {self.camera_dropped} by the camera (frame numbers "
                f"missing), {buffer}; {self.stalls} stalls{hidden}, longest interval "
                f"{1e3 * self.longest_interval_s:.1f} ms{'; ' + starved if starved else ''}")


_RECORDS = frozenset({"overruns", "priority", "collector"})


class _Tally:
    """Counts each frame the camera delivers into the counters: numbers missing, intervals, stalls."""

    def __init__(self, counters: CaptureCounters, fps: float | None):
        self._counters = counters
        self._stalls = StallDetector(1.0 / fps) if fps and fps > 0 else None
        self._last: tuple[float, int] | None = None

    def count(self, frame: Frame) -> Stall | None:
        """The stall this frame ends, if any."""
        counters = self._counters
        counters.frames += 1
        if self._last is not None:
            counters.camera_dropped += max(frame.seq - self._last[1] - 1, 0)
            counters.longest_interval_s = max(counters.longest_interval_s, frame.t - self._last[0])
        self._last = (frame.t, frame.seq)
        stall = self._stalls.update(frame.t, frame.seq) if self._stalls is not None else None
        if stall is not None:
            counters.stalls += 1
            counters.stalls_without_missing += stall.missing == 0
            counters.longest_stall_s = max(counters.longest_stall_s, stall.interval)
        return stall


class CountedCamera:
    """The direct path's camera: grab() as the camera's, each frame counted as it passes."""

    def __init__(self, camera: Camera, counters: CaptureCounters):
        self.camera = camera
        self.name, self.width, self.height, self.fps = camera.name, camera.width, camera.height, camera.fps
        self._tally = _Tally(counters, camera.fps)

    def __getattr__(self, name: str) -> Any:  # open(), close(), describe(), trigger, ... of the camera
        return getattr(self.camera, name)

    def grab(self, timeout: float = 2.0) -> Frame | None:
        frame = self.camera.grab(timeout)
        if frame is not None:
            self._tally.count(frame)
        return frame


class BufferedCamera:
    """A Camera whose frames a grab thread has already taken; grab() hands them on oldest first."""

    def __init__(self, camera: Camera, counters: CaptureCounters, buffer_s: float,
                 warn: Callable[[float, str], None]):
        """warn(t, message): a warning at camera time t (s, the rig clock)."""
        self.camera = camera
        self.name, self.width, self.height, self.fps = camera.name, camera.width, camera.height, camera.fps
        self._counters = counters
        counters.buffer_frames = max(2, int(round(buffer_s * (camera.fps or 30.0))))
        self._frames: deque[Frame] = deque()
        self._ready = threading.Condition()
        self._tally = _Tally(counters, camera.fps)
        self._warn = warn
        self._done = False  # end of stream, or a camera error in _failure
        self._failure: BaseException | None = None
        self._stop = threading.Event()
        period = 1.0 / (camera.fps or 30.0)
        # both share the interpreter lock with the writer and the live sender: judged on all their waits
        self.grab_overruns = Overruns(STALL_FACTOR * period, shared=True)  # between frames delivered: a stall
        self.loop_overruns = Overruns(period, shared=True)  # the frame loop's work on a frame: before the next is due
        self._in_loop = False  # a frame is out with the frame loop: its cycle is being timed
        self._thread = threading.Thread(target=self._grab_loop, daemon=True, name=f"grab {camera.name}")

    def __getattr__(self, name: str) -> Any:  # describe(), trigger, ... of the camera itself
        return getattr(self.camera, name)

    def start(self) -> None:
        self._thread.start()

    def _grab_loop(self) -> None:
        with raised_priority(FRAME_RT_PRIORITY) as got:
            self._counters.priority["grab"] = got
            self.grab_overruns.begin()
            try:
                self._grab_frames()
            finally:
                self.grab_overruns.close()

    def _grab_frames(self) -> None:
        counters = self._counters
        try:
            while not self._stop.is_set():
                frame = self.camera.grab()
                if frame is None:
                    break
                self.grab_overruns.end()
                self.grab_overruns.begin()
                stall = self._tally.count(frame)
                if stall is not None:
                    self._warn(frame.t, f"frame interval {stall.interval * 1e3:.1f} ms before seq {frame.seq} "
                                        f"({stall.missing} frame number(s) missing)")
                with self._ready:
                    if len(self._frames) >= counters.buffer_frames:
                        lost = self._frames.popleft()
                        counters.dropped += 1
                        self._warn(lost.t, f"capture buffer full ({counters.buffer_frames} frames): "
                                           f"frame seq {lost.seq} dropped")
                    self._frames.append(frame)
                    counters.max_buffered = max(counters.max_buffered, len(self._frames))
                    self._ready.notify()
        except BaseException as exc:  # a camera fault reaches the frame loop after the frames before it
            self._failure = exc
        finally:
            with self._ready:
                self._done = True
                self._ready.notify_all()

    def grab(self, timeout: float = 2.0) -> Frame | None:
        """The oldest buffered frame; None at the end of the stream; the camera's error after the
        frames it delivered before it; CameraError if none comes within timeout. The frame loop's
        cycle is timed from one frame handed on to the next call."""
        if self._in_loop:
            self.loop_overruns.end()
            self._in_loop = False
        with self._ready:
            if not self._ready.wait_for(lambda: self._frames or self._done, timeout):
                raise CameraError(f"{self.name}: no frame within {timeout:g} s")
            frame = self._frames.popleft() if self._frames else None
        if frame is not None:
            self._in_loop = True
            self.loop_overruns.begin()  # outside the lock the grab thread appends under
            return frame
        if self._failure is not None:
            raise self._failure
        return None

    def open(self) -> None:
        """Opened by the runner before the capture path starts."""

    def close(self) -> None:
        """End the grab thread (the runner closes the camera itself)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(JOIN_TIMEOUT)

    def take_rest(self) -> list[Frame]:
        """The frames delivered but never handed on (the frame loop ended first), oldest first."""
        with self._ready:
            rest = list(self._frames)
            self._frames.clear()
        return rest


class QueuedRecorder:
    """The Recorder's message methods, queued for a writer thread; errors surface on the next call.

    Small arguments (arrays of points, dicts of parameters) are copied when queued, so a caller may
    reuse its buffers; frame images are passed as they are (every camera hands out a new array)."""

    def __init__(self, recorder, counters: CaptureCounters, maxsize: int, deadline_s: float = 1.0 / 30.0):
        """deadline_s: a write longer than this (a frame period) is counted late in `overruns`."""
        self._recorder = recorder
        self._counters = counters
        self.overruns = Overruns(deadline_s)
        self._queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self._failure: BaseException | None = None
        self._thread = threading.Thread(target=self._write_loop, daemon=True, name="log writer")
        self._thread.start()

    def __getattr__(self, name: str) -> Callable[..., None]:
        target = getattr(self._recorder, name)
        if not callable(target):
            return target

        def queued(*args: Any, **kwargs: Any) -> None:
            self._put((name, tuple(map(_owned, args)), {k: _owned(v) for k, v in kwargs.items()}))
        return queued

    def _put(self, item) -> None:
        if self._failure is not None:
            raise RuntimeError(f"log writer failed: {self._failure}") from self._failure
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self._counters.write_waits += 1
            self._queue.put(item)

    def _write_loop(self) -> None:
        try:
            while True:
                item = self._queue.get()
                if item is None:
                    return
                if self._failure is not None:
                    continue  # drain: the frame loop learns of the failure on its next call
                name, args, kwargs = item
                self.overruns.begin()
                try:
                    getattr(self._recorder, name)(*args, **kwargs)
                except BaseException as exc:
                    self._failure = exc
                self.overruns.end()
        finally:
            self.overruns.close()

    @property
    def failure(self) -> BaseException | None:
        return self._failure

    def close(self) -> None:
        """Write everything queued, then end the writer thread."""
        self._queue.put(None)
        self._thread.join()


def _owned(value: Any) -> Any:
    if isinstance(value, np.ndarray) and value.nbytes <= 1 << 16:
        return value.copy()
    if isinstance(value, dict):
        return dict(value)
    return value


@dataclass(frozen=True)
class CapturePath:
    """What the frame loop grabs from and logs to while it runs, and the counters of what passed."""

    camera: Any  # CountedCamera or BufferedCamera over the run's camera
    recorder: Any  # the Recorder itself, or the QueuedRecorder in front of it
    counters: CaptureCounters


@contextmanager
def shorter_switch_interval(seconds: float) -> Iterator[None]:
    """sys.setswitchinterval at most `seconds` inside, the previous interval restored however it ends."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(min(previous, seconds))
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


@contextmanager
def capture_path(camera: Camera, recorder, clock, stage, run_time: Callable[[float], float],
                 buffer_s: float = BUFFER_SECONDS) -> Iterator[CapturePath]:
    """Around a frame loop: on a virtual clock the camera counted as it passes and the recorder
    itself; on a real-time clock the buffered camera and the queued recorder, the frame loop's
    thread at the priority it could get and the collector quiet. The counters are also written
    as the `capture_path` metadata record of a decoupled run. run_time maps the rig clock to the
    log's run time (for frames logged after the loop)."""
    counters = CaptureCounters()
    if clock.is_virtual:
        yield CapturePath(CountedCamera(camera, counters), recorder, counters)
        return
    with raised_priority(FRAME_RT_PRIORITY) as got, quiet_collector() as collector:
        counters.priority["frame_loop"] = got
        try:
            with _decoupled(camera, recorder, stage, run_time, counters, buffer_s) as path:
                yield path
        finally:
            counters.collector = collector.as_dict()
            _record(recorder, counters, lambda: run_time(clock.now()))


@contextmanager
def _decoupled(camera: Camera, recorder, stage, run_time: Callable[[float], float], counters: CaptureCounters,
               buffer_s: float) -> Iterator[CapturePath]:
    """The grab thread and the writer thread around the frame loop; their overruns into counters."""
    counters.decoupled = True
    fps = camera.fps if camera.fps and camera.fps > 0 else 30.0
    writer = QueuedRecorder(recorder, counters, max(64, int(QUEUE_SECONDS * fps * MESSAGES_PER_FRAME)), 1.0 / fps)
    buffered = BufferedCamera(camera, counters, buffer_s,
                              lambda t, message: writer.event(run_time(t), "warning", message))
    with shorter_switch_interval(SWITCH_INTERVAL):
        buffered.start()
        failed = False
        try:
            yield CapturePath(buffered, writer, counters)
        except BaseException:
            failed = True
            try:
                stage.stop()  # first, before the threads are waited for
            except Exception:
                pass  # the runner stops it again and logs why that failed
            raise
        finally:
            buffered.close()
            buffered.loop_overruns.close()
            rest = buffered.take_rest()  # captured, so logged: nothing captured is lost
            counters.after_end += len(rest)
            for frame in rest:
                try:  # camera stamps are on the rig clock, the log's on run time
                    writer.image(replace(frame, t=run_time(frame.t)))
                except Exception:
                    break  # the writer failed: reported below
            writer.close()
            counters.overruns.update(grab=buffered.grab_overruns.counts.as_dict(),
                                     frame_loop=buffered.loop_overruns.counts.as_dict(),
                                     writer=writer.overruns.counts.as_dict())
            if writer.failure is not None and not failed:
                raise RuntimeError(f"log writer failed: {writer.failure}") from writer.failure


def _record(recorder, counters: CaptureCounters, now: Callable[[], float]) -> None:
    """The `capture_path` record, with the live sender's overruns where a live view is fed (the
    recorder's tap is its offer()), and an /events warning at run time now() when the host
    starved the loops."""
    live = getattr(getattr(recorder, "tap", None), "__self__", None)
    if live is not None and hasattr(live, "overruns"):
        counters.overruns["live_sender"] = live.overruns.counts.as_dict()
    try:
        line = starvation_line(*counters.starved())
        if line:
            recorder.event(now(), "warning", line)
        recorder.metadata("capture_path", counters.as_dict())
    except Exception:
        pass  # a closed or failed log: the runner reports that
