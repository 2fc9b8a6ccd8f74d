"""A minimal modern (v3.0) Nikon ND2 file, written from the format's layout so that the `nd2`
package (which reads ND2 but cannot write it) has something of known content to open.

The `nd2` package cannot write files and its test data is downloaded at test time; no wheel on
the registry ships a small modern ND2 with a known motion. So this writes one: the layout NIS-
Elements uses, as the reader expects it, and nothing rig reads itself. A file is a sequence of
chunks, each 4096-aligned:

    header  uint32 magic 0x0ABECEDA, uint32 name length, uint64 data length
    name    ASCII ending in '!', zero-padded to the name length
    data

- the first chunk is the file signature (name `ND2 FILE SIGNATURE CHUNK NAME01!`, data `Ver3.0`);
- `ImageDataSeq|k!` holds frame k: a float64 time (ms) then the pixels, rows of width x
  components; its name is padded to 4072 bytes so the pixels start 4096 bytes into the chunk;
- `ImageAttributesLV!`, `ImageMetadataLV!` (the experiment loops: time, optional z),
  `ImageMetadataSeqLV|0!` (calibration in um/px, the channel planes) and `ImageTextInfoLV!` are
  CLx-lite records: a type byte, the name's length in UTF-16 units (with its NUL), the name in
  UTF-16-LE, then the value; a level (type 11) is uint32 item count, uint64 length from the
  record's start to its children's end, the children, then each child's offset from the
  record's start (uint64, in name order);
- `CustomData|AcqTimesCache!` is every sequence frame's time as float64 ms;
- version 2.0 files (older NIS-Elements) name those four chunks without `LV` and hold them as
  CLxVariant XML instead: `<variant><no_name runtype="CLxListVariant">`, one element a value with
  its `runtype` (`lx_uint32`, `lx_int32`, `double`, `bool`, `CLxStringW`) and `value`;
- the last chunk is the map: `ND2 FILEMAP SIGNATURE NAME 0001!` whose data lists each chunk's
  name, its offset and its data length (2 x uint64), then `ND2 CHUNK MAP SIGNATURE 0000001!` and
  the map chunk's own offset, which are also the file's last 40 bytes."""
from __future__ import annotations

import struct
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

MAGIC = 0x0ABECEDA
ALIGN = 4096
FRAME_NAME_BYTES = 4072  # 16-byte header + 4072 = pixels (after the 8-byte time) at offset + 4096
SIGNATURE = b"ND2 FILE SIGNATURE CHUNK NAME01!"
FILEMAP = b"ND2 FILEMAP SIGNATURE NAME 0001!"
CHUNKMAP = b"ND2 CHUNK MAP SIGNATURE 0000001!"

BOOL, INT32, UINT32, DOUBLE, STRING, LEVEL = 1, 2, 3, 6, 8, 11


class U32(int):
    """An unsigned 32-bit CLx value (a plain int is written as int32)."""


def _name(name: str) -> bytes:
    return bytes([len(name) + 1]) + (name + "\x00").encode("utf-16-le")


def clx(name: str, value: object) -> bytes:
    """One CLx-lite record: bool, U32, int, float, str or a dict (a level of records)."""
    if isinstance(value, dict):
        head = bytes([LEVEL]) + _name(name)
        children, offsets, at = b"", {}, len(head) + 12
        for key, item in value.items():
            offsets[key] = at + len(children)
            children += clx(key, item)
        length = len(head) + 12 + len(children)
        return (head + struct.pack("<IQ", len(value), length) + children  # offsets in name order, as NIS lists them
                + b"".join(struct.pack("<Q", offsets[key]) for key in sorted(offsets)))
    if isinstance(value, bool):
        return bytes([BOOL]) + _name(name) + struct.pack("<B", value)
    if isinstance(value, U32):
        return bytes([UINT32]) + _name(name) + struct.pack("<I", value)
    if isinstance(value, int):
        return bytes([INT32]) + _name(name) + struct.pack("<i", value)
    if isinstance(value, float):
        return bytes([DOUBLE]) + _name(name) + struct.pack("<d", value)
    if isinstance(value, str):
        return bytes([STRING]) + _name(name) + (value + "\x00").encode("utf-16-le")
    raise TypeError(f"no CLx-lite form for {type(value).__name__}")


def clx_xml(value: object, name: str = "no_name") -> str:
    """The CLxVariant XML element of a value (a dict: a list variant of its items)."""
    if isinstance(value, dict):
        return (f'<{name} runtype="CLxListVariant">' + "".join(clx_xml(v, k) for k, v in value.items())
                + f"</{name}>")
    runtype = ("bool" if isinstance(value, bool) else "lx_uint32" if isinstance(value, U32)
               else "lx_int32" if isinstance(value, int) else "double" if isinstance(value, float)
               else "CLxStringW" if isinstance(value, str) else None)
    if runtype is None:
        raise TypeError(f"no CLxVariant form for {type(value).__name__}")
    text = ("true" if value else "false") if isinstance(value, bool) else repr(value) if isinstance(value, float) \
        else str(value)
    return f'<{name} runtype="{runtype}" value={quoteattr(text)}/>'


class _Chunks:
    def __init__(self) -> None:
        self.data = bytearray()
        self.map: list[tuple[bytes, int, int]] = []

    def add(self, name: bytes, payload: bytes, name_bytes: int | None = None, mapped: bool = True) -> int:
        self.data += b"\x00" * (-len(self.data) % ALIGN)
        offset = len(self.data)
        width = name_bytes or len(name)
        self.data += struct.pack("<IIQ", MAGIC, width, len(payload)) + name.ljust(width, b"\x00") + payload
        if mapped:
            self.map.append((name, offset, len(payload)))
        return offset


def write_nd2(path: Path, frames: np.ndarray, times_s: np.ndarray, pixel_size_um: float,
              z_step_um: float = 0.5, significant_bits: int | None = None,
              description: str = "", declared: tuple[int, int] | None = None,
              channels: tuple[str, ...] = ("Mono",), with_times: bool = True, version: str = "3.0") -> None:
    """`frames` (T, Y, X) or (T, Z, Y, X), uint8 or uint16, with a last axis of one component per
    channel when `channels` names more than one (NIS-Elements keeps a frame's channels interleaved,
    Y x X x C); `times_s` the time of each acquired plane (T, or T*Z in acquisition order), in s
    from the experiment's start (`with_times=False` leaves out the times table, as some exports do);
    `version` "3.0" (CLx-lite metadata) or "2.0" (XML metadata).
    `declared` (width, height) puts other dimensions in the attributes than the frames hold:
    a file that claims more than it has, as a decompression bomb does."""
    frames = np.asarray(frames)
    if len(channels) == 1:
        frames = frames[..., np.newaxis]
    if frames.ndim == 4:
        frames = frames[:, np.newaxis]
    count, planes, height, width, components = frames.shape
    if components != len(channels):
        raise ValueError(f"{len(channels)} channels named, frames of {components} components")
    times_ms = np.asarray(times_s, dtype=np.float64).reshape(-1) * 1e3
    if times_ms.size != count * planes or frames.dtype not in (np.uint8, np.uint16):
        raise ValueError("one time per plane, and uint8 or uint16 frames")
    bits = frames.dtype.itemsize * 8
    chunks = _Chunks()
    if version not in ("2.0", "3.0"):
        raise ValueError("version 2.0 or 3.0")

    def meta(chunk: str, root: str, value: dict) -> None:
        if version == "3.0":
            chunks.add(f"{chunk}LV{'|0' if chunk == 'ImageMetadataSeq' else ''}!".encode(), clx(root, value))
        else:
            xml = f'<?xml version="1.0" encoding="UTF-8"?><variant version="1.0">{clx_xml(value)}</variant>'
            chunks.add(f"{chunk}{'|0' if chunk == 'ImageMetadataSeq' else ''}!".encode(), xml.encode())

    chunks.add(SIGNATURE, f"Ver{version}".encode().ljust(64, b"\x00"), mapped=False)
    sequence = frames.reshape(count * planes, height, width, components)
    for k, plane in enumerate(sequence):
        chunks.add(f"ImageDataSeq|{k}!".encode(), struct.pack("<d", times_ms[k]) + plane.tobytes(),
                   name_bytes=FRAME_NAME_BYTES)
    if declared is not None:
        width, height = declared
    meta("ImageAttributes", "SLxImageAttributes", {
        "uiWidth": U32(width), "uiWidthBytes": U32(width * components * bits // 8), "uiHeight": U32(height),
        "uiComp": U32(components), "uiBpcInMemory": U32(bits), "uiBpcSignificant": U32(significant_bits or bits),
        "uiSequenceCount": U32(count * planes), "uiTileWidth": U32(width), "uiTileHeight": U32(height),
        "eCompression": 2, "dCompressionParam": 0.0, "ePixelType": 1, "uiVirtualComponents": U32(components)})
    period = float(np.median(np.diff(times_ms[::planes]))) if count > 1 else 0.0
    inner: dict = {}
    if planes > 1:
        inner = {"ppNextLevelEx": {"i0000000000": {
            "eType": 4, "uLoopPars": {"uiCount": U32(planes), "dZLow": -z_step_um * (planes - 1) / 2,
                                      "dZHigh": z_step_um * (planes - 1) / 2, "dZStep": z_step_um,
                                      "dZHome": 0.0, "bZInverted": False, "iType": 0},
            "uiNextLevelCount": U32(0)}}}
    meta("ImageMetadata", "SLxExperiment", {
        "eType": 1, "wsApplicationDesc": "ND Acquisition",
        "uLoopPars": {"uiCount": U32(count), "dStart": 0.0, "dPeriod": period,
                      "dDuration": float(times_ms[-1] - times_ms[0]), "dMinPeriodDiff": 0.0,
                      "dMaxPeriodDiff": 0.0, "dAvgPeriodDiff": period},
        "uiNextLevelCount": U32(1 if planes > 1 else 0), **inner})
    meta("ImageMetadataSeq", "SLxPictureMetadata", {
        "dTimeMSec": float(times_ms[0]), "dCalibration": float(pixel_size_um), "dAspect": 1.0,
        "bCalibrated": True, "wsObjectiveName": "Plan Apo 20x", "dObjectiveMag": 20.0,
        "dObjectiveNA": 0.75, "ePictureXAxis": 0, "ePictureYAxis": 1,
        "sPicturePlanes": {"uiCount": U32(components), "uiCompCount": U32(components), "sPlaneNew": {
            f"a{c}": {"uiCompCount": U32(1), "uiSampleIndex": U32(0), "uiColor": U32(0xFFFFFF),
                      "sDescription": name, "pFluorescentProbe": {"m_sName": name}}
            for c, name in enumerate(channels)}}})
    meta("ImageTextInfo", "SLxImageTextInfo", {
        "TextInfoItem_5": description or f"Dimensions: T({count})" + (f" x Z({planes})" if planes > 1 else ""),
        "TextInfoItem_9": "22/12/2026  09:00:00", "TextInfoItem_13": "Plan Apo 20x"})
    if with_times:
        chunks.add(b"CustomData|AcqTimesCache!", times_ms.tobytes())
    entries = b"".join(name + struct.pack("<QQ", offset, size) for name, offset, size in chunks.map)
    chunks.data += b"\x00" * (-len(chunks.data) % ALIGN)
    at = len(chunks.data)
    chunks.add(FILEMAP, entries + CHUNKMAP + struct.pack("<Q", at), mapped=False)
    Path(path).write_bytes(bytes(chunks.data))
