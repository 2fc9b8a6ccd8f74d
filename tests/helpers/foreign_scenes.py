"""Foreign logs of real scenes with known motion, written with the mcap libraries (a ROS 2 bag of
raw frames, a Foxglove file of JPEG frames), and `rig analyze` of them scored against the truth:
shared by the tests of tests/offline that analyse such logs."""
from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.writer import Writer as ProtobufWriter
from mcap_ros2.writer import Writer as Ros2Writer

from rig.cli.main import main
from tests.helpers import known_motion as km
from tests.helpers.ros2_msgdefs import ROS_IMAGE, T0

T = km.times()


def write_ros2(path: Path, frames: list[np.ndarray], times: np.ndarray | None = None) -> None:
    """A ROS 2 bag of raw mono8 frames stamped at `times` (s; default T)."""
    times = T if times is None else np.asarray(times)
    with open(path, "wb") as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef("sensor_msgs/msg/Image", ROS_IMAGE)
        for k, image in enumerate(frames):
            stamp = T0 + round(times[k] * 1e9)
            h, w = image.shape
            writer.write_message("/camera/image_raw", schema, {
                "header": {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": "camera"},
                "height": h, "width": w, "encoding": "mono8", "is_bigendian": 0, "step": w,
                "data": image.tobytes()}, log_time=stamp + 3_000_000, publish_time=stamp)
        writer.finish()


def write_foxglove_jpeg(path: Path, frames: list[np.ndarray], quality: int = 85) -> None:
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        for k, image in enumerate(frames):
            stamp = T0 + round(T[k] * 1e9)
            data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1].tobytes()
            writer.write_message("/cam", CompressedImage(timestamp=Timestamp(seconds=stamp // 10**9,
                                                                             nanos=stamp % 10**9),
                                                         frame_id="cam", data=data, format="jpeg"),
                                 log_time=stamp + 2_000_000, publish_time=stamp)


def analyze(path: Path, tmp_path: Path, capsys, model: str, size: tuple[int, int], *extra: str, expect: int = 0):
    """(t from the first frame, estimates (N, k), printed output) of `rig analyze` with the rig's
    experiment filter tau_p = 0.1 s (the demo's) and everything else default."""
    out = tmp_path / "est.csv"
    w, h = size
    capsys.readouterr()
    code = main(["analyze", str(path), "--scale", "1e6", "--center", f"{(w - 1) / 2},{(h - 1) / 2}",
                 "--model", model, "--set", "tau_p=0.1", "--csv", str(out), "--jobs", "1", *extra])
    printed = capsys.readouterr()
    assert code == expect, printed.err
    with open(out) as f:
        rows = list(csv.reader(f))
    k = next(i for i, name in enumerate(rows[0]) if name.endswith("_expected") or name == "flags")
    keep = [i for i in range(k) if rows[0][i] not in ("seq", "wall_time_ns")]  # t and the estimates
    table = np.array([[float(r[i]) if r[i] else np.nan for i in keep] for r in rows[1:]])
    return table[:, 0] - table[0, 0], table[:, 1:], printed.out + printed.err


def worst(model: str, theta: dict, t: np.ndarray, est: np.ndarray, exp: np.ndarray | None = None) -> float:
    exp = km.expected(model, theta, t) if exp is None else exp
    pct, _ = km.score(t, exp, est, km.get_model(model).params)
    return max(pct.values())


def theta_for(model: str, width: int) -> dict:
    th = dict(km.MOTIONS[model])
    for k in ("b1", "b2"):
        if k in th:
            th[k] *= width / 640.0
    return th
