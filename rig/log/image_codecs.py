"""Image messages -> numpy: a registry of decoders chosen by MCAP schema name.

A decoder takes a message already decoded by its encoding (protobuf object, ROS 2 CDR object)
and returns (image, encoding): HxW uint8 "mono8", HxWx3 uint8 "rgb8" or HxW uint16 "mono16",
always a fresh writable array. Colour stays colour (bgr8 is reordered to rgb8); consumers convert
to grey if they want. mono16 is brought to mono8 by a Mono16Scaler, one per stream, because the
feature extractor (and the recorder) take 8-bit frames. Supporting another schema is a
function here and one row in DECODERS; the log reader does not change.

Sizes are claims until checked: every decoder checks width and height against rig.log.reader_caps
(MAX_IMAGE_SIDE, MAX_IMAGE_BYTES) before it allocates, a compressed image from its PNG or JPEG
header, a raw one from its fields, whose data length must then match them exactly.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import struct

import cv2
import numpy as np

from ground.errors import BadInput
from ground.registry import Entry
from rig.log import reader_caps

ImageDecoder = Callable[[Any], tuple[np.ndarray, str]]


class UnsupportedImage(BadInput):
    """The image is well formed but in an encoding or format rig does not read (not damage)."""


@dataclass(frozen=True)
class _Layout:
    channels: int
    sample: str  # numpy dtype of one sample, little-endian
    reverse: bool  # channel order is BGR: reverse to get RGB
    encoding: str  # what it decodes to


_RAW_LAYOUTS = {
    "mono8": _Layout(1, "u1", False, "mono8"), "8UC1": _Layout(1, "u1", False, "mono8"),
    "rgb8": _Layout(3, "u1", False, "rgb8"), "bgr8": _Layout(3, "u1", True, "rgb8"),
    "mono16": _Layout(1, "<u2", False, "mono16"), "16UC1": _Layout(1, "<u2", False, "mono16"),
}


def decoder_for(schema_name: str) -> ImageDecoder | None:
    row = DECODERS.get(schema_name)
    return None if row is None else row.load()


def image_schemas() -> tuple[str, ...]:
    """Schema names that have an image decoder."""
    return tuple(DECODERS)


def stamp_ns(msg: Any) -> int | None:
    """The message's own time in ns: ROS 2 header.stamp (sec, nanosec) or Foxglove timestamp
    (seconds, nanos); None where it has none or it is zero (unset)."""
    header = getattr(msg, "header", None)
    if header is not None:
        stamp = header.stamp
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    elif hasattr(msg, "timestamp"):
        ns = int(msg.timestamp.seconds) * 1_000_000_000 + int(msg.timestamp.nanos)
    else:
        return None
    return ns if ns > 0 else None


def check_size(width: int, height: int, bytes_per_pixel: int, what: str) -> None:
    """ValueError unless a width x height image is not empty and within the caps."""
    if width <= 0 or height <= 0:
        raise UnsupportedImage(f"{what} is {width}x{height}: empty")
    if width > reader_caps.MAX_IMAGE_SIDE or height > reader_caps.MAX_IMAGE_SIDE:
        raise UnsupportedImage(f"{what} is {width}x{height}, over the {reader_caps.MAX_IMAGE_SIDE} px cap "
                         "(reader_caps.MAX_IMAGE_SIDE): not decoded")
    if width * height * bytes_per_pixel > reader_caps.MAX_IMAGE_BYTES:
        raise UnsupportedImage(f"{what} is {width}x{height}x{bytes_per_pixel} bytes, over the "
                         f"{reader_caps.MAX_IMAGE_BYTES} byte cap (reader_caps.MAX_IMAGE_BYTES): not decoded")


def raw_to_array(width: int, height: int, encoding: str, step: int, data: bytes,
                 big_endian: bool = False) -> tuple[np.ndarray, str]:
    """Unpack a row-padded raw buffer (step bytes per row) to mono8, rgb8 or mono16 (native uint16)."""
    layout = _RAW_LAYOUTS.get(encoding)
    if layout is None:
        raise UnsupportedImage(f"raw image encoding {encoding!r} is not supported "
                               f"(supported: {', '.join(_RAW_LAYOUTS)})")
    sample = np.dtype(layout.sample)
    if big_endian:
        sample = sample.newbyteorder(">")
    check_size(width, height, layout.channels * sample.itemsize, f"raw {encoding} image")
    row_bytes = width * layout.channels * sample.itemsize
    if step < row_bytes or len(data) != step * height:
        raise UnsupportedImage(f"raw {encoding} image {width}x{height}: step {step} and {len(data)} data "
                         f"bytes do not hold its {row_bytes} bytes per row")
    rows = np.frombuffer(data, np.uint8, count=step * height).reshape(height, step)[:, :row_bytes]
    pixels = rows.view(sample).reshape((height, width) if layout.channels == 1 else (height, width, layout.channels))
    if layout.reverse:
        pixels = pixels[..., ::-1]
    return np.array(pixels, dtype=sample.newbyteorder("="), order="C"), layout.encoding  # fresh, writable


class Mono16Scaler:
    """mono16 -> mono8 by one linear map for the whole stream: v * 255 / (2**bits - 1), rounded.

    A 12-bit camera stored in 16 bits (0..4095) would be crushed to 0..15 by >> 8, so the bit
    depth is taken from the stream's first mono16 frame (its brightest pixel's bit count, rounded
    up to an even 10, 12, 14 or 16 as cameras have) and then kept: the map never changes with
    content, so a mark's contrast, and the tracker's roi weights, mean the same in every frame
    (a per-frame stretch would make them jump). Brighter pixels later saturate at 255, and a
    first frame darker than a quarter of the camera's range would pick too few bits: it works
    because rig's marks are dark on a bright field, which fills the range. 8-bit images pass through.
    """

    def __init__(self) -> None:
        self.bits: int | None = None

    def __call__(self, image: np.ndarray, encoding: str) -> tuple[np.ndarray, str]:
        if encoding != "mono16":
            return image, encoding
        if self.bits is None:
            self.bits = self.depth(int(image.max()) if image.size else 0)
        full = (1 << self.bits) - 1
        scaled = (image.astype(np.uint32) * 510 + full) // (2 * full)  # round(v * 255 / full)
        return np.minimum(scaled, 255).astype(np.uint8), "mono8"

    @staticmethod
    def depth(brightest: int) -> int:
        """Bits of a camera whose brightest pixel is `brightest`: 8 (8-bit data in 16), 10..16."""
        bits = max(brightest.bit_length(), 8)
        return bits if bits == 8 else min(16, max(10, bits + bits % 2))


_PNG = b"\x89PNG\r\n\x1a\n"
_PNG_CHANNELS = {0: 1, 2: 3, 3: 4, 4: 4, 6: 4}  # colour type -> channels decoded, at most
# JPEG start-of-frame markers (every coding process); the others have no frame size
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def compressed_size(data: bytes, fmt: str = "") -> tuple[int, int, int]:
    """(width, height, bytes per decoded pixel) from a PNG or JPEG header, without decoding it;
    UnsupportedImage for another format, ValueError for a header that does not say (damage, if
    fmt names PNG or JPEG or nothing)."""
    if data[:8] == _PNG:
        if len(data) < 26 or data[12:16] != b"IHDR":
            raise UnsupportedImage("PNG without its IHDR header")
        width, height, bits, colour = struct.unpack(">IIBB", data[16:26])
        return width, height, _PNG_CHANNELS.get(colour, 4) * (2 if bits == 16 else 1)
    if data[:2] == b"\xff\xd8":
        pos = 2
        while pos + 4 <= len(data):
            if data[pos] != 0xFF:
                raise UnsupportedImage(f"JPEG marker expected at byte {pos}")
            marker = data[pos + 1]
            if marker == 0xFF:  # fill byte
                pos += 1
                continue
            if marker in (0x01, *range(0xD0, 0xD8)):  # no length
                pos += 2
                continue
            (length,) = struct.unpack_from(">H", data, pos + 2)
            if marker in _SOF:
                if pos + 10 > len(data):
                    break
                bits, height, width, components = struct.unpack_from(">BHHB", data, pos + 4)
                return width, height, components * (2 if bits > 8 else 1)
            if marker == 0xDA:  # scan data before any frame header
                break
            pos += 2 + length
        raise UnsupportedImage("JPEG without a frame header")
    what = f"compressed image (format {fmt!r}) starts with {bytes(data[:8])!r}"
    if not fmt or any(name in fmt.lower() for name in ("png", "jpeg", "jpg")):
        raise UnsupportedImage(f"{what}: not a PNG or JPEG header")
    raise UnsupportedImage(f"{what}: only PNG and JPEG are read")


def compressed_to_array(data: bytes, fmt: str) -> tuple[np.ndarray, str]:
    """Decode PNG/JPEG bytes (detected from the data; fmt is only quoted in errors), the size in
    the header checked against the caps first."""
    width, height, per_pixel = compressed_size(data, fmt)
    check_size(width, height, per_pixel, f"{fmt or 'compressed'} image")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise UnsupportedImage(f"cannot decode compressed image (format {fmt!r}, {len(data)} bytes)")
    if image.dtype == np.uint16 and image.ndim == 2:
        return image, "mono16"
    if image.dtype != np.uint8:
        raise UnsupportedImage(f"compressed image (format {fmt!r}) is {image.dtype} with "
                               f"{1 if image.ndim == 2 else image.shape[2]} channel(s); only 8-bit "
                               "images and 16-bit grey are supported")
    if image.ndim == 2:
        return image, "mono8"
    code = cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
    return cv2.cvtColor(image, code), "rgb8"


def raw_message(msg: Any) -> tuple[np.ndarray, str]:
    """A Foxglove RawImage or a ROS 2 sensor_msgs/Image -> (array, encoding)."""
    # Foxglove RawImage has no byte order field: little-endian, as its 16-bit encodings are defined
    return raw_to_array(msg.width, msg.height, msg.encoding, msg.step, msg.data,
                        big_endian=bool(getattr(msg, "is_bigendian", 0)))


def compressed_message(msg: Any) -> tuple[np.ndarray, str]:
    """A Foxglove CompressedImage or a ROS 2 sensor_msgs/CompressedImage -> (array, encoding)."""
    return compressed_to_array(msg.data, msg.format)


# schema name -> its decoder, a function of this module (a foreign image message: a decoder, a row)
DECODERS: dict[str, Entry] = {
    "foxglove.RawImage": Entry(__name__, "raw_message"),
    "sensor_msgs/msg/Image": Entry(__name__, "raw_message"),
    "foxglove.CompressedImage": Entry(__name__, "compressed_message"),
    "sensor_msgs/msg/CompressedImage": Entry(__name__, "compressed_message"),
}
