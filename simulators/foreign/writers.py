"""The corpus's logs, written by writers that are not rig's: a ROS 2 bag in MCAP by `rosbags`
(sensor_msgs/msg/Image), a Foxglove file by foxglove-sdk (`foxglove.open_mcap`, RawImage) and
a plain `mcap` file with protobuf foxglove.RawImage (mcap-protobuf-support). Each returns the
path of the .mcap file it wrote (a rosbags bag is a folder; its .mcap is inside)."""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

T0_NS = 1_700_000_000_000_000_000  # the first frame's wall-clock stamp
TOPIC = "/camera/image_raw"


def _encoding(image: np.ndarray) -> tuple[str, int]:
    """(encoding, bytes per pixel) of a grey frame: mono8 or little-endian mono16."""
    if image.dtype == np.uint8:
        return "mono8", 1
    if image.dtype == np.uint16:
        return "mono16", 2
    raise ValueError(f"frames must be uint8 or uint16, got {image.dtype}")


def _stamps(times: np.ndarray) -> list[int]:
    return [T0_NS + round(float(t) * 1e9) for t in times]


def write_rosbags(path: Path, frames: Iterable[np.ndarray], times: np.ndarray) -> Path:
    """A rosbag2 folder at path.with_suffix('') holding one MCAP file of sensor_msgs/msg/Image."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    image_t = store.types["sensor_msgs/msg/Image"]
    header_t, time_t = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    folder = path.with_suffix("")
    shutil.rmtree(folder, ignore_errors=True)
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(TOPIC, image_t.__msgtype__, typestore=store)
        for frame, stamp in zip(frames, _stamps(times)):
            enc, bpp = _encoding(frame)
            h, w = frame.shape
            msg = image_t(header=header_t(stamp=time_t(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="camera"),
                          height=h, width=w, encoding=enc, is_bigendian=0, step=w * bpp,
                          data=np.frombuffer(frame.astype(frame.dtype.newbyteorder("<")).tobytes(), np.uint8))
            writer.write(conn, stamp, store.serialize_cdr(msg, image_t.__msgtype__))
    return next(folder.glob("*.mcap"))


def write_foxglove_sdk(path: Path, frames: Iterable[np.ndarray], times: np.ndarray) -> Path:
    """An MCAP file of foxglove.RawImage written by foxglove-sdk's own writer, in a context of its own."""
    import foxglove
    from foxglove.channels import RawImageChannel
    from foxglove.messages import RawImage, Timestamp

    context = foxglove.Context()
    path.unlink(missing_ok=True)
    with foxglove.open_mcap(str(path), context=context):
        channel = RawImageChannel("/microscope/image", context=context)
        for frame, stamp in zip(frames, _stamps(times)):
            enc, bpp = _encoding(frame)
            h, w = frame.shape
            channel.log(RawImage(timestamp=Timestamp(sec=stamp // 10**9, nsec=stamp % 10**9), frame_id="microscope",
                                 width=w, height=h, encoding=enc, step=w * bpp,
                                 data=frame.astype(frame.dtype.newbyteorder("<")).tobytes()), log_time=stamp)
        channel.close()
    return path


def write_protobuf(path: Path, frames: Iterable[np.ndarray], times: np.ndarray) -> Path:
    """A plain `mcap` file of protobuf foxglove.RawImage (mcap-protobuf-support's writer)."""
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from google.protobuf.timestamp_pb2 import Timestamp
    from mcap_protobuf.writer import Writer

    with open(path, "wb") as f, Writer(f) as writer:
        for frame, stamp in zip(frames, _stamps(times)):
            enc, bpp = _encoding(frame)
            h, w = frame.shape
            msg = RawImage(timestamp=Timestamp(seconds=stamp // 10**9, nanos=stamp % 10**9), frame_id="cam",
                           width=w, height=h, encoding=enc, step=w * bpp,
                           data=frame.astype(frame.dtype.newbyteorder("<")).tobytes())
            writer.write_message("/cam/raw", msg, log_time=stamp + 1_000_000, publish_time=stamp)
    return path


WRITERS: dict[str, Callable[[Path, Iterable[np.ndarray], np.ndarray], Path]] = {
    "rosbags": write_rosbags, "foxglove": write_foxglove_sdk, "protobuf": write_protobuf,
}


def read_frames(path: Path) -> list[np.ndarray]:
    """Every image of a corpus log in log-time order, read by the `mcap` library's own decoders
    (ROS 2 CDR and protobuf), not rig's: grey uint8 or uint16 (H, W)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    frames = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders(), ProtobufDecoders()])
        for _, _, _, msg in reader.iter_decoded_messages(log_time_order=True):
            dtype = np.dtype("<u2") if msg.encoding in ("mono16", "16UC1") else np.dtype(np.uint8)
            row = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)
            frames.append(row[:, :msg.width * dtype.itemsize].copy().view(dtype).astype(dtype.newbyteorder("="), copy=False))
    return frames
