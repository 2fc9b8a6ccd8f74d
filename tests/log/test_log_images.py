"""Frame times from the messages' own stamps, mono16 frames, and encodings rig does not read."""
import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap_protobuf.writer import Writer as ProtobufWriter
from mcap_ros2.writer import Writer as Ros2Writer

from estimator.features import FeatureExtractor
from tests.helpers.log_frames import noisy_image
from rig.cli.main import main
from rig.log.image_codecs import Mono16Scaler
from rig.log.reader import LogReader
from rig.log.writer import Recorder
from tests.helpers.ros2_msgdefs import ROS_IMAGE, T0

W, H = 64, 48
MARK = (30.37, 21.81)  # pixel column, row of the mark's centre


def ros_image(writer: Ros2Writer, schema, stamp_ns: int, log_ns: int, image: np.ndarray, encoding: str,
              big_endian: bool = False) -> None:
    data = image.astype(image.dtype.newbyteorder(">" if big_endian else "<")).tobytes()
    writer.write_message("/cam", schema, {
        "header": {"stamp": {"sec": stamp_ns // 10**9, "nanosec": stamp_ns % 10**9}, "frame_id": "cam"},
        "height": image.shape[0], "width": image.shape[1], "encoding": encoding,
        "is_bigendian": int(big_endian), "step": image.shape[1] * image.itemsize, "data": data}, log_time=log_ns)


def test_frame_time_is_the_header_stamp_else_the_log_time(tmp_path):
    """rosbag2 logs the receive time; the stamp is the exposure. Out-of-order stamps stay in file order."""
    stamps = [T0 + 40_000_001, T0 + 7, 0, T0 + 80_000_123]  # the second is earlier; the third is unset
    logs = [T0 + 50_000_000, T0 + 60_000_000, T0 + 90_000_000, T0 + 95_000_000]
    path = tmp_path / "ros2.mcap"
    with open(path, "wb") as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef("sensor_msgs/msg/Image", ROS_IMAGE)
        for stamp, log_ns in zip(stamps, logs):
            ros_image(writer, schema, stamp, log_ns, noisy_image(0, 8, 6), "mono8")
        writer.finish()
    with LogReader(path) as log:
        assert log.frame_time_source is None
        frames = list(log.frames())
        assert [f.t for f in frames] == [stamps[0] / 1e9, stamps[1] / 1e9, logs[2] / 1e9, stamps[3] / 1e9]
        assert log.frame_time_source == "header stamp, log time where absent"
        assert [f.seq for f in frames] == [0, 1, 2, 3]


def test_foxglove_timestamp_sets_frame_time_on_the_rig_clock(tmp_path):
    offset_ns = 1_765_000_000_123_456_789
    path = tmp_path / "foxglove.mcap"
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        writer.add_metadata("clock", {"time_offset_ns": str(offset_ns), "_json": '["time_offset_ns"]'})
        for i in range(3):
            message = RawImage(width=8, height=6, encoding="mono8", step=8, data=noisy_image(i, 8, 6).tobytes())
            message.timestamp.FromNanoseconds(offset_ns + i * 33_333_333)
            writer.write_message("/cam", message, log_time=offset_ns + i * 33_333_333 + 2_000_000,
                                 publish_time=offset_ns)
    with LogReader(path) as log:
        assert [f.t for f in log.frames()] == [i * 33_333_333 / 1e9 for i in range(3)]
        assert log.frame_time_source == "header stamp"


def test_rig_frames_keep_their_log_time_bit_for_bit(tmp_path, make_frame):
    path = tmp_path / "rig.mcap"
    offset = 1_765_000_000.123456789
    with Recorder(path, time_offset=offset) as rec:
        for i in range(20):
            rec.image(make_frame(i, t=i / 29.97 + 0.001234567, width=8, height=6))
    with open(path, "rb") as f:
        log_times = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    with LogReader(path) as log:
        assert [f.t for f in log.frames()] == [(ns - round(offset * 1e9)) / 1e9 for ns in log_times]
        assert log.frame_time_source == "header stamp"


def render(gain: float, full: int, seed: int = 3) -> np.ndarray:
    """A bright field with one dark disc (r = 4 px, 8x supersampled edges) and sensor noise, in
    0..full grey levels: the same scene for any bit depth."""
    s = 8
    yy, xx = np.mgrid[0:H * s, 0:W * s]
    disc = ((xx + 0.5) / s - 0.5 - MARK[0]) ** 2 + ((yy + 0.5) / s - 0.5 - MARK[1]) ** 2 < 16.0
    cover = disc.reshape(H, s, W, s).mean(axis=(1, 3))
    scene = gain * (0.8 - 0.7 * cover) + np.random.default_rng(seed).normal(0.0, 0.004, (H, W))
    return np.clip(np.round(scene * full), 0, full)


def located(image: np.ndarray) -> np.ndarray:
    extractor = FeatureExtractor(principal_point=(0.0, 0.0))
    x, y = extractor.extract(image)[0]
    return np.array([x, -y])  # back to pixel column, row


@pytest.mark.parametrize("big_endian", [False, True])
def test_a_12_bit_mono16_mark_is_located_as_well_as_in_mono8(tmp_path, big_endian):
    mono8 = render(1.0, 255).astype(np.uint8)
    mono12 = render(1.0, 4095).astype(np.uint16)
    path = tmp_path / "mono16.mcap"
    with open(path, "wb") as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef("sensor_msgs/msg/Image", ROS_IMAGE)
        ros_image(writer, schema, T0, T0, mono12, "mono16", big_endian)
        ros_image(writer, schema, T0 + 1, T0 + 1, render(0.5, 4095).astype(np.uint16), "16UC1", big_endian)
        writer.finish()
    with LogReader(path) as log:
        first, darker = log.frames()
    assert first.encoding == "mono8" and first.image.dtype == np.uint8
    assert abs(int(np.median(first.image)) - int(np.median(mono8))) <= 1  # 0..4095 -> 0..255, not >> 8
    error8 = np.hypot(*(located(mono8) - MARK))
    error16 = np.hypot(*(located(first.image) - MARK))
    assert error8 < 0.05 and error16 < error8 + 0.01, (error8, error16)
    # one map for the log: a frame half as bright comes out half as bright, not stretched
    assert abs(np.median(darker.image) - np.median(first.image) / 2) <= 1


def test_foxglove_mono16_and_the_scaler_keeps_its_depth(tmp_path):
    image = (np.arange(W * H, dtype=np.uint16).reshape(H, W) % 1000) + 3000  # a 12-bit camera
    path = tmp_path / "fox16.mcap"
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        writer.write_message("/cam", RawImage(width=W, height=H, encoding="mono16", step=W * 2,
                                              data=image.astype("<u2").tobytes()), log_time=T0, publish_time=T0)
    with LogReader(path) as log:
        [frame] = log.frames()
    np.testing.assert_array_equal(frame.image, np.round(image.astype(float) * 255 / 4095).astype(np.uint8))
    scale = Mono16Scaler()
    scale(image, "mono16")
    assert scale.bits == 12
    assert scale(np.full((2, 2), 65535, np.uint16), "mono16")[0].max() == 255  # saturates, keeps 12 bits
    assert [Mono16Scaler.depth(v) for v in (200, 255, 256, 1023, 1024, 3000, 4095, 8191, 65535)] == [
        8, 8, 10, 10, 12, 12, 12, 14, 16]


def test_a_16_bit_grey_png_comes_as_mono8(tmp_path):
    image = render(1.0, 4095).astype(np.uint16)
    ok, png = cv2.imencode(".png", image)
    path = tmp_path / "png16.mcap"
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        writer.write_message("/cam", CompressedImage(data=png.tobytes(), format="png"), log_time=T0, publish_time=T0)
    with LogReader(path) as log:
        [frame] = log.frames()
    assert ok and frame.encoding == "mono8"
    np.testing.assert_array_equal(frame.image, Mono16Scaler()(image, "mono16")[0])


def test_analyze_on_an_unsupported_encoding_exits_2_naming_it(tmp_path, capsys):
    path = tmp_path / "float.mcap"
    with open(path, "wb") as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef("sensor_msgs/msg/Image", ROS_IMAGE)
        ros_image(writer, schema, T0, T0, np.zeros((6, 8), np.float32), "32FC1")
        writer.finish()
    capsys.readouterr()
    assert main(["analyze", str(path), "--model", "translation"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "raw image encoding '32FC1' is not supported" in err and str(path) in err

