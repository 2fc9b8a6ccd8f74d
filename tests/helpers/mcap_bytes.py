"""MCAP records as raw bytes, so a test can write what no well-behaved writer would: chunks that
lie about their size, indexes that repeat, records that claim more than they hold."""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

MAGIC = b"\x89MCAP0\r\n"
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX, CHUNK_INDEX = 1, 2, 3, 4, 5, 6, 7, 8
METADATA, STATISTICS, DATA_END = 0x0C, 0x0B, 0x0F


def record(opcode: int, body: bytes, length: int | None = None) -> bytes:
    return struct.pack("<BQ", opcode, len(body) if length is None else length) + body


def string(text: str | bytes) -> bytes:
    data = text.encode() if isinstance(text, str) else text
    return struct.pack("<I", len(data)) + data


def string_map(pairs: dict[str, str]) -> bytes:
    body = b"".join(string(k) + string(v) for k, v in pairs.items())
    return struct.pack("<I", len(body)) + body


def schema(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(SCHEMA, struct.pack("<H", schema_id) + string(name) + string(encoding) + string(data))


def channel(channel_id: int, schema_id: int, topic: str, encoding: str) -> bytes:
    return record(CHANNEL, struct.pack("<HH", channel_id, schema_id) + string(topic) + string(encoding)
                  + string_map({}))


def message(channel_id: int, seq: int, log_time: int, data: bytes, length: int | None = None) -> bytes:
    body = struct.pack("<HIQQ", channel_id, seq, log_time, log_time) + data
    return record(MESSAGE, body, length)


def metadata(name: str, values: dict[str, str]) -> bytes:
    return record(METADATA, string(name) + string_map(values))


def chunk(inner: bytes, start: int, end: int, compression: str = "", data: bytes | None = None,
          declared: int | None = None, crc: int | None = None) -> bytes:
    """A chunk of the records `inner`, stored as `data` (default: inner, uncompressed), declaring
    `declared` bytes uncompressed (default: len(inner)) and the CRC of inner."""
    data = inner if data is None else data
    body = (struct.pack("<QQQI", start, end, len(inner) if declared is None else declared,
                        zlib.crc32(inner) if crc is None else crc)
            + string(compression) + struct.pack("<Q", len(data)) + data)
    return record(CHUNK, body)


def chunk_index(start: int, end: int, offset: int, length: int, compression: str = "",
                sizes: tuple[int, int] = (0, 0)) -> bytes:
    body = (struct.pack("<QQQQ", start, end, offset, length) + struct.pack("<I", 0)
            + struct.pack("<Q", 0) + string(compression) + struct.pack("<QQ", *sizes))
    return record(CHUNK_INDEX, body)


def statistics(messages: int, start: int, end: int, counts: dict[int, int], chunks: int) -> bytes:
    per = b"".join(struct.pack("<HQ", c, n) for c, n in counts.items())
    body = (struct.pack("<QHIIIIQQ", messages, 1, len(counts), 0, 0, chunks, start, end)
            + struct.pack("<I", len(per)) + per)
    return record(STATISTICS, body)


@dataclass
class Log:
    """A file built record by record; finish() adds the summary (from `summary`) and footer."""

    parts: list[bytes] = field(default_factory=lambda: [MAGIC, record(HEADER, string("") + string("test"))])

    @property
    def size(self) -> int:
        return sum(map(len, self.parts))

    def add(self, data: bytes) -> int:
        """Append raw record bytes; returns their offset."""
        offset = self.size
        self.parts.append(data)
        return offset

    def finish(self, summary: list[bytes] = ()) -> bytes:
        self.add(record(DATA_END, struct.pack("<I", 0)))
        start = self.size if summary else 0
        for part in summary:
            self.add(part)
        self.add(record(FOOTER, struct.pack("<QQI", start, 0, 0)))
        self.parts.append(MAGIC)
        return b"".join(self.parts)

    def cut(self) -> bytes:
        """The file as a writer killed now leaves it: no data end, summary, footer or magic."""
        return b"".join(self.parts)
