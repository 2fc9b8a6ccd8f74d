"""Foreign logs a user may bring: Foxglove CompressedImage, ROS 2 Image and CompressedImage."""
import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap_protobuf.writer import Writer as ProtobufWriter
from mcap_ros2.writer import Writer as Ros2Writer

from tests.helpers.log_frames import noisy_image
from tests.helpers.ros2_msgdefs import ROS_COMPRESSED, ROS_IMAGE, T0
from rig.log.reader import LogError, LogReader




def encoded(image: np.ndarray, ext: str) -> bytes:
    ok, data = cv2.imencode(ext, image)
    assert ok
    return data.tobytes()


def header(i: int) -> dict:
    return {"stamp": {"sec": T0 // 10**9 + i, "nanosec": 0}, "frame_id": "camera"}


def test_foxglove_compressed_png_and_jpeg(tmp_path):
    grey = [noisy_image(i, 64, 48) for i in range(3)]
    colour = noisy_image(7, 64, 48, channels=3)  # RGB
    path = tmp_path / "foxglove.mcap"
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        for i, image in enumerate(grey):
            writer.write_message("/cam/png", CompressedImage(data=encoded(image, ".png"), format="png"),
                                 log_time=T0 + i * 10**8, publish_time=T0 + i * 10**8 - 5_000_000)
        writer.write_message("/cam/colour", CompressedImage(data=encoded(colour[..., ::-1], ".png"),
                                                            format="png"), log_time=T0, publish_time=T0)
        writer.write_message("/cam/jpeg", CompressedImage(data=encoded(grey[0], ".jpg"), format="jpeg"),
                             log_time=T0, publish_time=T0)

    with LogReader(path) as log:
        with pytest.raises(LogError, match="several image topics"):
            next(log.frames())
        png = list(log.frames("/cam/png"))
        assert [f.seq for f in png] == [0, 1, 2]  # sequence fields were 0: counted instead
        for i, (frame, image) in enumerate(zip(png, grey)):
            assert frame.encoding == "mono8"
            np.testing.assert_array_equal(frame.image, image)
            assert frame.t == pytest.approx((T0 + i * 10**8) / 1e9)  # no clock record: Unix s
            assert frame.device_t == pytest.approx((T0 + i * 10**8 - 5_000_000) / 1e9)
        [rgb] = log.frames("/cam/colour")
        assert rgb.encoding == "rgb8"
        np.testing.assert_array_equal(rgb.image, colour)
        [jpeg] = log.frames("/cam/jpeg")
        assert jpeg.device_t is None
        assert np.abs(jpeg.image.astype(int) - grey[0]).mean() < 3.0


def test_ros2_image_mono8_bgr8_and_compressed(tmp_path):
    mono = noisy_image(1, 40, 30)
    rgb = noisy_image(2, 40, 30, channels=3)
    path = tmp_path / "ros2.mcap"
    with open(path, "wb") as f:
        writer = Ros2Writer(f)
        image_schema = writer.register_msgdef("sensor_msgs/msg/Image", ROS_IMAGE)
        compressed_schema = writer.register_msgdef("sensor_msgs/msg/CompressedImage", ROS_COMPRESSED)
        for i in range(2):
            writer.write_message("/mono", image_schema, {
                "header": header(i), "height": 30, "width": 40, "encoding": "mono8", "is_bigendian": 0,
                "step": 40, "data": mono.tobytes()}, log_time=T0 + i * 10**9)
        # bgr8 rows padded to 128 bytes, as some drivers do
        padded = np.zeros((30, 128), np.uint8)
        padded[:, :120] = rgb[..., ::-1].reshape(30, 120)
        writer.write_message("/colour", image_schema, {
            "header": header(0), "height": 30, "width": 40, "encoding": "bgr8", "is_bigendian": 0,
            "step": 128, "data": padded.tobytes()}, log_time=T0)
        writer.write_message("/compressed", compressed_schema, {
            "header": header(0), "format": "png", "data": encoded(mono, ".png")}, log_time=T0)
        writer.finish()

    with LogReader(path) as log:
        topics = {t["topic"]: t["schema"] for t in log.summary()["topics"]}
        assert topics == {"/mono": "sensor_msgs/msg/Image", "/colour": "sensor_msgs/msg/Image",
                          "/compressed": "sensor_msgs/msg/CompressedImage"}
        frames = list(log.frames("/mono"))
        assert [(f.seq, f.t, f.encoding) for f in frames] == [(0, T0 / 1e9, "mono8"), (1, T0 / 1e9 + 1, "mono8")]
        for frame in frames:
            np.testing.assert_array_equal(frame.image, mono)
        [colour] = log.frames("/colour")
        assert colour.encoding == "rgb8"
        np.testing.assert_array_equal(colour.image, rgb)
        [compressed] = log.frames("/compressed")
        np.testing.assert_array_equal(compressed.image, mono)


@pytest.mark.parametrize("encoding", ["32FC1", "yuv422"])
def test_unsupported_raw_encoding_names_it(tmp_path, encoding):
    path = tmp_path / "depth.mcap"
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        for i in range(3):
            writer.write_message("/depth", RawImage(width=2, height=2, encoding=encoding, step=8, data=bytes(16)),
                                 log_time=T0 + i, publish_time=T0 + i)
    with LogReader(path) as log:
        with pytest.raises(LogError, match=f"/depth: raw image encoding '{encoding}' is not supported "
                                           r"\(supported: mono8, 8UC1, rgb8, bgr8, mono16, 16UC1\)"):
            list(log.frames())
