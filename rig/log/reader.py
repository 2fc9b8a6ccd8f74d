"""Read a run's MCAP log (or a foreign one) back: metadata, attachments, summary, frames, messages.

Everything streams: messages are read in file order one chunk at a time (for rig logs and
rosbag2 that is time order within a topic), so memory stays constant however long the log. Times
come back on the rig clock: t = (time_ns - time_offset_ns) / 1e9 with the offset from the log's
`clock` metadata record; foreign logs have none, so their t is Unix time in s. A frame's time is
its message's own stamp (Foxglove `timestamp`, ROS 2 `header.stamp`) where it has one, else its
log time (`frame_time_source` says which); rig writes the two equal. Frames are not re-ordered:
a caller that needs time order sorts. Frame.device_t is publish_time in s where it differs from
log_time, else None.

Damage is survived, not fatal: what cannot be read is skipped and described in `losses`, one line
per damaged part. A complete log is read chunk by chunk through its index, so a chunk that fails
its CRC or will not decompress costs only its own messages (counted from its message indexes). A
log without a usable index (the process crashed, or the summary is damaged) is scanned record by
record up to the last complete one. A record header that makes no sense (an unknown opcode, a
length running past the end) does not end the scan: it searches on for the next whole chunk (a
plausible chunk header whose data decompresses and passes its CRC) and resumes there, reporting
the bytes it skipped. Only chunks are searched for: messages live in them (and, in rig logs and
most others, the schema and channel records too), and a chunk's CRC makes a false find all but
impossible; metadata or attachments in the skipped bytes are lost with them. If no chunk follows,
the bytes after the damage are reported lost. (A damaged length that still fits in the file
frames garbage until a header makes no sense; the search starts there.) verify() reads every chunk
of a complete log, whose summary() and metadata() read only its index. A message that will not
decode is skipped and counted per topic. Only a file that is not MCAP at all, an image encoding
rig does not read, or an image topic with no readable frame raise LogError (bad input), naming
the path.

Iterators open their own file handle, so several may run interleaved (e.g. frames beside
messages) and each stays valid until exhausted.
"""
from __future__ import annotations

import json
import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterator

from google.protobuf.json_format import MessageToDict
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header,
                          McapRecord, Message, MessageIndex, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)
from mcap.stream_reader import MAGIC_SIZE, CRCValidationError, breakup_chunk
from mcap.summary import Summary
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from drivers.interfaces import Frame
from rig.log import image_codecs, topics
from rig.log.writer import JSON_KEYS

_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
_FOOTER_SIZE = _RECORD_HEAD.size + 8 + 8 + 4
_OPCODES = {int(op) for op in Opcode}
_READERS: dict[int, Callable[[ReadDataStream, int], McapRecord]] = {
    Opcode.HEADER: lambda s, n: Header.read(s), Opcode.FOOTER: lambda s, n: Footer.read(s),
    Opcode.SCHEMA: lambda s, n: Schema.read(s), Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.MESSAGE: Message.read, Opcode.CHUNK: lambda s, n: Chunk.read(s),
    Opcode.MESSAGE_INDEX: lambda s, n: MessageIndex.read(s), Opcode.CHUNK_INDEX: lambda s, n: ChunkIndex.read(s),
    Opcode.ATTACHMENT: lambda s, n: Attachment.read(s),
    Opcode.ATTACHMENT_INDEX: lambda s, n: AttachmentIndex.read(s),
    Opcode.STATISTICS: lambda s, n: Statistics.read(s), Opcode.METADATA: lambda s, n: Metadata.read(s),
    Opcode.METADATA_INDEX: lambda s, n: MetadataIndex.read(s),
    Opcode.SUMMARY_OFFSET: lambda s, n: SummaryOffset.read(s), Opcode.DATA_END: lambda s, n: DataEnd.read(s),
}
_MESSAGE_RECORDS = frozenset({Opcode.CHUNK, Opcode.MESSAGE_INDEX, Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL})
# a chunk record up to its compression name: opcode, length, message start/end time, uncompressed
# size and CRC, compression name length; then the name and the length of the compressed data
_CHUNK_HEAD = struct.Struct("<BQQQQII")
_CHUNK_FIELDS = _CHUNK_HEAD.size - _RECORD_HEAD.size + 8  # a chunk's body bytes besides name and data
_COMPRESSIONS = frozenset({b"", b"lz4", b"zstd"})
# where a chunk may start: its opcode, then after 36 bytes of lengths, times and CRC a known
# compression name (a regex, so the bytes that cannot be one are passed over in C, not Python)
_CHUNK_START = re.compile(rb"\x06.{36}(?:\0\0\0\0|\x03\0\0\0lz4|\x04\0\0\0zstd)", re.DOTALL)
_SEARCH_BLOCK = 1 << 20  # bytes searched at a time for a chunk to resume a scan at


class LogError(ValueError):
    """The log cannot be read as asked: missing, not MCAP, unreadable, or no such topic (bad input)."""


class _Unreadable(Exception):
    """A record that cannot be read; str() says why."""


class _Stop(Exception):
    """A record header at pos that makes no sense, or a record cut off by the end of the file:
    nothing after pos can be framed."""

    def __init__(self, pos: int, opcode: int | None, reason: str, cut: bool) -> None:
        super().__init__(reason)
        self.pos, self.opcode, self.cut = pos, opcode, cut


class _Bounded:
    """A file view whose read(n) returns exactly n bytes before `end` or raises EndOfFile, so a
    damaged length inside a record can neither read past the record nor allocate more than it holds."""

    def __init__(self, file: BinaryIO, end: int) -> None:
        self._file = file
        self._left = end - file.tell()

    def read(self, n: int) -> bytes:
        if n > self._left:
            raise EndOfFile()
        self._left -= n
        return self._file.read(n)


@dataclass
class _LostChunk:
    """A chunk that could not be read, and what its message indexes say it held."""

    offset: int
    reason: str
    start: int | None = None  # log time ns of its first and last message
    end: int | None = None
    counts: dict[int, int] | None = field(default_factory=dict)  # channel id -> messages; None: unknown


class LogReader:
    """One MCAP log file, read with a context manager: ``with LogReader(path) as log: ...``.

    After reading, `losses` lists what could not be read (human-readable lines, each once) and
    `frame_time_source` says where the last frames() stream took Frame.t from: "header stamp",
    "log time", or "header stamp, log time where absent".
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")
        except FileNotFoundError:
            raise LogError(f"{self.path}: no such file") from None
        except IsADirectoryError:
            raise LogError(f"{self.path}: is a directory, not an MCAP log") from None
        except OSError as error:
            raise LogError(f"{self.path}: cannot open: {error.strerror}") from None
        self._size = os.fstat(self._file.fileno()).st_size
        head = self._file.read(MAGIC_SIZE)
        if head != _MAGIC:
            self._file.close()
            what = "the file is empty" if not head else f"it starts with {head[:8]!r}"
            raise LogError(f"{self.path}: not an MCAP file ({what})")
        self.frame_time_source: str | None = None
        # described once, however often the log is read; callables: lines quoting times, formatted
        # when asked for, as the clock offset is only known once the metadata has been read
        self._lost: dict[object, str | Callable[[], str]] = {}
        self._skipped: dict[object, tuple[int, str]] = {}  # counted: the most one read found
        self._resumes: dict[tuple, int | None] = {}  # (stopped at, last chunk) -> resumed at (None: rest lost)
        self._complete = self._size >= 2 * MAGIC_SIZE and self._tail() == _MAGIC
        self._end = self._size - MAGIC_SIZE if self._complete else self._size  # where records stop
        self._index = self._read_index()
        self._summary: dict | None = None
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._factories = (ProtobufDecoderFactory(), Ros2DecoderFactory())
        self._offset_ns = self._time_offset_ns()

    @property
    def complete(self) -> bool:
        """True if the log was closed cleanly (it ends with the closing magic)."""
        return self._complete

    @property
    def losses(self) -> list[str]:
        """What could not be read so far, one line per damaged part (empty for a sound log)."""
        return [*(line() if callable(line) else line for line in self._lost.values()),
                *(line for _, line in self._skipped.values())]

    # -- whole-file information -----------------------------------------------------------

    def metadata(self) -> dict[str, dict]:
        """name -> values, JSON-encoded values decoded; records of one name merge in file order.
        A value that does not decode is left out (and listed in losses)."""
        merged: dict[str, dict] = {}
        for record in self._metadata_records():
            merged.setdefault(record.name, {}).update(self._metadata_values(record))
        return merged

    def attachments(self) -> list[tuple[str, str, bytes]]:
        """(name, media_type, data) of every attachment whose CRC holds, in file order."""
        return [(a.name, a.media_type, a.data) for a in self._attachment_records()]

    def verify(self) -> list[str]:
        """Read every chunk and attachment, checking CRCs and decompression, and return losses.

        summary() and metadata() of a complete log read only its index, so they cannot see a
        chunk that went bad; this reads the whole file, one record in memory at a time. Message
        payloads are not decoded: that is the container checked, not the messages."""
        for _ in self._messages(None):
            pass
        for _ in self._attachment_records():
            pass
        return self.losses

    def summary(self) -> dict:
        """Topics with schema names and message counts, start/end (rig clock s), duration (s).

        From the index of a complete log; a log without a usable index is scanned once.
        Keys: path, complete, topics [{topic, schema, encoding, count}], messages, start, end,
        duration, time_offset (add it to start/end for log time, Unix time for rig runs).
        """
        if self._summary is None:
            index = self._index
            if index is not None and index.statistics is not None:
                stats = index.statistics
                counts = dict(stats.channel_message_counts)
                channels, schemas = index.channels, index.schemas
                span = (stats.message_start_time, stats.message_end_time) if stats.message_count else None
            else:
                channels, schemas, counts, span = self._scan_counts()
            listed = [{"topic": c.topic, "schema": schemas[c.schema_id].name if c.schema_id in schemas else "",
                       "encoding": c.message_encoding, "count": counts.get(c.id, 0)}
                      for c in sorted(channels.values(), key=lambda c: c.id)]
            start, end = (self._t(span[0]), self._t(span[1])) if span else (None, None)
            self._summary = {
                "path": str(self.path), "complete": self.complete, "topics": listed,
                "messages": sum(t["count"] for t in listed), "start": start, "end": end,
                "duration": end - start if span else 0.0, "time_offset": self._offset_ns / 1e9,
            }
        return self._summary

    # -- message streams ------------------------------------------------------------------

    def frames(self, topic: str | None = None) -> Iterator[Frame]:
        """Decoded frames of an image topic (default: /camera/image, or the log's only image
        topic), streamed in file order. Frame.seq is the message's sequence number where it
        increases (rig logs), else the frame's count (foreign logs often leave it 0). mono16 frames
        come as mono8 (image_codecs.Mono16Scaler, one map for the whole stream).

        A frame that will not decode is skipped and counted in losses; an unsupported encoding
        on the first frame, or no readable frame where the log had some, raises LogError."""
        topic = self._image_topic(topic)
        to_8bit = image_codecs.Mono16Scaler()
        skipped = _Skips(self)
        last_seq = -1
        sources: set[str] = set()
        for schema, channel, message in self._messages(topic):
            to_message, to_image = self._decoder(schema, channel), self._image_decoder(schema, topic)
            try:
                decoded = to_message(message.data)
                image, encoding = to_8bit(*to_image(decoded))
            except image_codecs.UnsupportedImage as error:
                if not sources:  # how the log is written, not damage: say so at once
                    raise LogError(f"{self.path}: {topic}: {error}") from None
                skipped.undecodable(topic, self._t(message.log_time), error)
                continue
            except Exception as error:  # a damaged payload: protobuf, CDR or image codec errors
                skipped.undecodable(topic, self._t(message.log_time), error)
                continue
            stamp = image_codecs.stamp_ns(decoded)
            sources.add("header stamp" if stamp is not None else "log time")
            self.frame_time_source = ("header stamp, log time where absent" if len(sources) > 1
                                      else next(iter(sources)))
            seq = message.sequence if message.sequence > last_seq else last_seq + 1
            last_seq = seq
            device_t = message.publish_time / 1e9 if message.publish_time != message.log_time else None
            yield Frame(image=image, t=self._t(message.log_time if stamp is None else stamp), seq=seq,
                        device_t=device_t, encoding=encoding)
        if not sources and (skipped or self._lost):
            raise LogError(f"{self.path}: no readable frame on {topic}{self._damage_note()}")

    def messages(self, topic: str) -> Iterator[tuple[float, dict]]:
        """(t, payload) per message of a JSON topic, streamed; protobuf topics (e.g. /events,
        /camera/annotations) come as dicts with the proto field names (MessageToDict). A message
        that will not decode is skipped and counted in losses."""
        self._require_topic(topic)
        decoders: dict[int, Callable[[bytes], Any]] = {}
        skipped = _Skips(self)
        for schema, channel, message in self._messages(topic):
            decode = decoders.get(channel.id)
            if decode is None:
                decode = decoders[channel.id] = self._payload_decoder(schema, channel)
            try:
                payload = decode(message.data)
            except Exception as error:  # a damaged payload: JSON or protobuf errors
                skipped.undecodable(topic, self._t(message.log_time), error)
                continue
            yield self._t(message.log_time), payload

    # -- lifecycle ------------------------------------------------------------------------

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- records ----------------------------------------------------------------------------

    def _tail(self) -> bytes:
        self._file.seek(-MAGIC_SIZE, os.SEEK_END)
        return self._file.read(MAGIC_SIZE)

    def _record(self, file: BinaryIO, offset: int, opcode: int, length: int) -> McapRecord:
        """The record whose body (length bytes) follows its header at offset; _Unreadable if the
        body does not parse as that record, or an attachment fails its CRC."""
        file.seek(offset + _RECORD_HEAD.size)
        try:
            record = _READERS[opcode](ReadDataStream(_Bounded(file, offset + _RECORD_HEAD.size + length)), length)
        except (EndOfFile, struct.error, UnicodeDecodeError, ValueError) as error:
            raise _Unreadable(f"damaged {_name(opcode)} record ({type(error).__name__})") from None
        if isinstance(record, Attachment):
            _check_attachment(file, offset, record)
        return record

    def _record_at(self, file: BinaryIO, offset: int, opcode: int, length: int | None = None) -> McapRecord:
        """The record an index points to at offset, which must be of that opcode (and length)."""
        file.seek(offset)
        head = file.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            raise _Unreadable("index points past the end of the file")
        found, body = _RECORD_HEAD.unpack(head)
        if found != opcode or (length is not None and _RECORD_HEAD.size + body != length) \
                or offset + _RECORD_HEAD.size + body > self._end:
            raise _Unreadable("record header damaged")
        return self._record(file, offset, opcode, body)

    def _headers(self, file: BinaryIO, start: int, end: int) -> Iterator[tuple[int, int, int]]:
        """(offset, opcode, length) of each record from start to end in file order. Raises _Stop
        at a header that makes no sense or a record that runs past the end."""
        pos = start
        while pos < end:
            file.seek(pos)
            head = file.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                raise _Stop(pos, None, "a record header cut off", cut=not self._complete)
            opcode, length = _RECORD_HEAD.unpack(head)
            if opcode not in _OPCODES and opcode < 0x80:  # 0x80 and up: private records, skipped
                raise _Stop(pos, opcode, f"opcode 0x{opcode:02x}", cut=False)
            if pos + _RECORD_HEAD.size + length > end:
                raise _Stop(pos, opcode, f"{_name(opcode)} of {length} bytes runs past the end",
                            cut=not self._complete)
            yield pos, opcode, length
            pos += _RECORD_HEAD.size + length

    def _stopped(self, file: BinaryIO, stop: _Stop) -> str | Callable[[], str]:
        """The loss line for the end of a scan: a cut file (no closing magic), or damage."""
        rest = self._end - stop.pos
        if not stop.cut:
            return f"record header at byte {stop.pos} damaged ({stop}): the remaining {rest} bytes unreadable, lost"
        cut = f"file cut short (not closed cleanly): the last {rest} bytes"
        if stop.opcode == Opcode.CHUNK and rest >= _RECORD_HEAD.size + 16:
            start, end = _chunk_times(file, stop.pos)
            return lambda: f"{cut}, a partly written chunk{self._span(start, end)}, unreadable, lost"
        return f"{cut}, a partly written record, unreadable, lost"

    def _scanned(self, wanted: set[int]) -> Iterator[tuple[int, McapRecord | _LostChunk]]:
        """(offset, record) of the wanted opcodes in file order, by a scan of the data section (a
        log without a usable index). Damage is noted in losses; a chunk that will not parse comes
        as a _LostChunk."""
        last_chunk: int | None = None  # offset of the last chunk framed, for the times a gap spans
        with open(self.path, "rb") as file:
            pos: int | None = MAGIC_SIZE
            while pos is not None:
                try:
                    for offset, opcode, length in self._headers(file, pos, self._end):
                        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                            return
                        if opcode == Opcode.CHUNK:
                            last_chunk = offset
                        if opcode not in wanted:
                            continue
                        try:
                            yield offset, self._record(file, offset, opcode, length)
                        except _Unreadable as error:
                            if opcode == Opcode.CHUNK:
                                yield offset, _LostChunk(offset, str(error))
                            elif opcode != Opcode.MESSAGE_INDEX:  # only ever read to count a lost chunk
                                self._skip_record(offset, opcode, error)
                    return
                except _Stop as stop:
                    pos = self._resume(file, stop, last_chunk)

    def _resume(self, file: BinaryIO, stop: _Stop, last_chunk: int | None) -> int | None:
        """Where a scan stopped by a senseless header resumes: the first whole chunk after the last
        chunk it framed, the bytes skipped noted in losses; None if none follows (the rest noted
        lost). The search starts there, not at the stop: a damaged length that still fits in the
        file sends the scan into later data, where it stops only after the chunks in between.
        Each scan resumes past its last chunk, so it always gets further. Found once per log, as
        every read of a log without an index scans it (metadata, frames, counts)."""
        key = (stop.pos, last_chunk)
        if key not in self._resumes:
            start = (MAGIC_SIZE if last_chunk is None else last_chunk) + 1
            resume = self._resumes[key] = self._next_chunk(file, start)
            self._lost[("header", stop.pos)] = (self._stopped(file, stop) if resume is None
                                                else self._skipped_line(file, stop, last_chunk, resume))
        return self._resumes[key]

    def _skipped_line(self, file: BinaryIO, stop: _Stop, last_chunk: int | None, resume: int) -> Callable[[], str]:
        """The loss line for bytes a scan skipped: where, and the log times the gap spans (from
        the end of the last chunk before it to the start of the chunk after), so what it held."""
        before = _chunk_times(file, last_chunk)[1] if last_chunk is not None else None
        after = _chunk_times(file, resume)[0]

        def line() -> str:
            span = (f"t {self._t(before):.2f}-{self._t(after):.2f} s" if before is not None
                    else f"before t {self._t(after):.2f} s")
            skipped = (f"bytes {stop.pos}-{resume - 1} skipped" if resume > stop.pos
                       else f"the records after the chunk at byte {last_chunk} misframed")
            return (f"record header at byte {stop.pos} damaged ({stop}): {skipped}, "
                    f"scanning resumed at the next chunk (byte {resume}); any messages logged {span} lost")
        return line

    def _next_chunk(self, file: BinaryIO, start: int) -> int | None:
        """The offset of the first whole chunk at or after start, or None. Searched a block at a
        time (memory stays bounded); a candidate must match _CHUNK_START and then the chunk
        header's internal consistency, which rules out nearly every stray 0x06 byte before any
        chunk data is read and decompressed."""
        pos = start
        while pos < self._end:
            file.seek(pos)
            block = file.read(min(_SEARCH_BLOCK + _CHUNK_HEAD.size + 4 + 8, self._end - pos))
            found = _CHUNK_START.search(block)
            while found is not None and found.start() < _SEARCH_BLOCK:
                i = found.start()
                length = _chunk_length(block, i, self._end - pos - i)
                if length is not None and self._whole_chunk(file, pos + i, length):
                    return pos + i
                found = _CHUNK_START.search(block, i + 1)
            pos += _SEARCH_BLOCK
        return None

    def _whole_chunk(self, file: BinaryIO, offset: int, length: int) -> bool:
        """True if the chunk at offset reads, decompresses and passes its CRC."""
        try:
            _open_chunk(self._record(file, offset, Opcode.CHUNK, length))
        except _Unreadable:
            return False
        return True

    def _indexed_records(self, indexes: list, opcode: int) -> Iterator[McapRecord]:
        """The records an index points to (metadata, attachments); damaged ones noted and skipped."""
        with open(self.path, "rb") as file:
            for entry in indexes:
                try:
                    yield self._record_at(file, entry.offset, opcode, entry.length)
                except _Unreadable as error:
                    self._skip_record(entry.offset, opcode, error)

    def _skip_record(self, offset: int, opcode: int, error: _Unreadable) -> None:
        self._lost[offset] = f"{_name(opcode)} record at byte {offset} unreadable ({error}): skipped"

    def _attachment_records(self) -> Iterator[Attachment]:
        if self._index is not None:
            records = self._indexed_records(self._index.attachment_indexes, Opcode.ATTACHMENT)
        else:
            records = (r for _, r in self._scanned({Opcode.ATTACHMENT}))
        return (r for r in records if isinstance(r, Attachment))

    def _metadata_records(self) -> Iterator[Metadata]:
        if self._index is not None:
            records = self._indexed_records(self._index.metadata_indexes, Opcode.METADATA)
        else:
            records = (r for _, r in self._scanned({Opcode.METADATA}))
        return (r for r in records if isinstance(r, Metadata))

    def _metadata_values(self, record: Metadata) -> dict:
        values = dict(record.metadata)
        try:
            encoded = json.loads(values.pop(JSON_KEYS, "[]"))
        except ValueError:
            encoded = []
            self._lost[("metadata", record.name)] = (f"metadata {record.name!r}: the list of JSON values is "
                                                     "unreadable: values left as text")
        for key in encoded if isinstance(encoded, list) else ():
            try:
                values[key] = json.loads(values[key])
            except (KeyError, TypeError, ValueError):
                values.pop(key, None)
                self._lost[("metadata", record.name, str(key))] = (f"metadata {record.name!r}: value of "
                                                                   f"{key!r} unreadable: skipped")
        return values

    # -- the index ----------------------------------------------------------------------------

    def _read_index(self) -> Summary | None:
        """The summary section of a complete log, its CRC checked; None (scan instead) where
        there is none or it is damaged (noted in losses)."""
        if not self._complete or self._size < 2 * MAGIC_SIZE + _FOOTER_SIZE:
            return None
        footer_at = self._end - _FOOTER_SIZE
        try:
            footer = self._record_at(self._file, footer_at, Opcode.FOOTER, _FOOTER_SIZE)
            assert isinstance(footer, Footer)
            if footer.summary_start == 0:
                return None  # written without one: nothing lost
            if not MAGIC_SIZE <= footer.summary_start <= footer_at:
                raise _Unreadable("footer damaged")
            crc_end = footer_at + _FOOTER_SIZE - 4  # the CRC covers the footer's fields before it
            if footer.summary_crc and footer.summary_crc != self._crc(footer.summary_start, crc_end):
                raise _Unreadable("CRC mismatch")
            summary = Summary()
            for offset, opcode, length in self._headers(self._file, footer.summary_start, footer_at):
                if opcode in _READERS:
                    _add_to_summary(summary, self._record(self._file, offset, opcode, length))
        except (_Unreadable, _Stop) as error:
            reason = f"record header at byte {error.pos} damaged" if isinstance(error, _Stop) else str(error)
            self._lost["summary"] = f"index (summary section) unreadable ({reason}): the log is read by scanning"
            return None
        return summary if summary.chunk_indexes else None

    def _crc(self, start: int, end: int) -> int:
        crc = 0
        self._file.seek(start)
        while start < end:
            block = self._file.read(min(1 << 20, end - start))
            crc = zlib.crc32(block, crc)
            start += len(block)
        return crc

    # -- messages -----------------------------------------------------------------------------

    def _chunks(self, channel_ids: set[int] | None) -> Iterator[McapRecord]:
        """The records of every chunk (of one of these channels) in file order: through the index
        where there is one, else by a scan. A chunk that cannot be read is noted in losses."""
        if self._index is None:
            yield from self._scanned_chunks()
            return
        chunk_indexes = sorted(self._index.chunk_indexes, key=lambda c: c.chunk_start_offset)
        with open(self.path, "rb") as file:
            for chunk_index in chunk_indexes:
                if channel_ids and chunk_index.message_index_offsets \
                        and not channel_ids & chunk_index.message_index_offsets.keys():
                    continue
                try:
                    records = _open_chunk(self._record_at(file, chunk_index.chunk_start_offset, Opcode.CHUNK,
                                                          chunk_index.chunk_length))
                except _Unreadable as error:
                    self._lose_chunk(_LostChunk(chunk_index.chunk_start_offset, str(error),
                                                chunk_index.message_start_time, chunk_index.message_end_time,
                                                self._indexed_counts(file, chunk_index)), self._index.channels)
                    continue
                yield from records

    def _indexed_counts(self, file: BinaryIO, chunk_index: ChunkIndex) -> dict[int, int] | None:
        """Messages per channel in a chunk, from its message indexes; None if they are damaged too."""
        try:
            return {channel: len(self._record_at(file, offset, Opcode.MESSAGE_INDEX).records)  # type: ignore
                    for channel, offset in chunk_index.message_index_offsets.items()} or None
        except _Unreadable:
            return None

    def _scanned_chunks(self) -> Iterator[McapRecord]:
        """Scan mode: the records of each chunk, and any records outside chunks. A chunk that
        cannot be read is noted once the message indexes after it have said what it held."""
        channels: dict[int, Channel] = {}
        lost: _LostChunk | None = None
        for offset, record in self._scanned(set(_MESSAGE_RECORDS)):
            if isinstance(record, MessageIndex) and lost is not None and lost.counts is not None:
                lost.counts[record.channel_id] = len(record.records)
                continue
            if lost is not None:
                self._lose_chunk(lost, channels)
                lost = None
            if isinstance(record, _LostChunk):
                lost = record
                continue
            if isinstance(record, Chunk):
                try:
                    records = _open_chunk(record)
                except _Unreadable as error:
                    lost = _LostChunk(offset, str(error), record.message_start_time, record.message_end_time)
                    continue
            elif isinstance(record, MessageIndex):
                continue
            else:
                records = [record]
            for inner in records:
                if isinstance(inner, Channel):
                    channels[inner.id] = inner
            yield from records
        if lost is not None:
            self._lose_chunk(lost, channels)

    def _lose_chunk(self, lost: _LostChunk, channels: dict[int, Channel]) -> None:
        if lost.counts:
            per_topic = ", ".join(f"{n} {channels[c].topic if c in channels else f'on channel {c}'}"
                                  for c, n in sorted(lost.counts.items()))
            held = f"{sum(lost.counts.values())} messages ({per_topic})"
        else:
            held = "its messages"
        self._lost[lost.offset] = lambda: (f"chunk at byte {lost.offset} unreadable ({lost.reason}): {held}"
                                           f"{self._span(lost.start, lost.end)}, lost")

    def _span(self, start: int | None, end: int | None) -> str:
        if start is None:
            return ""
        return f", t {self._t(start):.2f}-{self._t(start if end is None else end):.2f} s"

    def _messages(self, topic: str | None) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Every message (of topic, if given) with its schema and channel, in file order. Messages
        whose channel or schema record was lost are skipped and counted."""
        index = self._index
        schemas: dict[int, Schema] = dict(index.schemas) if index else {}
        channels: dict[int, Channel] = dict(index.channels) if index else {}
        # chunks are skipped when their index says they hold none of the topic's channels
        wanted = {c.id for c in channels.values() if c.topic == topic} if topic is not None else None
        skipped = _Skips(self)
        for record in self._chunks(wanted):
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    skipped.add(("channel", record.channel_id), lambda n, c=record.channel_id: (
                        f"{n} message(s) on channel {c}, whose channel record was lost: skipped, lost"))
                    continue
                if topic is not None and channel.topic != topic:
                    continue
                schema = schemas.get(channel.schema_id)
                if channel.schema_id != 0 and schema is None:
                    skipped.add(("schema", channel.topic), lambda n, name=channel.topic: (
                        f"{n} {name} message(s), whose schema record was lost: skipped, lost"))
                    continue
                yield schema, channel, record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Schema):
                schemas[record.id] = record

    def _scan_counts(self) -> tuple[dict[int, Channel], dict[int, Schema], dict[int, int], tuple | None]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        counts: dict[int, int] = {}
        start = end = None
        for schema, channel, message in self._messages(None):
            channels.setdefault(channel.id, channel)
            if schema is not None:
                schemas.setdefault(schema.id, schema)
            counts[channel.id] = counts.get(channel.id, 0) + 1
            start = message.log_time if start is None else min(start, message.log_time)
            end = message.log_time if end is None else max(end, message.log_time)
        return channels, schemas, counts, (start, end) if start is not None else None

    # -- decoding -----------------------------------------------------------------------------

    def _time_offset_ns(self) -> int:
        clock = self.metadata().get("clock", {})
        exact = clock.get("time_offset_ns")
        if isinstance(exact, int):
            return exact
        seconds = clock.get("time_offset", 0.0)
        return round(seconds * 1e9) if isinstance(seconds, (int, float)) else 0

    def _t(self, ns: int) -> float:
        return (ns - self._offset_ns) / 1e9

    def _payload_decoder(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        if channel.message_encoding == "json":
            return json.loads
        if channel.message_encoding == "protobuf":
            to_message = self._decoder(schema, channel)
            return lambda data: MessageToDict(to_message(data), preserving_proto_field_name=True)
        raise LogError(f"{self.path}: {channel.topic} has message encoding {channel.message_encoding!r}; "
                       "messages() reads json and protobuf topics")

    def _image_decoder(self, schema: Schema | None, topic: str) -> image_codecs.ImageDecoder:
        decode = image_codecs.decoder_for(schema.name if schema else "")
        if decode is None:
            raise LogError(f"{self.path}: {topic} has a channel with schema "
                           f"{schema.name if schema else 'none'!r}, not an image schema")
        return decode

    def _decoder(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        decoder = self._decoders.get(channel.id)
        if decoder is None:
            for factory in self._factories:
                try:
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                except Exception as error:  # a schema the factory cannot parse (damaged or foreign)
                    raise LogError(f"{self.path}: {channel.topic}: schema {schema.name if schema else ''!r} "
                                   f"unreadable: {error}") from None
                if decoder is not None:
                    break
            else:
                raise LogError(f"{self.path}: {channel.topic}: no decoder for message encoding "
                               f"{channel.message_encoding!r} with schema "
                               f"{schema.encoding if schema else 'none'!r}")
            self._decoders[channel.id] = decoder
        return decoder

    # -- topics -------------------------------------------------------------------------------

    def _topic_list(self) -> str:
        return ", ".join(t["topic"] for t in self.summary()["topics"]) or "none"

    def _damage_note(self) -> str:
        """For an error that damage may explain: the first loss, and how many more."""
        losses = self.losses
        if not losses:
            return ""
        more = f" (and {len(losses) - 1} more)" if len(losses) > 1 else ""
        return f"; damaged log: {losses[0]}{more}"

    def _require_topic(self, topic: str) -> dict:
        for listed in self.summary()["topics"]:
            if listed["topic"] == topic:
                return listed
        raise LogError(f"{self.path}: no topic {topic!r} (topics: {self._topic_list()}){self._damage_note()}")

    def _image_topic(self, topic: str | None) -> str:
        if topic is not None:
            schema = self._require_topic(topic)["schema"]
            if image_codecs.decoder_for(schema) is None:
                raise LogError(f"{self.path}: {topic} has schema {schema!r}, not an image schema "
                               f"(readable: {', '.join(image_codecs.image_schemas())})")
            return topic
        found = [t["topic"] for t in self.summary()["topics"]
                 if image_codecs.decoder_for(t["schema"]) is not None]
        if topics.IMAGE.name in found:
            return topics.IMAGE.name
        if len(found) == 1:
            return found[0]
        if not found:
            raise LogError(f"{self.path} has no image topic (topics: {self._topic_list()}){self._damage_note()}")
        raise LogError(f"{self.path} has several image topics ({', '.join(found)}): choose one")


class _Skips:
    """Messages one read skipped, counted by kind, for losses: one line per kind holding the
    largest count any read found (a log is often read more than once)."""

    def __init__(self, reader: LogReader) -> None:
        self._reader = reader
        self._counts: dict[object, int] = {}
        self._lines: dict[object, Callable[[int], str]] = {}

    def add(self, key: object, line: Callable[[int], str]) -> None:
        """One more message of this kind; line(n) describes n of them (the first one's is kept)."""
        n = self._counts[key] = self._counts.get(key, 0) + 1
        line = self._lines.setdefault(key, line)
        if n > self._reader._skipped.get(key, (0, ""))[0]:
            self._reader._skipped[key] = (n, line(n))

    def undecodable(self, topic: str, t: float, error: Exception) -> None:
        why = _one_line(error)
        self.add((topic, "undecodable"),
                 lambda n: f"{n} {topic} message(s) undecodable (first at t {t:.2f} s: {why}): skipped, lost")

    def __bool__(self) -> bool:
        return bool(self._counts)


def _one_line(error: Exception) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= 120 else text[:117] + "..."


def _name(opcode: int | None) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode 0x{opcode:02x} record" if opcode is not None else "record"


def _check_attachment(file: BinaryIO, offset: int, attachment: Attachment) -> None:
    """An attachment's CRC covers its fields from log_time through data (0: not written)."""
    body = file.tell() - offset - _RECORD_HEAD.size
    file.seek(offset + _RECORD_HEAD.size + body - 4)
    (stored,) = struct.unpack("<I", file.read(4))
    if stored:
        file.seek(offset + _RECORD_HEAD.size)
        if zlib.crc32(file.read(body - 4)) != stored:
            raise _Unreadable("CRC mismatch")


def _chunk_times(file: BinaryIO, offset: int) -> tuple[int, int]:
    """Log time ns of the first and last message of the chunk at offset, from its header."""
    file.seek(offset + _RECORD_HEAD.size)
    start, end = struct.unpack("<QQ", file.read(16))
    return start, end


def _chunk_length(block: bytes, i: int, room: int) -> int | None:
    """The body length of the chunk whose header starts at block[i], if that header is plausible
    (the record fits in the room left in the file, a known compression, a data length that adds
    up to the record length, times in order), else None: cheap, so stray 0x06 bytes cost little."""
    if i + _CHUNK_HEAD.size > len(block):
        return None
    _, length, start, end, size, _, n = _CHUNK_HEAD.unpack_from(block, i)
    at = i + _CHUNK_HEAD.size
    if n > 4 or start > end or _RECORD_HEAD.size + length > room or at + n + 8 > len(block) \
            or block[at:at + n] not in _COMPRESSIONS:
        return None
    (data,) = struct.unpack_from("<Q", block, at + n)
    if data != length - _CHUNK_FIELDS - n or (n == 0 and size != data):
        return None
    return length


def _open_chunk(chunk: McapRecord) -> list[McapRecord]:
    """The records inside a chunk, its CRC checked; _Unreadable if it fails or will not decompress."""
    assert isinstance(chunk, Chunk)
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except CRCValidationError:
        raise _Unreadable("CRC mismatch") from None
    except Exception as error:  # zstd/lz4 errors, records cut short inside: damage
        raise _Unreadable(f"{chunk.compression or 'uncompressed'}: {_one_line(error)}") from None


def _add_to_summary(summary: Summary, record: McapRecord) -> None:
    if isinstance(record, Statistics):
        summary.statistics = record
    elif isinstance(record, Schema):
        summary.schemas[record.id] = record
    elif isinstance(record, Channel):
        summary.channels[record.id] = record
    elif isinstance(record, ChunkIndex):
        summary.chunk_indexes.append(record)
    elif isinstance(record, AttachmentIndex):
        summary.attachment_indexes.append(record)
    elif isinstance(record, MetadataIndex):
        summary.metadata_indexes.append(record)
