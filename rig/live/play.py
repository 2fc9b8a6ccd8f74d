"""`rig play`: replay a log to the live server, paced as it was recorded (x --speed).

The log is read through rig's LogReader, so a foreign log (ROS 2 or Foxglove images) plays too:
its frames go out as foxglove.RawImage on /camera/image. Of a rig log every live topic is played,
re-encoded from the decoded messages, and goes through the same LivePublisher as a live run, so
the overlay and /rig/quality are computed from the logged messages as the run computed them. A
rig log from before /camera/calibration and /tf plays them too, made from its calibration record.
"""
from __future__ import annotations

import heapq
from typing import Iterator

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.json_format import ParseDict
from google.protobuf.timestamp_pb2 import Timestamp

from rig.log import topics
from rig.core.calibration import Calibration
from rig.core.pinhole import logged_view
from rig.live.overlay import Scene, scene_for
from rig.live.pacing import Pace
from rig.log.reader import LogReader
from rig.log.writer import camera_messages
from rig.core.jsonable import json_bytes

_PROTO = {topics.EVENTS.name: Log, topics.ANNOTATIONS.name: ImageAnnotations,
          topics.CAMERA_CALIBRATION.name: CameraCalibration, topics.TF.name: FrameTransforms}
_JSON = (topics.FEATURES, topics.ESTIMATE, topics.EXPECTED, topics.STAGE_COMMAND, topics.STAGE_ACTUAL)
_CHANNELS = {"mono8": 1, "rgb8": 3}

Item = tuple[float, int, str, bytes, int]  # t, log_ns, topic, data, sequence


def offset_ns(reader: LogReader) -> int:
    """The log's rig clock -> log time offset, exactly as written (0 for foreign logs)."""
    clock = reader.metadata().get("clock", {})
    exact = clock.get("time_offset_ns")
    if isinstance(exact, int):
        return exact
    return round(float(reader.summary().get("time_offset") or 0.0) * 1e9)


def scene_of(reader: LogReader) -> Scene | None:
    """The overlay's scene from a rig log's metadata; None for a log without it."""
    meta = reader.metadata()
    try:
        calibration = Calibration.from_dict(meta["calibration"])
        markers = np.asarray(meta["capture"]["markers_m"], dtype=float).reshape(-1, 2)
        return scene_for(calibration, markers, meta["estimator"]["model"])
    except (KeyError, TypeError, ValueError):
        return None


def _images(reader: LogReader, topic: str | None, offset: int) -> Iterator[Item]:
    for frame in reader.frames(topic):
        image = frame.image
        log_ns = round(frame.t * 1e9) + offset
        channels = _CHANNELS[frame.encoding]
        stamp = Timestamp(seconds=log_ns // 1_000_000_000, nanos=log_ns % 1_000_000_000)
        message = RawImage(timestamp=stamp, frame_id=topics.CAMERA_FRAME, width=image.shape[1], height=image.shape[0],
                           encoding=frame.encoding, step=image.shape[1] * channels,
                           data=np.ascontiguousarray(image).tobytes())
        yield frame.t, log_ns, topics.IMAGE.name, message.SerializeToString(), frame.seq


def _messages(reader: LogReader, topic: str, offset: int) -> Iterator[Item]:
    proto = _PROTO.get(topic)
    for t, payload in reader.messages(topic):
        data = ParseDict(payload, proto()).SerializeToString() if proto else json_bytes(payload)
        seq = int(payload.get("seq", 0)) if isinstance(payload, dict) and proto is None else 0
        yield t, round(t * 1e9) + offset, topic, data, seq


def streams(reader: LogReader, image_topic: str | None) -> Iterator[Item]:
    """Every playable message of the log in time order (each topic is in file order already)."""
    listed = {t["topic"]: t for t in reader.summary()["topics"]}
    offset = offset_ns(reader)
    wanted = [t.name for t in _JSON if listed.get(t.name, {}).get("encoding") == "json"]
    wanted += [name for name, proto in _PROTO.items()
               if listed.get(name, {}).get("schema") == proto.DESCRIPTOR.full_name]
    sources = [_images(reader, image_topic, offset)] + [_messages(reader, name, offset) for name in wanted]
    if topics.CAMERA_CALIBRATION.name not in listed:  # first: at the start, before the first frame
        sources.insert(0, _derived_camera(reader, offset))
    return heapq.merge(*sources, key=lambda item: item[0])


def _derived_camera(reader: LogReader, offset: int) -> Iterator[Item]:
    """A rig log from before /camera/calibration: the camera its metadata implies, at the log's start."""
    meta = reader.metadata()
    view, capture, start = logged_view(meta), meta.get("capture", {}), reader.summary()["start"]
    width, height = capture.get("width"), capture.get("height")
    if view is None or start is None or not isinstance(width, int) or not isinstance(height, int):
        return
    log_ns = round(start * 1e9) + offset
    calibration, transforms = camera_messages(view, width, height, log_ns)
    yield start, log_ns, topics.CAMERA_CALIBRATION.name, calibration, 0
    yield start, log_ns, topics.TF.name, transforms, 0


def replay(reader: LogReader, publisher, speed: float, image_topic: str | None = None) -> int:
    """One pass over the log at speed x real time; returns the messages offered."""
    pace, count = Pace(speed), 0
    for t, log_ns, topic, data, seq in streams(reader, image_topic):
        pace(t)
        publisher.offer(topic, log_ns, data, seq)
        count += 1
    return count
