"""Read a run's MCAP log (or a foreign one) back: metadata, attachments, summary, frames, messages.

Everything streams: messages are read in file order one chunk at a time (for rig logs and
rosbag2 that is time order within a topic), so memory stays constant however long the log. Times
come back on the rig clock: t = (log_time - time_offset_ns) / 1e9 with the offset from the log's
`clock` metadata record; foreign logs have none, so their t is log_time in s (Unix time for
rosbag2). Frame.device_t is publish_time in s where it differs from log_time, else None.

A log that was not closed cleanly (the process crashed or was killed) has no index and ends in a
partly written chunk. It is read by a scan up to the last complete record: what was flushed is
all there, summary() included (complete=False).

Iterators open their own file handle, so several may run interleaved (e.g. frames beside
messages) and each stays valid until exhausted; a file that is not an MCAP log, or a corrupt
chunk, raises LogError naming the path.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterator

from google.protobuf.json_format import MessageToDict
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from drivers.interfaces import Frame
from rig import image_codecs, topics
from rig.recorder import JSON_KEYS

_MAGIC = b"\x89MCAP0\r\n"


class LogError(ValueError):
    """The log cannot be read as asked: missing, not MCAP, corrupt, or no such topic (bad input)."""


class _WholeReads:
    """A file view whose read(n) returns exactly n bytes or raises EndOfFile, so a record cut off
    by a crash ends a scan cleanly instead of being parsed from a short read."""

    def __init__(self, file: BinaryIO, size: int) -> None:
        self._file = file
        self._size = size
        self._pos = file.tell()

    def read(self, n: int) -> bytes:
        if n > self._size - self._pos:
            raise EndOfFile()
        self._pos += n
        return self._file.read(n)


class LogReader:
    """One MCAP log file, read with a context manager: ``with LogReader(path) as log: ...``."""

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
        self._complete, self._index = self._read_index()
        self._summary: dict | None = None
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._factories = (ProtobufDecoderFactory(), Ros2DecoderFactory())
        self._offset_ns = self._time_offset_ns()

    @property
    def complete(self) -> bool:
        """True if the log was closed cleanly (it ends with a footer)."""
        return self._complete

    # -- whole-file information -----------------------------------------------------------

    def metadata(self) -> dict[str, dict]:
        """name -> values, JSON-encoded values decoded; records of one name merge in file order."""
        merged: dict[str, dict] = {}
        for record in self._metadata_records():
            values = dict(record.metadata)
            encoded = json.loads(values.pop(JSON_KEYS, "[]"))
            for key in encoded:
                values[key] = json.loads(values[key])
            merged.setdefault(record.name, {}).update(values)
        return merged

    def attachments(self) -> list[tuple[str, str, bytes]]:
        """(name, media_type, data) of every attachment, in file order."""
        if self._index is not None:
            records = self._seeking().iter_attachments()
        else:
            records = (r for r in self._records(decompress=False) if isinstance(r, Attachment))
        return [(a.name, a.media_type, a.data) for a in records]

    def summary(self) -> dict:
        """Topics with schema names and message counts, start/end (rig clock s), duration (s).

        From the index of a complete log; a log that was not closed cleanly is scanned once.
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
        topic), streamed. Frame.seq is the message's sequence number where it increases (rig logs),
        else the frame's count (foreign logs often leave it 0)."""
        topic = self._image_topic(topic)
        last_seq = -1
        for schema, channel, message in self._messages(topic):
            to_image = image_codecs.decoder_for(schema.name if schema else "")
            to_message = self._decoder(schema, channel)
            try:
                image, encoding = to_image(to_message(message.data))
            except Exception as error:  # malformed payload: protobuf, CDR or image codec errors
                raise self._bad_message(topic, message, error) from error
            seq = message.sequence if message.sequence > last_seq else last_seq + 1
            last_seq = seq
            device_t = message.publish_time / 1e9 if message.publish_time != message.log_time else None
            yield Frame(image=image, t=self._t(message.log_time), seq=seq, device_t=device_t,
                        encoding=encoding)

    def messages(self, topic: str) -> Iterator[tuple[float, dict]]:
        """(t, payload) per message of a JSON topic, streamed; protobuf topics (e.g. /events,
        /camera/annotations) come as dicts with the proto field names (MessageToDict)."""
        self._require_topic(topic)
        decoders: dict[int, Callable[[bytes], Any]] = {}
        for schema, channel, message in self._messages(topic):
            decode = decoders.get(channel.id)
            if decode is None:
                decode = decoders[channel.id] = self._payload_decoder(schema, channel)
            try:
                payload = decode(message.data)
            except Exception as error:  # malformed payload: JSON or protobuf errors
                raise self._bad_message(topic, message, error) from error
            yield self._t(message.log_time), payload

    # -- lifecycle ------------------------------------------------------------------------

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- internals ------------------------------------------------------------------------

    def _read_index(self) -> tuple[bool, Summary | None]:
        """(closed cleanly, its summary section); a log without a usable index is scanned."""
        if self._size < 2 * MAGIC_SIZE:
            return False, None
        self._file.seek(-MAGIC_SIZE, os.SEEK_END)
        if self._file.read(MAGIC_SIZE) != _MAGIC:
            return False, None
        try:
            return True, self._seeking().get_summary()
        except (McapError, ValueError, OSError):
            return True, None  # a damaged index: the records themselves may be fine

    def _seeking(self) -> SeekingReader:
        self._file.seek(0)
        return SeekingReader(self._file)

    def _time_offset_ns(self) -> int:
        clock = self.metadata().get("clock", {})
        if "time_offset_ns" in clock:
            return int(clock["time_offset_ns"])
        return round(float(clock.get("time_offset", 0.0)) * 1e9)

    def _t(self, log_time: int) -> float:
        return (log_time - self._offset_ns) / 1e9

    def _metadata_records(self) -> Iterator[Metadata]:
        if self._index is not None:
            return self._seeking().iter_metadata()
        return (r for r in self._records(decompress=False) if isinstance(r, Metadata))

    def _records(self, decompress: bool) -> Iterator[McapRecord]:
        """Every record in file order (chunks opened if decompress), up to the last complete one."""
        with open(self.path, "rb") as file:
            stream = _WholeReads(file, self._size)
            records = StreamReader(stream, emit_chunks=True).records  # type: ignore[arg-type]
            while True:
                try:
                    record = next(records)
                except (StopIteration, EndOfFile):
                    return
                if decompress and isinstance(record, Chunk):
                    try:
                        yield from breakup_chunk(record, validate_crc=True)
                    except Exception as error:  # zstd/lz4/struct errors of a damaged chunk
                        raise LogError(f"{self.path}: corrupt chunk ({record.compression}, "
                                       f"{len(record.data)} bytes): {error}") from error
                else:
                    yield record

    def _scan(self, schemas: dict[int, Schema], channels: dict[int, Channel]
              ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Every message with its schema and channel, filling schemas and channels as they come."""
        for record in self._records(decompress=True):
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is not None:
                    yield schemas.get(channel.schema_id), channel, record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Schema):
                schemas[record.id] = record

    def _messages(self, topic: str) -> Iterator[tuple[Schema | None, Channel, Message]]:
        return (found for found in self._scan({}, {}) if found[1].topic == topic)

    def _scan_counts(self) -> tuple[dict[int, Channel], dict[int, Schema], dict[int, int], tuple | None]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        counts: dict[int, int] = {}
        start = end = None
        for _, channel, message in self._scan(schemas, channels):
            counts[channel.id] = counts.get(channel.id, 0) + 1
            start = message.log_time if start is None else min(start, message.log_time)
            end = message.log_time if end is None else max(end, message.log_time)
        return channels, schemas, counts, (start, end) if start is not None else None

    def _payload_decoder(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        if channel.message_encoding == "json":
            return json.loads
        if channel.message_encoding == "protobuf":
            to_message = self._decoder(schema, channel)
            return lambda data: MessageToDict(to_message(data), preserving_proto_field_name=True)
        raise LogError(f"{self.path}: {channel.topic} has message encoding {channel.message_encoding!r}; "
                       "messages() reads json and protobuf topics")

    def _bad_message(self, topic: str, message: Message, error: Exception) -> LogError:
        return LogError(f"{self.path}: {topic} message at log time {message.log_time} ns: {error}")

    def _topic_list(self) -> str:
        return ", ".join(t["topic"] for t in self.summary()["topics"]) or "none"

    def _require_topic(self, topic: str) -> dict:
        for listed in self.summary()["topics"]:
            if listed["topic"] == topic:
                return listed
        raise LogError(f"{self.path}: no topic {topic!r} (topics: {self._topic_list()})")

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
            raise LogError(f"{self.path} has no image topic (topics: {self._topic_list()})")
        raise LogError(f"{self.path} has several image topics ({', '.join(found)}): choose one")

    def _decoder(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        decoder = self._decoders.get(channel.id)
        if decoder is None:
            for factory in self._factories:
                decoder = factory.decoder_for(channel.message_encoding, schema)
                if decoder is not None:
                    break
            else:
                raise LogError(f"{self.path}: {channel.topic}: no decoder for message encoding "
                               f"{channel.message_encoding!r} with schema "
                               f"{schema.encoding if schema else 'none'!r}")
            self._decoders[channel.id] = decoder
        return decoder
