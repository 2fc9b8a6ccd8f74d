"""Write one run to one MCAP file (zstd chunks) on the topics of rig.log.topics.

Times: every message's log_time is ``round(t * 1e9) + time_offset_ns`` where t is the rig clock
in s and time_offset_ns = round(time_offset * 1e9) (the runner picks time_offset so log times are
Unix wall time; the reader subtracts it again, exactly). The offset is stored in the `clock`
metadata record, with the clock-to-wall mapping the runner used. publish_time and every message's
own stamp (RawImage/Log `timestamp`) equal log_time: all are the wall time of the event (a frame's
exposure, a reading, a setpoint), so a viewer's timeline and other recordings line up whichever
time they go by. A device's own raw timestamp, which runs on the device's clock, stays in the
payload where the topic has a field for it (/stage/actual `device_t`). seq arguments go to the MCAP message
`sequence` field. Every JSON payload carries its t (rig clock, s); the per-frame ones (/features,
/estimate, /expected) also carry seq, so they can be joined by frame from the JSON alone.

Crash safety: the open chunk is closed and handed to the OS at least once per flush_interval of
rig time (checked on every write) and of wall time (checked on every write, and by a background
thread while nothing is written), so a killed process loses at most the last flush_interval.
(There is no fsync: a power cut may lose what the OS had not written yet.) Memory holds at most
one chunk, compressed with zstd level 1 (see ZSTD_LEVEL). Arguments are checked before anything
is written, so a bad call raises ValueError and leaves the file intact. All methods may be called
from several threads.
"""
from __future__ import annotations

import functools
import json
import threading
import time
import types
from pathlib import Path
from typing import Any, Callable

import mcap.writer
import numpy as np
import zstandard
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CircleAnnotation_pb2 import CircleAnnotation
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from drivers.interfaces import Clock, Frame, StageSample
from rig.core.version import VERSION
from rig.core.calibration import CORNER_ORIGIN
from rig.core.jsonable import dumps, json_bytes
from rig.core.pinhole import PinholeView, quaternion
from rig.log import topics
from rig.log.text import strict_json
from rig.log.topics import JSON_KEYS, Topic

ZSTD_LEVEL = 1
"""On camera-like frames zstd's level 1 compresses almost as well as the default level 3 at
several times the speed (benchmarks/bench_log.py; docs/findings.md): level 3 alone would use
most of the time a frame may take. mcap 1.6 calls ``zstandard.compress(chunk)`` with no level option,
so _use_zstd_level points mcap.writer's module reference at one with this level; every mcap
writer in the process then uses it (the output is ordinary zstd)."""


def _use_zstd_level(level: int) -> None:
    if not hasattr(mcap.writer, "zstandard"):
        raise ImportError("mcap.writer no longer compresses through its `zstandard` module "
                          "reference: rig.log.writer's zstd level setting needs updating")
    mcap.writer.zstandard = types.SimpleNamespace(
        compress=functools.partial(zstandard.compress, level=level))


_use_zstd_level(ZSTD_LEVEL)

_LOG_LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "error": Log.ERROR}
_IMAGE_CHANNELS = {"mono8": 1, "rgb8": 3}
_MARKER_COLOR = Color(r=0.1, g=0.9, b=0.2, a=1.0)
_MARKER_DIAMETER = 12.0  # px


def _vector(name: str, values: Any, length: int) -> list:
    array = np.asarray(values, dtype=float).ravel()
    if array.size != length:
        raise ValueError(f"{name} must have {length} elements, got {array.size}")
    return array.tolist()


def _points(name: str, points: Any) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.size == 0:
        return np.empty((0, 2))
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"{name} must be an (N, 2) array, got shape {array.shape}")
    return array


def _params(params: dict) -> dict[str, float | None]:
    return {str(name): None if value is None else float(value) for name, value in params.items()}


def _stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def camera_messages(view: PinholeView, width: int, height: int, log_ns: int) -> tuple[bytes, bytes]:
    """/camera/calibration and /tf payloads of `view`, stamped log_ns: foxglove.CameraCalibration
    (plumb_bob with zero distortion, R = I, P = [K | 0], the images' frame_id) and
    foxglove.FrameTransforms (the camera's pose in the stage frame, stage -> camera)."""
    if not (isinstance(width, (int, np.integer)) and isinstance(height, (int, np.integer))
            and width >= 1 and height >= 1):
        raise ValueError(f"camera width and height must be whole pixels >= 1, got {width}x{height}")
    k = _vector("K", view.K, 9)
    rotation, position = view.camera_pose()
    qx, qy, qz, qw = quaternion(rotation)
    x, y, z = _vector("camera position", position, 3)
    stamp = _stamp(log_ns)
    calibration = CameraCalibration(
        timestamp=stamp, frame_id=topics.CAMERA_FRAME, width=int(width), height=int(height),
        distortion_model="plumb_bob", D=[0.0] * 5, K=k, R=np.eye(3).ravel().tolist(),
        P=np.hstack([np.reshape(k, (3, 3)), np.zeros((3, 1))]).ravel().tolist())
    transforms = FrameTransforms(transforms=[FrameTransform(
        timestamp=stamp, parent_frame_id=topics.STAGE_FRAME, child_frame_id=topics.CAMERA_FRAME,
        translation=Vector3(x=x, y=y, z=z), rotation=Quaternion(x=qx, y=qy, z=qz, w=qw))])
    return calibration.SerializeToString(), transforms.SerializeToString()


class Recorder:
    """Streams one run to ``path``; use as a context manager or call close() in a finally block."""

    def __init__(self, path: str | Path, *, time_offset: float = 0.0, chunk_size: int = 1 << 20,
                 flush_interval: float = 1.0, tap: Callable[[str, int, bytes, int], None] | None = None) -> None:
        """tap: called with (topic, log_ns, data, sequence) after each message is logged (the live
        view's LivePublisher.offer); it must be cheap and must not raise."""
        if not flush_interval > 0:
            raise ValueError(f"flush_interval must be > 0 s, got {flush_interval}")
        self.path = Path(path)
        self.time_offset = float(time_offset)
        self._offset_ns = round(self.time_offset * 1e9)
        self._flush_interval = float(flush_interval)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"rig/{VERSION} {LIBRARY_IDENTIFIER}")
        self._channels: dict[str, int] = {}
        self._tap = tap
        self._lock = threading.Lock()
        self._closed = False
        self._failure: BaseException | None = None
        self._pending = False  # messages written since the last flush
        self._last_flush_wall = time.monotonic()
        self._last_flush_t: float | None = None
        self.record_clock()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_while_idle, daemon=True,
                                         name=f"recorder-flush:{self.path.name}")
        self._flusher.start()

    # -- records outside the message stream --------------------------------------------------

    def metadata(self, name: str, values: dict) -> None:
        """A metadata record; values that are not str are stored JSON-encoded (read back decoded).
        One of rig's records (topics.METADATA) is checked field by field as it will read back: a
        field it does not have, or of the wrong shape, is a ValueError (a bug of the write site)."""
        record: dict[str, str] = {}
        encoded: list[str] = []
        for key, value in values.items():
            key = str(key)
            if isinstance(value, str):
                record[key] = value
            else:
                record[key] = dumps(value)
                encoded.append(key)
            wrong = topics.field_problem(name, key, value if isinstance(value, str) else strict_json(record[key]))
            if wrong:
                raise ValueError(f"metadata {name!r}: {wrong}")
        if JSON_KEYS in record:
            raise ValueError(f"metadata key {JSON_KEYS!r} is reserved")
        if encoded:
            record[JSON_KEYS] = json.dumps(encoded)
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, record)
            self._flush(time.monotonic(), self._last_flush_t)

    def record_clock(self, clock: Clock | None = None, **details: Any) -> None:
        """Write the `clock` metadata record: time_offset (s), time_offset_ns and, given a clock,
        its kind and whether it is virtual, plus any details. The constructor calls it once with
        no clock so the offset is in the file from the start; records of one name merge on read."""
        values: dict[str, Any] = {"time_offset": self.time_offset, "time_offset_ns": self._offset_ns}
        if clock is not None:
            values["clock"] = type(clock).__name__
            values["virtual"] = bool(clock.is_virtual)
        self.metadata("clock", {**values, **details})

    def attach(self, name: str, data: bytes, media_type: str, t: float) -> None:
        """Attach a file (e.g. the protocol script's source) logged at rig time t."""
        log_ns = self._log_ns(t)
        with self._lock:
            self._check_open()
            self._writer.add_attachment(create_time=0, log_time=log_ns, name=name,
                                        media_type=media_type, data=bytes(data))
            self._flush(time.monotonic(), self._last_flush_t)

    # -- messages -----------------------------------------------------------------------------

    def image(self, frame: Frame) -> None:
        """A camera frame as foxglove.RawImage (mono8 or rgb8); timestamp and publish_time = log time
        of frame.t (the exposure on the rig clock, as wall time)."""
        image = frame.image
        channels = _IMAGE_CHANNELS.get(frame.encoding)
        if channels is None:
            raise ValueError(f"frame encoding must be mono8 or rgb8, got {frame.encoding!r}")
        expected_ndim = 2 if channels == 1 else 3
        if (image.dtype != np.uint8 or image.ndim != expected_ndim
                or (channels == 3 and image.shape[2] != 3)):
            raise ValueError(f"{frame.encoding} frame must be a uint8 array of "
                             f"{'HxW' if channels == 1 else 'HxWx3'}, got {image.dtype} {image.shape}")
        height, width = image.shape[:2]
        self._device_ns(frame.device_t)  # checked as before, though the raw device stamp is not logged
        log_ns = self._log_ns(frame.t)
        message = RawImage(timestamp=_stamp(log_ns), frame_id=topics.CAMERA_FRAME, width=width, height=height,
                           encoding=frame.encoding, step=width * channels, data=image.tobytes())
        self._write(topics.IMAGE, frame.t, log_ns, message.SerializeToString(), None, frame.seq)

    def annotations(self, t: float, seq: int, pixel_points: Any) -> None:
        """Tracked points drawn over the frame of time t: a circle and a dot per point.

        pixel_points: (N, 2) pixel (column, row) with pixel centres at integers (OpenCV);
        rows with NaN (lost points) are not drawn.
        """
        points = _points("pixel_points", pixel_points)
        log_ns = self._log_ns(t)
        stamp = _stamp(log_ns)
        # Foxglove puts (0, 0) at the top-left corner of the top-left pixel, OpenCV at its centre
        positions = [Point2(x=col + CORNER_ORIGIN, y=row + CORNER_ORIGIN)
                     for col, row in points[np.isfinite(points).all(axis=1)].tolist()]
        message = ImageAnnotations(
            circles=[CircleAnnotation(timestamp=stamp, position=p, diameter=_MARKER_DIAMETER,
                                      thickness=2.0, outline_color=_MARKER_COLOR)
                     for p in positions],
            points=[PointsAnnotation(timestamp=stamp, type=PointsAnnotation.POINTS,
                                     points=positions, outline_color=_MARKER_COLOR, thickness=3.0)]
            if positions else [],
        )
        self._write(topics.ANNOTATIONS, t, log_ns, message.SerializeToString(), None, seq)

    def camera(self, t: float, view: PinholeView, width: int, height: int) -> None:
        """The camera as viewers model cameras (camera_messages), stamped at the log time of t:
        written at the start of a log and again whenever the calibration changes."""
        log_ns = self._log_ns(t)
        calibration, transforms = camera_messages(view, width, height, log_ns)
        self._write(topics.CAMERA_CALIBRATION, t, log_ns, calibration, None, 0)
        self._write(topics.TF, t, log_ns, transforms, None, 0)

    def command(self, t: float, position: Any, velocity: Any, segment: str) -> None:
        """A setpoint sent to the stage: pose [x, y, z, yaw] (m, rad), velocity (m/s, rad/s)."""
        payload = {"t": t, "position": _vector("position", position, 4),
                   "velocity": _vector("velocity", velocity, 4), "segment": str(segment)}
        self._write_json(topics.STAGE_COMMAND, t, payload)

    def actual(self, sample: StageSample) -> None:
        """An actual-pose reading; the controller's own timestamp (its clock, s) is in device_t."""
        self._device_ns(sample.device_t)  # checked: a device stamp must be a time >= 0
        payload = {"t": sample.t, "position": _vector("position", sample.pose, 4),
                   "device_t": sample.device_t}
        self._write_json(topics.STAGE_ACTUAL, sample.t, payload)

    def features(self, t: float, seq: int, points: Any, tracking: dict | None = None,
                 device_t: float | None = None) -> None:
        """Feature points of frame seq: (N, 2) image-plane px (y up); NaN rows = lost points;
        tracking: the tracker's state of the frame (estimator.trackers.state.TrackState.as_dict)."""
        payload = {"t": t, "seq": int(seq), "points": _points("points", points)}
        if tracking is not None:
            payload["tracking"] = dict(tracking)
        if device_t is not None:  # the camera's own stamp of the exposure (its clock, s)
            self._device_ns(device_t)
            payload["device_t"] = float(device_t)
        self._write_json(topics.FEATURES, t, payload, sequence=seq)

    def estimate(self, t: float, seq: int, model: str, estimator: str, params: dict,
                 flags: tuple = ()) -> None:
        """The estimator's parameters for frame seq, with flags such as 'ill-conditioned'."""
        payload = {"t": t, "seq": int(seq), "model": model, "estimator": estimator,
                   "params": _params(params),
                   "flags": [str(flag) for flag in flags]}
        self._write_json(topics.ESTIMATE, t, payload, sequence=seq)

    def expected(self, t: float, seq: int, params: dict) -> None:
        """The parameters the commanded profile implies for frame seq."""
        payload = {"t": t, "seq": int(seq), "params": _params(params)}
        self._write_json(topics.EXPECTED, t, payload, sequence=seq)

    def frame_results(self, t: float, seq: int, pixel_points: Any, points: Any, model: str, estimator: str,
                      params: dict, flags: tuple, expected: dict | None, tracking: dict | None = None,
                      device_t: float | None = None) -> None:
        """Everything a frame gave after its image: annotations (when the pixel positions are
        known), features, the estimate and, where there are expectations, the expected values. The
        one writer of these records, for runs and for re-analyses written as new logs."""
        if pixel_points is not None:
            self.annotations(t, seq, pixel_points)
        self.features(t, seq, points, tracking, device_t)
        self.estimate(t, seq, model, estimator, params, flags)
        if expected is not None:
            self.expected(t, seq, expected)

    def event(self, t: float, level: str, message: str, name: str = "rig") -> None:
        """A foxglove.Log entry: level is 'debug', 'info', 'warning' or 'error'."""
        if level not in _LOG_LEVELS:
            raise ValueError(f"event level must be one of {', '.join(_LOG_LEVELS)}, got {level!r}")
        log_ns = self._log_ns(t)
        record = Log(timestamp=_stamp(log_ns), level=_LOG_LEVELS[level], message=str(message),
                     name=str(name))
        self._write(topics.EVENTS, t, log_ns, record.SerializeToString(), None, 0)

    # -- lifecycle ----------------------------------------------------------------------------

    def close(self) -> None:
        """Write the index and footer and close the file. Idempotent; safe after an exception."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        self._flusher.join()
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------

    def _log_ns(self, t: float) -> int:
        ns = round(t * 1e9) + self._offset_ns
        if ns < 0:
            raise ValueError(f"time {t} s with time_offset {self.time_offset} s is before 1970")
        return ns

    @staticmethod
    def _device_ns(device_t: float | None) -> int | None:
        if device_t is None:
            return None
        if not device_t >= 0:
            raise ValueError(f"device timestamp must be >= 0 s, got {device_t}")
        return round(device_t * 1e9)

    def _write_json(self, topic: Topic, t: float, payload: dict, publish_ns: int | None = None,
                    sequence: int = 0) -> None:
        log_ns = self._log_ns(t)
        self._write(topic, t, log_ns, json_bytes(payload), publish_ns, sequence)

    def _write(self, topic: Topic, t: float, log_ns: int, data: bytes, publish_ns: int | None,
               sequence: int) -> None:
        if not 0 <= sequence < 1 << 32:
            raise ValueError(f"seq must be in [0, 2**32), got {sequence}")
        with self._lock:
            self._check_open()
            channel = self._channels.get(topic.name)
            if channel is None:
                schema = self._writer.register_schema(topic.schema_name, topic.schema_encoding,
                                                      topic.schema_data)
                channel = self._writer.register_channel(topic.name, topic.message_encoding, schema)
                self._channels[topic.name] = channel
            self._writer.add_message(channel, log_ns, data,
                                     log_ns if publish_ns is None else publish_ns, int(sequence))
            self._pending = True
            wall = time.monotonic()
            if self._last_flush_t is None:
                self._last_flush_t = t
            if (t - self._last_flush_t >= self._flush_interval
                    or wall - self._last_flush_wall >= self._flush_interval):
                self._flush(wall, t)
        if self._tap is not None:
            self._tap(topic.name, log_ns, data, sequence)

    def _flush(self, wall: float, t: float | None) -> None:
        """Close the open chunk and hand everything to the OS (caller holds the lock)."""
        self._writer.flush()
        self._pending = False
        self._last_flush_wall = wall
        self._last_flush_t = t

    def _check_open(self) -> None:
        if self._failure is not None:
            raise RuntimeError(f"recorder {self.path}: periodic flush failed: "
                               f"{self._failure}") from self._failure
        if self._closed:
            raise RuntimeError(f"recorder {self.path} is closed")

    def _flush_while_idle(self) -> None:
        """Background thread: flush pending messages once flush_interval of wall time has passed
        without a flush (writes flush on their own while messages keep coming)."""
        while True:
            with self._lock:
                due = self._last_flush_wall + self._flush_interval
            if self._stop.wait(max(0.0, due - time.monotonic())):
                return
            with self._lock:
                if self._closed:
                    return
                now = time.monotonic()
                if now - self._last_flush_wall < self._flush_interval:
                    continue
                if not self._pending:
                    self._last_flush_wall = now
                    continue
                try:
                    self._flush(now, self._last_flush_t)
                except Exception as error:  # e.g. disk full: report it on the next call
                    self._failure = error
                    return
