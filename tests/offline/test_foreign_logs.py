"""Foreign logs written with the mcap libraries themselves (not rig's recorder): a ROS 2 bag and
Foxglove-schema files of a rendered mark moving at a known velocity. `rig analyze` must find the
image topic, take the calibration from --scale/--center, stamp frames by the messages' own stamps
and recover the velocity within the 5 % bar of rig's own logs."""
from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.writer import Writer as ProtobufWriter
from mcap_ros2.writer import Writer as Ros2Writer

from drivers.clock import VirtualClock
from drivers.sim.camera import SimCamera, SimCameraSettings
from rig.cli.main import main
from tests.helpers.ros2_msgdefs import ROS_IMAGE

WIDTH, HEIGHT, FPS, SECONDS = 160, 120, 30.0, 6.0
START = np.array([50.0, 70.0])  # pixel column, row of the mark at t = 0
VELOCITY = np.array([15.0, -6.0])  # px/s in columns, rows: right and up
B_EXPECTED = (VELOCITY[0], -VELOCITY[1])  # image plane: x right, y up
T0 = 1_700_000_000_000_000_000  # ns: rosbag2 writes Unix time


def rendered_frames():
    """(stamp ns, mono8 image) at FPS of one dark mark moving at VELOCITY."""
    camera = SimCamera(VirtualClock(), lambda t: np.zeros(4), np.eye(2, 3), (0.0, 0.0), np.zeros((1, 2)),
                       SimCameraSettings(width=WIDTH, height=HEIGHT), seed=3)
    camera.open()
    for k in range(int(SECONDS * FPS)):
        t = k / FPS
        yield T0 + round(t * 1e9), camera.render((START + VELOCITY * t)[None, :])


def write_ros2_bag(path, frames, latency_ns=lambda k: 3_000_000 + (k % 5) * 1_000_000):
    """sensor_msgs/msg/Image mono8; logged a few ms after the exposure, as a bag records them."""
    with open(path, "wb") as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef("sensor_msgs/msg/Image", ROS_IMAGE)
        for k, (stamp, image) in enumerate(frames):
            header = {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": "camera"}
            writer.write_message("/camera/image_raw", schema, {
                "header": header, "height": HEIGHT, "width": WIDTH, "encoding": "mono8", "is_bigendian": 0,
                "step": WIDTH, "data": image.tobytes()}, log_time=stamp + latency_ns(k), publish_time=stamp)
        writer.finish()


def write_foxglove(path, frames, kind: str):
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        for k, (stamp, image) in enumerate(frames):
            ts = Timestamp(seconds=stamp // 10**9, nanos=stamp % 10**9)
            if kind == "raw":
                rgb = np.repeat(image[..., None], 3, axis=2)
                message = RawImage(timestamp=ts, frame_id="cam", width=WIDTH, height=HEIGHT, encoding="rgb8",
                                   step=3 * WIDTH, data=rgb.tobytes())
            else:
                ok, data = cv2.imencode(".png" if kind == "png" else ".jpg", image)
                message = CompressedImage(timestamp=ts, frame_id="cam", data=data.tobytes(),
                                          format="png" if kind == "png" else "jpeg")
            writer.write_message("/cam", message, log_time=stamp + 2_000_000 + (k % 3) * 1_000_000,
                                 publish_time=stamp)


def analyze(path, tmp_path, capsys, *extra: str) -> tuple[np.ndarray, dict]:
    out = tmp_path / "estimates.csv"
    capsys.readouterr()
    code = main(["analyze", str(path), "--scale", "1e6", "--center", f"{(WIDTH - 1) / 2},{(HEIGHT - 1) / 2}",
                 "--csv", str(out), "--quiet", *extra])
    assert code == 0, capsys.readouterr().err
    with open(out) as f:
        rows = list(csv.DictReader(f))
    table = np.array([[float(r["t_s"]), float(r["b1_px_s"]), float(r["b2_px_s"])] for r in rows])
    return table, capsys.readouterr()


def assert_velocity_recovered(table: np.ndarray) -> dict:
    """Mean and RMSE of b over t >= 1 s (the observer's start-up left out) within 5 % of |v|."""
    late = table[table[:, 0] >= 1.0]
    speed = float(np.hypot(*B_EXPECTED))
    errors = {}
    for j, b in enumerate(B_EXPECTED):
        err = late[:, 1 + j] - b
        errors[f"b{j + 1}"] = {"bias_pct": 100 * abs(err.mean()) / speed, "rmse_pct": 100 * np.sqrt((err**2).mean()) / speed}
        assert errors[f"b{j + 1}"]["rmse_pct"] < 5.0, errors
    return errors


def test_ros2_bag_velocity_recovered_and_stamped_by_header(tmp_path, capsys):
    bag = tmp_path / "bag.mcap"
    write_ros2_bag(bag, rendered_frames())
    table, _ = analyze(bag, tmp_path, capsys)
    assert len(table) == int(SECONDS * FPS)
    # header stamps, not the jittery log times: frame spacing is exactly 1/FPS
    np.testing.assert_allclose(np.diff(table[:, 0]), 1.0 / FPS, atol=1e-6)  # float s of Unix time: ~0.2 us resolution
    errors = assert_velocity_recovered(table)
    assert max(e["rmse_pct"] for e in errors.values()) < 2.0, errors


@pytest.mark.parametrize("kind", ["raw", "png", "jpeg"])
def test_foxglove_schema_mcap_velocity_recovered(kind, tmp_path, capsys):
    path = tmp_path / f"foxglove_{kind}.mcap"
    write_foxglove(path, rendered_frames(), kind)
    table, _ = analyze(path, tmp_path, capsys)
    np.testing.assert_allclose(np.diff(table[:, 0]), 1.0 / FPS, atol=1e-6)  # float s of Unix time: ~0.2 us resolution
    assert_velocity_recovered(table)


def test_out_of_order_and_duplicate_stamps_are_handled_and_reported(tmp_path, capsys):
    frames = list(rendered_frames())
    frames[40], frames[41] = frames[41], frames[40]  # written out of order
    frames[90:90] = [frames[90]]  # the same exposure logged twice
    bag = tmp_path / "shuffled.mcap"
    write_ros2_bag(bag, frames, latency_ns=lambda k: 3_000_000 + k * 1000)
    table, captured = analyze(bag, tmp_path, capsys)
    assert len(table) == int(SECONDS * FPS)  # back in order, the repeat dropped
    assert np.all(np.diff(table[:, 0]) > 0)
    assert "put back in time order" in captured.out and "repeat an earlier frame's stamp: dropped" in captured.out
    assert_velocity_recovered(table)


def test_foreign_log_without_expectations_gives_empty_metrics_and_a_gain_from_the_track(tmp_path, capsys):
    bag = tmp_path / "bag.mcap"
    write_ros2_bag(bag, rendered_frames())
    capsys.readouterr()
    assert main(["analyze", str(bag), "--scale", "1e6", "--center", "80,60", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["metrics"] == {} and summary["frames"] == int(SECONDS * FPS)
    assert summary["settings"]["ramp"] is True  # the rig's defaults, as for its own runs
    assert summary["settings"]["M"] >= 40.0


def test_several_image_topics_exit_2_listing_them(tmp_path, capsys):
    path = tmp_path / "two.mcap"
    frames = list(rendered_frames())[:3]
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        for stamp, image in frames:
            ok, data = cv2.imencode(".png", image)
            for topic in ("/left", "/right"):
                writer.write_message(topic, CompressedImage(data=data.tobytes(), format="png"), log_time=stamp,
                                     publish_time=stamp)
    capsys.readouterr()
    assert main(["analyze", str(path), "--scale", "1e6", "--center", "80,60"]) == 2
    err = capsys.readouterr().err
    assert "/left" in err and "/right" in err and len(err.strip().splitlines()) == 1
    table, _ = analyze(path, tmp_path, capsys, "--image-topic", "/right")
    assert len(table) == 3
