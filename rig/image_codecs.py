"""Image messages -> numpy: a registry of decoders chosen by MCAP schema name.

A decoder takes a message already decoded by its encoding (protobuf object, ROS 2 CDR object)
and returns (image, encoding): HxW uint8 "mono8" or HxWx3 uint8 "rgb8", always a fresh writable
array. Colour stays colour (bgr8 is reordered to rgb8); consumers convert to grey if they want.
Supporting another schema is one decorated function here; the log reader does not change.
"""
from __future__ import annotations

from typing import Any, Callable

import cv2
import numpy as np

ImageDecoder = Callable[[Any], tuple[np.ndarray, str]]

_DECODERS: dict[str, ImageDecoder] = {}

# raw encoding -> (channels, reverse channel order to get RGB)
_RAW_LAYOUTS = {"mono8": (1, False), "8UC1": (1, False), "rgb8": (3, False), "bgr8": (3, True)}


def image_decoder(*schema_names: str) -> Callable[[ImageDecoder], ImageDecoder]:
    """Register the decorated function as the decoder for messages of these schema names."""

    def register(decode: ImageDecoder) -> ImageDecoder:
        for name in schema_names:
            _DECODERS[name] = decode
        return decode

    return register


def decoder_for(schema_name: str) -> ImageDecoder | None:
    return _DECODERS.get(schema_name)


def image_schemas() -> tuple[str, ...]:
    """Schema names that have an image decoder."""
    return tuple(_DECODERS)


def raw_to_array(width: int, height: int, encoding: str, step: int, data: bytes) -> tuple[np.ndarray, str]:
    """Unpack a row-padded raw buffer (step bytes per row) to mono8 or rgb8."""
    layout = _RAW_LAYOUTS.get(encoding)
    if layout is None:
        raise ValueError(f"raw image encoding {encoding!r} is not supported "
                         f"(supported: {', '.join(_RAW_LAYOUTS)})")
    channels, reverse = layout
    row_bytes = width * channels
    if step < row_bytes or len(data) < step * height:
        raise ValueError(f"raw {encoding} image {width}x{height}: step {step} and "
                         f"{len(data)} data bytes are too small")
    rows = np.frombuffer(data, np.uint8, count=step * height).reshape(height, step)[:, :row_bytes]
    if channels == 1:
        return rows.copy(), "mono8"
    pixels = rows.reshape(height, width, 3)
    return (pixels[..., ::-1] if reverse else pixels).copy(order="C"), "rgb8"


def compressed_to_array(data: bytes, fmt: str) -> tuple[np.ndarray, str]:
    """Decode PNG/JPEG bytes (detected from the data; fmt is only quoted in errors)."""
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"cannot decode compressed image (format {fmt!r}, {len(data)} bytes)")
    if image.dtype != np.uint8:
        raise ValueError(f"compressed image (format {fmt!r}) is {image.dtype}; only 8-bit images "
                         "are supported")
    if image.ndim == 2:
        return image, "mono8"
    code = cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
    return cv2.cvtColor(image, code), "rgb8"


@image_decoder("foxglove.RawImage", "sensor_msgs/msg/Image")
def _raw(msg: Any) -> tuple[np.ndarray, str]:
    return raw_to_array(msg.width, msg.height, msg.encoding, msg.step, msg.data)


@image_decoder("foxglove.CompressedImage", "sensor_msgs/msg/CompressedImage")
def _compressed(msg: Any) -> tuple[np.ndarray, str]:
    return compressed_to_array(msg.data, msg.format)
