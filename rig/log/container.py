"""MCAP container recovery: a log's records read back whatever happened to the file, each damaged
part described in `losses`, and every claim the file makes bounded before it is acted on.

This knows MCAP, not rig: chunks, indexes, CRCs, resync. What the topics mean is rig.log.reader's;
what is inside one chunk, rig.log.chunks'.

Reading: a complete log is read chunk by chunk through its index, so a chunk that fails its CRC or
will not decompress costs only its own messages (counted from its message indexes). Index entries
are de-duplicated by offset and a chunk overlapping one already read is skipped, so no byte is
decompressed twice. A log without a usable index (the process crashed, or the summary is damaged)
is scanned record by record up to the last complete one. A record header that makes no sense (an
unknown opcode, a length running past the end) does not end the scan: it searches on for the next
whole chunk (a plausible chunk header whose data decompresses and passes its CRC) and resumes
there, reporting the bytes it skipped. Only chunks are searched for: messages live in them (and,
in rig logs and most others, the schema and channel records too), and a chunk's CRC makes a false
find all but impossible; metadata or attachments in the skipped bytes are lost with them. If no
chunk follows, the bytes after the damage are reported lost. (A damaged length that still fits in
the file frames garbage until a header makes no sense; the search starts there.) The records
inside a chunk are framed strictly: one whose length runs past the chunk's data ends the chunk,
and the rest of it is reported lost rather than read as part of that record.

Bounds (rig.log.reader_caps): a chunk is not decompressed when it declares more than MAX_CHUNK_BYTES,
and is decompressed into exactly what it declares, so one that inflates further is refused
without the excess being made; records are read into memory up to MAX_RECORD_BYTES (chunks,
messages, attachments) or MAX_INDEX_RECORD_BYTES (the rest); a message index is only counted; the
summary up to MAX_SUMMARY_BYTES; the search for a chunk to resume at skips holes in sparse files
and gives up after MAX_RESYNC_BYTES. Only regular files are opened, without blocking on a FIFO.
"""
from __future__ import annotations

import errno
import os
import re
import stat
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Callable, Collection, Iterator

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header,
                          McapRecord, Message, Metadata, MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.stream_reader import MAGIC_SIZE
from mcap.summary import Summary

from ground.errors import BadInput, RigError
from rig.log import reader_caps
from rig.log.chunks import RECORD_HEAD as _RECORD_HEAD, Unreadable, check_declared, open_chunk, record_name
from rig.log.text import printable

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_SIZE = _RECORD_HEAD.size + 8 + 8 + 4
_OPCODES = {int(op) for op in Opcode}


@dataclass(frozen=True)
class IndexCount:
    """A message index record, counted only: its channel and how many messages it lists."""

    channel_id: int
    count: int

    @staticmethod
    def read(stream: ReadDataStream) -> IndexCount:
        channel_id = stream.read2()
        return IndexCount(channel_id, stream.read4() // 16)  # entries of (log time, offset)


_READERS: dict[int, Callable[[ReadDataStream, int], Any]] = {
    Opcode.HEADER: lambda s, n: Header.read(s), Opcode.FOOTER: lambda s, n: Footer.read(s),
    Opcode.SCHEMA: lambda s, n: Schema.read(s), Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.MESSAGE: Message.read, Opcode.CHUNK: lambda s, n: Chunk.read(s),
    Opcode.MESSAGE_INDEX: lambda s, n: IndexCount.read(s), Opcode.CHUNK_INDEX: lambda s, n: ChunkIndex.read(s),
    Opcode.ATTACHMENT: lambda s, n: Attachment.read(s),
    Opcode.ATTACHMENT_INDEX: lambda s, n: AttachmentIndex.read(s),
    Opcode.STATISTICS: lambda s, n: Statistics.read(s), Opcode.METADATA: lambda s, n: Metadata.read(s),
    Opcode.METADATA_INDEX: lambda s, n: MetadataIndex.read(s),
    Opcode.SUMMARY_OFFSET: lambda s, n: SummaryOffset.read(s), Opcode.DATA_END: lambda s, n: DataEnd.read(s),
}
_BIG_RECORDS = frozenset({Opcode.CHUNK, Opcode.MESSAGE, Opcode.ATTACHMENT})  # up to MAX_RECORD_BYTES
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
_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


class LogError(BadInput):
    """The log cannot be read as asked: missing, not MCAP, unreadable, or no such topic (bad input)."""


class _Stop(RigError):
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
        if n < 0 or n > self._left:
            raise EndOfFile()
        self._left -= n
        return self._file.read(n)


@dataclass
class LostChunk:
    """A chunk that could not be read, and what its message indexes say it held."""

    offset: int
    reason: str
    start: int | None = None  # log time ns of its first and last message
    end: int | None = None
    counts: dict[int, int] | None = field(default_factory=dict)  # channel id -> messages; None: unknown


def open_regular(path: Path) -> BinaryIO:
    """path opened for reading if it is a regular file; LogError otherwise. Opened non-blocking
    first, so a FIFO (or a device) is refused instead of blocking in open()."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory, not an MCAP log") from None
    except OSError as error:
        raise LogError(f"{path}: cannot open: {error.strerror}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
        raise LogError(f"{path}: is {kind}, not an MCAP log (only regular files are read)")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


class Skips:
    """Messages one read skipped, counted by kind, for losses: one line per kind holding the
    largest count any read found (a log is often read more than once)."""

    def __init__(self, container: Container) -> None:
        self._container = container
        self._counts: dict[object, int] = {}
        self._lines: dict[object, Callable[[int], str]] = {}

    def add(self, key: object, line: Callable[[int], str]) -> None:
        """One more message of this kind; line(n) describes n of them (the first one's is kept)."""
        n = self._counts[key] = self._counts.get(key, 0) + 1
        line = self._lines.setdefault(key, line)
        skipped = self._container._skipped
        if n > skipped.get(key, (0, ""))[0]:
            skipped[key] = (n, line(n))

    def undecodable(self, topic: str, t: float, error: Exception) -> None:
        why = one_line(error)
        self.add((topic, "undecodable"), lambda n: f"{n} {printable(topic)} message(s) undecodable "
                                                   f"(first at t {t:.2f} s: {why}): skipped, lost")

    def __bool__(self) -> bool:
        return bool(self._counts)


class Container:
    """The records of one MCAP file. `losses` lists what could not be read; `offset_ns` is
    subtracted from the log times quoted in them (the reader sets it from the log's clock)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = open_regular(self.path)
        try:
            self._size = os.fstat(self._file.fileno()).st_size
            head = self._file.read(MAGIC_SIZE)
            if head != _MAGIC:
                what = "the file is empty" if not head else f"it starts with {head[:8]!r}"
                raise LogError(f"{self.path}: not an MCAP file ({what})")
        except BaseException:
            self._file.close()
            raise
        self.offset_ns = 0
        # described once, however often the log is read; callables: lines quoting times, formatted
        # when asked for, as the clock offset is only known once the metadata has been read
        self._lost: dict[object, str | Callable[[], str]] = {}
        self._skipped: dict[object, tuple[int, str]] = {}  # counted: the most one read found
        self._resumes: dict[tuple, int | None] = {}  # (stopped at, last chunk) -> resumed at (None: rest lost)
        self._gave_up: set[int] = set()  # stops after which the search for a chunk hit MAX_RESYNC_BYTES
        self._complete = self._size >= 2 * MAGIC_SIZE and self._tail() == _MAGIC
        self._end = self._size - MAGIC_SIZE if self._complete else self._size  # where records stop
        self.index = self._read_index()

    @property
    def complete(self) -> bool:
        """True if the log was closed cleanly (it ends with the closing magic)."""
        return self._complete

    @property
    def losses(self) -> list[str]:
        """What could not be read so far, one line per damaged part (empty for a sound log)."""
        return [*(line() if callable(line) else line for line in self._lost.values()),
                *(line for _, line in self._skipped.values())]

    def note(self, key: object, line: str | Callable[[], str]) -> None:
        """Add a loss line (once per key)."""
        self._lost[key] = line

    def skips(self) -> Skips:
        return Skips(self)

    def note_cut(self) -> None:
        """For verify: a log without its closing magic is a finding, even where the scan lost
        nothing (the writer died between flushes)."""
        if not self._complete and not any(isinstance(k, tuple) and k[0] == "cut" for k in self._lost):
            self._lost[("cut", "end")] = (f"file cut short (not closed cleanly): no footer or index, "
                                          f"read by scanning its {self._size} bytes")

    def close(self) -> None:
        self._file.close()

    def t(self, ns: int) -> float:
        return (ns - self.offset_ns) / 1e9

    def span(self, start: int | None, end: int | None) -> str:
        if start is None:
            return ""
        return f", t {self.t(start):.2f}-{self.t(start if end is None else end):.2f} s"

    # -- streams ----------------------------------------------------------------------------

    def messages(self, topic: str | Collection[str] | None) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Every message (of topic, or of these topics, if given) with its schema and channel, in
        file order, in one read of the file. Messages whose channel or schema record was lost are
        skipped and counted."""
        index = self.index
        schemas: dict[int, Schema] = dict(index.schemas) if index else {}
        channels: dict[int, Channel] = dict(index.channels) if index else {}
        topics = None if topic is None else {topic} if isinstance(topic, str) else set(topic)
        # chunks are skipped when their index says they hold none of the topics' channels, and the
        # messages of other channels are not parsed (a channel learnt later joins the list)
        wanted = {c.id for c in channels.values() if c.topic in topics} if topics is not None else None
        others = {c.id for c in channels.values() if c.topic not in topics} if topics is not None else set()
        skipped = self.skips()
        for record in self._chunks(wanted, others):
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    skipped.add(("channel", record.channel_id), lambda n, c=record.channel_id: (
                        f"{n} message(s) on channel {c}, whose channel record was lost: skipped, lost"))
                    continue
                if topics is not None and channel.topic not in topics:
                    continue
                schema = schemas.get(channel.schema_id)
                if channel.schema_id != 0 and schema is None:
                    skipped.add(("schema", channel.topic), lambda n, name=printable(channel.topic): (
                        f"{n} {name} message(s), whose schema record was lost: skipped, lost"))
                    continue
                yield schema, channel, record
            elif isinstance(record, Channel):
                channels[record.id] = record
                if topics is not None:
                    (others.discard if record.topic in topics else others.add)(record.id)
            elif isinstance(record, Schema):
                schemas[record.id] = record

    def scan_counts(self) -> tuple[dict[int, Channel], dict[int, Schema], dict[int, int], tuple | None]:
        """Channels, schemas, messages per channel and the log time span, from reading every chunk."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        counts: dict[int, int] = {}
        start = end = None
        for schema, channel, message in self.messages(None):
            channels.setdefault(channel.id, channel)
            if schema is not None:
                schemas.setdefault(schema.id, schema)
            counts[channel.id] = counts.get(channel.id, 0) + 1
            start = message.log_time if start is None else min(start, message.log_time)
            end = message.log_time if end is None else max(end, message.log_time)
        return channels, schemas, counts, (start, end) if start is not None else None

    def attachment_records(self) -> Iterator[Attachment]:
        if self.index is not None:
            records = self._indexed_records(self.index.attachment_indexes, Opcode.ATTACHMENT)
        else:
            records = (r for _, r in self._scanned({Opcode.ATTACHMENT}))
        return (r for r in records if isinstance(r, Attachment))

    def metadata_records(self) -> Iterator[Metadata]:
        if self.index is not None:
            records = self._indexed_records(self.index.metadata_indexes, Opcode.METADATA)
        else:
            records = (r for _, r in self._scanned({Opcode.METADATA}))
        return (r for r in records if isinstance(r, Metadata))

    # -- records ----------------------------------------------------------------------------

    def _tail(self) -> bytes:
        self._file.seek(-MAGIC_SIZE, os.SEEK_END)
        return self._file.read(MAGIC_SIZE)

    def _record(self, file: BinaryIO, offset: int, opcode: int, length: int) -> Any:
        """The record whose body (length bytes) follows its header at offset; Unreadable if the
        body does not parse as that record, is over its cap, or an attachment fails its CRC."""
        big = opcode in _BIG_RECORDS
        cap = reader_caps.MAX_RECORD_BYTES if big else reader_caps.MAX_INDEX_RECORD_BYTES
        if length > cap and opcode != Opcode.MESSAGE_INDEX:  # a message index is only counted
            raise Unreadable(f"{record_name(opcode)} of {length} bytes, over the {cap} byte cap "
                             f"(reader_caps.{'MAX_RECORD_BYTES' if big else 'MAX_INDEX_RECORD_BYTES'})")
        if opcode == Opcode.CHUNK and length >= 24:  # its declared size, before reading its data
            file.seek(offset + _RECORD_HEAD.size + 16)
            (size,) = struct.unpack("<Q", file.read(8))
            check_declared(size)
        file.seek(offset + _RECORD_HEAD.size)
        try:
            record = _READERS[opcode](ReadDataStream(_Bounded(file, offset + _RECORD_HEAD.size + length)), length)
        except (EndOfFile, struct.error, UnicodeDecodeError, ValueError) as error:
            raise Unreadable(f"damaged {record_name(opcode)} record ({type(error).__name__})") from None
        if isinstance(record, Attachment):
            _check_attachment(file, offset, length)
        return record

    def _record_at(self, file: BinaryIO, offset: int, opcode: int, length: int | None = None) -> Any:
        """The record an index points to at offset, which must be of that opcode (and length)."""
        file.seek(offset)
        head = file.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            raise Unreadable("index points past the end of the file")
        found, body = _RECORD_HEAD.unpack(head)
        if found != opcode or (length is not None and _RECORD_HEAD.size + body != length) \
                or offset + _RECORD_HEAD.size + body > self._end:
            raise Unreadable("record header damaged")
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
                raise _Stop(pos, opcode, f"{record_name(opcode)} of {length} bytes runs past the end",
                            cut=not self._complete)
            yield pos, opcode, length
            pos += _RECORD_HEAD.size + length

    def _stopped(self, file: BinaryIO, stop: _Stop) -> str | Callable[[], str]:
        """The loss line for the end of a scan: a cut file (no closing magic), or damage."""
        rest = self._end - stop.pos
        if not stop.cut:
            searched = (f" (no whole chunk in the {reader_caps.MAX_RESYNC_BYTES} bytes searched, "
                        "reader_caps.MAX_RESYNC_BYTES)" if stop.pos in self._gave_up else "")
            return (f"record header at byte {stop.pos} damaged ({stop}): the remaining {rest} bytes "
                    f"unreadable{searched}, lost")
        cut = f"file cut short (not closed cleanly): the last {rest} bytes"
        if stop.opcode == Opcode.CHUNK and rest >= _RECORD_HEAD.size + 16:
            start, end = _chunk_times(file, stop.pos)
            return lambda: f"{cut}, a partly written chunk{self.span(start, end)}, unreadable, lost"
        return f"{cut}, a partly written record, unreadable, lost"

    def _scanned(self, wanted: set[int]) -> Iterator[tuple[int, Any]]:
        """(offset, record) of the wanted opcodes in file order, by a scan of the data section (a
        log without a usable index). Damage is noted in losses; a chunk that will not parse comes
        as a LostChunk."""
        last_chunk: int | None = None  # offset of the last chunk framed, for the times a gap spans
        with open_regular(self.path) as file:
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
                        except Unreadable as error:
                            if opcode == Opcode.CHUNK:
                                yield offset, LostChunk(offset, str(error))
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
            resume = self._resumes[key] = self._next_chunk(file, start, stop.pos)
            line = (self._stopped(file, stop) if resume is None
                    else self._skipped_line(file, stop, last_chunk, resume))
            self._lost[("cut" if stop.cut and resume is None else "header", stop.pos)] = line
        return self._resumes[key]

    def _skipped_line(self, file: BinaryIO, stop: _Stop, last_chunk: int | None, resume: int) -> Callable[[], str]:
        """The loss line for bytes a scan skipped: where, and the log times the gap spans (from
        the end of the last chunk before it to the start of the chunk after), so what it held."""
        before = _chunk_times(file, last_chunk)[1] if last_chunk is not None else None
        after = _chunk_times(file, resume)[0]

        def line() -> str:
            span = (f"t {self.t(before):.2f}-{self.t(after):.2f} s" if before is not None
                    else f"before t {self.t(after):.2f} s")
            skipped = (f"bytes {stop.pos}-{resume - 1} skipped" if resume > stop.pos
                       else f"the records after the chunk at byte {last_chunk} misframed")
            return (f"record header at byte {stop.pos} damaged ({stop}): {skipped}, "
                    f"scanning resumed at the next chunk (byte {resume}); any messages logged {span} lost")
        return line

    def _next_chunk(self, file: BinaryIO, start: int, stopped_at: int) -> int | None:
        """The offset of the first whole chunk at or after start, or None. Searched a block at a
        time (memory stays bounded), holes in a sparse file skipped unread (no chunk starts with
        a zero byte), at most MAX_RESYNC_BYTES past the damage. A candidate must match
        _CHUNK_START and then the chunk header's internal consistency, which rules out nearly
        every stray 0x06 byte before any chunk data is read and decompressed."""
        pos, searched = start, 0
        while pos < self._end:
            pos = _data_at(file, pos, self._end)
            if pos >= self._end:
                break
            if searched >= reader_caps.MAX_RESYNC_BYTES:
                self._gave_up.add(stopped_at)
                return None
            searched += _SEARCH_BLOCK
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
            open_chunk(self._record(file, offset, Opcode.CHUNK, length))
        except Unreadable:
            return False
        return True

    def _indexed_records(self, indexes: list, opcode: int) -> Iterator[Any]:
        """The records an index points to (metadata, attachments); damaged ones noted and skipped."""
        with open_regular(self.path) as file:
            for entry in indexes:
                try:
                    yield self._record_at(file, entry.offset, opcode, entry.length)
                except Unreadable as error:
                    self._skip_record(entry.offset, opcode, error)

    def _skip_record(self, offset: int, opcode: int, error: Unreadable) -> None:
        self._lost[offset] = f"{record_name(opcode)} record at byte {offset} unreadable ({error}): skipped"

    # -- the index ----------------------------------------------------------------------------

    def _read_index(self) -> Summary | None:
        """The summary section of a complete log, its CRC checked; None (scan instead) where
        there is none, it is damaged or over MAX_SUMMARY_BYTES (noted in losses)."""
        if not self._complete or self._size < 2 * MAGIC_SIZE + _FOOTER_SIZE:
            return None
        footer_at = self._end - _FOOTER_SIZE
        try:
            footer = self._record_at(self._file, footer_at, Opcode.FOOTER, _FOOTER_SIZE)
            assert isinstance(footer, Footer)
            if footer.summary_start == 0:
                return None  # written without one: nothing lost
            if not MAGIC_SIZE <= footer.summary_start <= footer_at:
                raise Unreadable("footer damaged")
            if footer_at - footer.summary_start > reader_caps.MAX_SUMMARY_BYTES:
                raise Unreadable(f"{footer_at - footer.summary_start} bytes, over the {reader_caps.MAX_SUMMARY_BYTES} "
                                 "byte cap (reader_caps.MAX_SUMMARY_BYTES)")
            crc_end = footer_at + _FOOTER_SIZE - 4  # the CRC covers the footer's fields before it
            if footer.summary_crc and footer.summary_crc != _crc(self._file, footer.summary_start, crc_end):
                raise Unreadable("CRC mismatch")
            summary = Summary()
            for offset, opcode, length in self._headers(self._file, footer.summary_start, footer_at):
                if opcode in _READERS:
                    _add_to_summary(summary, self._record(self._file, offset, opcode, length))
        except (Unreadable, _Stop) as error:
            reason = f"record header at byte {error.pos} damaged" if isinstance(error, _Stop) else str(error)
            self._lost["summary"] = f"index (summary section) unreadable ({reason}): the log is read by scanning"
            return None
        return summary if summary.chunk_indexes else None

    # -- chunks ---------------------------------------------------------------------------------

    def _chunks(self, channel_ids: set[int] | None, skip: set[int]) -> Iterator[Any]:
        """The records of every chunk (of one of these channels) in file order, messages on the
        channels in skip left out (open_chunk; the caller may change skip as it goes): through
        the index where there is one, else by a scan. A chunk that cannot be read is noted in
        losses; an index entry repeating a chunk, or pointing into one already read, is skipped
        and noted."""
        if self.index is None:
            yield from self._scanned_chunks(skip)
            return
        chunk_indexes = sorted(self.index.chunk_indexes, key=lambda c: c.chunk_start_offset)
        read_to = 0  # the end of the last chunk read
        repeats = 0
        with open_regular(self.path) as file:
            for chunk_index in chunk_indexes:
                if channel_ids and chunk_index.message_index_offsets \
                        and not channel_ids & chunk_index.message_index_offsets.keys():
                    continue
                offset = chunk_index.chunk_start_offset
                if offset < read_to:
                    repeats += 1
                    continue
                try:
                    chunk = self._record_at(file, offset, Opcode.CHUNK, chunk_index.chunk_length)
                    records, misframed = open_chunk(chunk, skip)
                except Unreadable as error:
                    self._lose_chunk(LostChunk(offset, str(error), chunk_index.message_start_time,
                                               chunk_index.message_end_time,
                                               self._indexed_counts(file, chunk_index)), self.index.channels)
                    continue
                read_to = offset + chunk_index.chunk_length
                if misframed:
                    self._misframed(offset, misframed)
                yield from records
        if repeats:
            self._lost["index repeats"] = (f"index lists {repeats} chunk(s) again or inside another one: "
                                           "ignored, each chunk read once")

    def _misframed(self, offset: int, problem: str) -> None:
        self._lost[("misframed", offset)] = (f"chunk at byte {offset} misframed inside ({problem}): "
                                             "its records from there on unreadable, lost")

    def _indexed_counts(self, file: BinaryIO, chunk_index: ChunkIndex) -> dict[int, int] | None:
        """Messages per channel in a chunk, from its message indexes; None if they are damaged too."""
        try:
            return {channel: self._record_at(file, offset, Opcode.MESSAGE_INDEX).count
                    for channel, offset in chunk_index.message_index_offsets.items()} or None
        except Unreadable:
            return None

    def _scanned_chunks(self, skip: set[int]) -> Iterator[Any]:
        """Scan mode: the records of each chunk, and any records outside chunks. A chunk that
        cannot be read is noted once the message indexes after it have said what it held."""
        channels: dict[int, Channel] = {}
        lost: LostChunk | None = None
        for offset, record in self._scanned(set(_MESSAGE_RECORDS)):
            if isinstance(record, IndexCount) and lost is not None and lost.counts is not None:
                lost.counts[record.channel_id] = record.count
                continue
            if lost is not None:
                self._lose_chunk(lost, channels)
                lost = None
            if isinstance(record, LostChunk):
                lost = record
                continue
            if isinstance(record, Chunk):
                try:
                    records, misframed = open_chunk(record, skip)
                except Unreadable as error:
                    lost = LostChunk(offset, str(error), record.message_start_time, record.message_end_time)
                    continue
                if misframed:
                    self._misframed(offset, misframed)
            elif isinstance(record, IndexCount):
                continue
            else:
                records = [record]
            for inner in records:
                if isinstance(inner, Channel):
                    channels[inner.id] = inner
            yield from records
        if lost is not None:
            self._lose_chunk(lost, channels)

    def _lose_chunk(self, lost: LostChunk, channels: dict[int, Channel]) -> None:
        if lost.counts:
            per_topic = ", ".join(
                f"{n} {printable(channels[c].topic) if c in channels else f'on channel {c}'}"
                for c, n in sorted(lost.counts.items()))
            held = f"{sum(lost.counts.values())} messages ({per_topic})"
        else:
            held = "its messages"
        self._lost[lost.offset] = lambda: (f"chunk at byte {lost.offset} unreadable ({lost.reason}): {held}"
                                           f"{self.span(lost.start, lost.end)}, lost")


def one_line(error: Exception) -> str:
    """An error's message as one printable line of at most 200 characters."""
    text = printable(" ".join(str(error).split()) or type(error).__name__)
    return text if len(text) <= 200 else text[:197] + "..."


def _crc(file: BinaryIO, start: int, end: int) -> int:
    """CRC-32 of file bytes start..end, read a block at a time."""
    crc = 0
    file.seek(start)
    while start < end:
        block = file.read(min(1 << 20, end - start))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        start += len(block)
    return crc


def _data_at(file: BinaryIO, pos: int, end: int) -> int:
    """The first offset >= pos not in a hole of a sparse file (end if only holes follow). The
    raw descriptor's offset is put back, so the buffered file object stays in step."""
    fd = file.fileno()
    here = os.lseek(fd, 0, os.SEEK_CUR)
    try:
        return os.lseek(fd, pos, os.SEEK_DATA)
    except OSError as error:  # ENXIO: no data after pos; EINVAL etc.: no hole support
        return end if error.errno == errno.ENXIO else pos
    except AttributeError:  # no SEEK_DATA on this platform
        return pos
    finally:
        os.lseek(fd, here, os.SEEK_SET)


def _check_attachment(file: BinaryIO, offset: int, length: int) -> None:
    """An attachment's CRC covers its fields from log_time through data (0: not written)."""
    body = offset + _RECORD_HEAD.size
    file.seek(body + length - 4)
    (stored,) = struct.unpack("<I", file.read(4))
    if stored and _crc(file, body, body + length - 4) != stored:
        raise Unreadable("CRC mismatch")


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
