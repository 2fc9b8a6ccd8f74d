"""A chunk record's data: inflated within what it declares (and its declaration within the cap),
its CRC checked, and the records inside framed strictly.

A chunk is the unit MCAP compresses, and its uncompressed size is only a claim: believed, a few
kB of zstd ask for gigabytes. Inside, each record's length is a claim too: read as it says, one
record claiming more than the chunk holds swallows the records after it, silently.
"""
from __future__ import annotations

import struct
import zlib
from typing import Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema

from ground.errors import RigError
from rig.log import reader_caps
from rig.log.text import printable

RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # a message's channel id, sequence, log time, publish time
_MESSAGE, _CHANNEL = int(Opcode.MESSAGE), int(Opcode.CHANNEL)


class Unreadable(RigError):
    """A record that cannot be read; str() says why."""


_IN_CHUNKS = {Opcode.SCHEMA: lambda s, n: Schema.read(s), Opcode.CHANNEL: lambda s, n: Channel.read(s),
              Opcode.MESSAGE: Message.read}

class _Slice:
    """The same over bytes in memory (a chunk's records)."""

    def __init__(self, data: memoryview, start: int, end: int) -> None:
        self._data, self._pos, self._end = data, start, end

    def read(self, n: int) -> bytes:
        if n < 0 or self._pos + n > self._end:
            raise EndOfFile()
        self._pos += n
        return bytes(self._data[self._pos - n:self._pos])


def record_name(opcode: int | None) -> str:
    """An opcode as words for loss lines ("chunk", "message index", "opcode 0x42 record")."""
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode 0x{opcode:02x} record" if opcode is not None else "record"


def check_declared(size: int) -> None:
    """Unreadable if a chunk declares more uncompressed bytes than reader_caps.MAX_CHUNK_BYTES."""
    if size > reader_caps.MAX_CHUNK_BYTES:
        raise Unreadable(f"declares {size} bytes uncompressed, over the {reader_caps.MAX_CHUNK_BYTES} byte cap "
                         "(reader_caps.MAX_CHUNK_BYTES): not decompressed")


def _inflate(chunk: Chunk) -> bytes | bytearray:
    """A chunk's data decompressed into at most the size it declares (and refused if it declares
    more than the cap), so a decompression bomb costs no more than an honest chunk of that size."""
    size = chunk.uncompressed_size
    check_declared(size)
    if not chunk.compression:
        data: bytes | bytearray = chunk.data
    else:
        try:
            if chunk.compression == "zstd":
                data = _unzstd(chunk.data, size)
            elif chunk.compression == "lz4":
                data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
            else:
                raise Unreadable(f"compression {printable(chunk.compression)!r} unknown")
        except Unreadable:
            raise
        except Exception as error:  # zstd/lz4 errors: damage
            raise Unreadable(f"{chunk.compression}: {printable(' '.join(str(error).split()))[:160]}") from None
    if len(data) != size:
        more = "more than" if len(data) > size else f"{len(data)} bytes, not"
        raise Unreadable(f"{chunk.compression or 'uncompressed'}: {more} the {size} bytes it declares")
    return data


def _unzstd(data: bytes, size: int) -> bytes | bytearray:
    """zstd data inflated to at most size + 1 bytes (one more than declared means a bomb). In one
    call where the frame header states the declared size (zstd then writes no more than that),
    else a block at a time, so memory grows with what the data holds, not with what it claims."""
    if zstandard.frame_content_size(data) == size:
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    out = bytearray()
    with zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True) as reader:
        while len(out) <= size:
            block = reader.read(min(1 << 20, size + 1 - len(out)))
            if not block:
                break
            out += block
    return out


def open_chunk(chunk: Chunk, skip: set[int] | frozenset[int] = frozenset()) -> tuple[list[Any], str | None]:
    """The records inside a chunk, its size and CRC checked (Unreadable if either fails or it will
    not decompress), and what ends them early if one is misframed (else None).

    Messages on the channels in `skip` are passed over unparsed (a reader of some topics does not
    pay for the others); only well-formed ones, so damage is found as before, and a channel record
    inside the chunk takes its id off the list (the channel may be redefined here)."""
    data = _inflate(chunk)
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise Unreadable("CRC mismatch")
    view = memoryview(data)
    records: list[Any] = []
    pos, n = 0, len(data)
    while pos < n:
        if pos + RECORD_HEAD.size > n:
            return records, f"a record header cut off at byte {pos} of its {n}"
        opcode, length = RECORD_HEAD.unpack_from(view, pos)
        body = pos + RECORD_HEAD.size
        if length > n - body:
            return records, f"a {record_name(opcode)} at byte {pos} of its {n} claims {length} bytes"
        if opcode == _MESSAGE and length >= _MESSAGE_HEAD.size:  # (a shorter one is damage: read below)
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(view, body)
            if channel_id not in skip:
                records.append(Message(channel_id=channel_id, log_time=log_time, publish_time=publish_time,
                                       sequence=sequence, data=bytes(view[body + _MESSAGE_HEAD.size:body + length])))
            pos = body + length
            continue
        read = _IN_CHUNKS.get(opcode)
        if read is not None:
            try:
                records.append(read(ReadDataStream(_Slice(view, body, body + length)), length))
            except (EndOfFile, struct.error, UnicodeDecodeError, ValueError) as error:
                return records, f"a damaged {record_name(opcode)} at byte {pos} ({type(error).__name__})"
            if opcode == _CHANNEL and records[-1].id in skip:
                skip = set(skip) - {records[-1].id}
        pos = body + length
    return records, None
