"""Read a run's MCAP log (or a foreign one) back: metadata, attachments, summary, frames, messages.

This is rig's meaning of a log's records; reading the records themselves, whatever happened to
the file, is rig.log.container's (damage, resync, bounds: see there). Everything streams: messages
are read in file order one chunk at a time (for rig logs and rosbag2 that is time order within a
topic), so memory stays constant however long the log. Times come back on the rig clock:
t = (time_ns - time_offset_ns) / 1e9 with the offset from the log's `clock` metadata record;
foreign logs have none, so their t is Unix time in s. A frame's time is its message's own stamp
(Foxglove `timestamp`, ROS 2 `header.stamp`) where it has one, else its log time
(`frame_time_source` says which); rig writes the two equal. Frames are not re-ordered: a caller
that needs time order sorts. Frame.device_t is publish_time in s where it differs from log_time,
else None.

Damage is survived, not fatal: what cannot be read is skipped and described in `losses`, one line
per damaged part or kind of bad message. So is what does not fit rig's description of the log
(rig.log.topics): a JSON message that is not strict JSON (NaN, Infinity) or lacks a field or has
one of the wrong type on a rig topic, a metadata value of the wrong shape, a stamp or clock
offset that is not a physical time, a frame whose size differs from the stream's first, an image
or ROS 2 message over the caps of rig.log.reader_caps. Only a file that is not MCAP at all (or not a
regular file), an image encoding rig does not read, a schema over the caps, or an image topic
with no readable frame raise LogError (bad input), naming the path.

Iterators open their own file handle, so several may run interleaved (e.g. frames beside
messages) and each stays valid until exhausted.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterator

from google.protobuf.json_format import MessageToDict
from mcap.records import Channel, Metadata, Schema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from drivers.interfaces import Frame
from rig.log import image_codecs, reader_caps, schema_check, topics
from rig.log.container import Container, LogError, one_line
from rig.log.ros2_bounds import Ros2Bound
from rig.log.text import JsonError, printable, strict_json

__all__ = ["LogError", "LogReader"]


class LogReader:
    """One MCAP log file, read with a context manager: ``with LogReader(path) as log: ...``.

    After reading, `losses` lists what could not be read (human-readable lines, each once) and
    `frame_time_source` says where the last frames() stream took Frame.t from: "header stamp",
    "log time", or "header stamp, log time where absent".
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._log = Container(self.path)
        self.frame_time_source: str | None = None
        self._summary: dict | None = None
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._image_decoders: dict[str, image_codecs.ImageDecoder] = {}  # by schema name
        self._factories = (ProtobufDecoderFactory(), Ros2DecoderFactory())
        self._log.offset_ns = self._offset_ns = self._time_offset_ns()

    @property
    def complete(self) -> bool:
        """True if the log was closed cleanly (it ends with the closing magic)."""
        return self._log.complete

    @property
    def losses(self) -> list[str]:
        """What could not be read so far, one line per damaged part (empty for a sound log)."""
        return self._log.losses

    # -- whole-file information -----------------------------------------------------------

    def metadata(self) -> dict[str, dict]:
        """name -> values, JSON-encoded values decoded; records of one name merge in file order.
        A value that does not decode, or does not have the shape topics.METADATA gives it, is
        left out (and listed in losses)."""
        merged: dict[str, dict] = {}
        for record in self._log.metadata_records():
            merged.setdefault(record.name, {}).update(self._metadata_values(record))
        return merged

    def attachments(self) -> list[tuple[str, str, bytes]]:
        """(name, media_type, data) of every attachment whose CRC holds, in file order."""
        return [(a.name, a.media_type, a.data) for a in self._log.attachment_records()]

    def verify(self) -> list[str]:
        """Read every chunk and attachment, checking CRCs and decompression, and return losses.

        summary() and metadata() of a complete log read only its index, so they cannot see a
        chunk that went bad; this reads the whole file, one record in memory at a time. A log
        not closed cleanly is a finding here even where nothing written was lost. Message
        payloads are not decoded: that is the container checked, not the messages."""
        for _ in self._log.messages(None):
            pass
        for _ in self._log.attachment_records():
            pass
        self._log.note_cut()
        return self.losses

    def summary(self) -> dict:
        """Topics with schema names and message counts, start/end (rig clock s), duration (s).

        From the index of a complete log; a log without a usable index is scanned once.
        Keys: path, complete, topics [{topic, schema, encoding, count}], messages, start, end,
        duration, time_offset (add it to start/end for log time, Unix time for rig runs).
        """
        if self._summary is None:
            index = self._log.index
            if index is not None and index.statistics is not None:
                stats = index.statistics
                counts = dict(stats.channel_message_counts)
                channels, schemas = index.channels, index.schemas
                span = (stats.message_start_time, stats.message_end_time) if stats.message_count else None
            else:
                channels, schemas, counts, span = self._log.scan_counts()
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

    def frames(self, topic: str | None = None, also: dict[str, list] | None = None) -> Iterator[Frame]:
        """Decoded frames of an image topic (default: /camera/image, or the log's only image
        topic), streamed in file order. Frame.seq is the message's sequence number where it
        increases (rig logs), else the frame's count (foreign logs often leave it 0). mono16 frames
        come as mono8 (image_codecs.Mono16Scaler, one map for the whole stream).

        `also` maps other topics to lists that get each (t, payload) of theirs met on the way, as
        messages() gives them: the file is read once for both (its chunks hold every topic).

        A frame that will not decode is skipped and counted in losses, as is one whose size
        differs from the stream's first frame (the stream keeps one size); a stamp that is not a
        physical time is replaced by the log time, and counted. An unsupported encoding on the
        first frame, or no readable frame where the log had some, raises LogError."""
        topic = self._image_topic(topic)
        side = {name: self._payloads(name) for name in also or {}}
        to_8bit = image_codecs.Mono16Scaler()
        skipped = self._log.skips()
        last_seq = -1
        sources: set[str] = set()
        size: tuple[int, int] | None = None
        name = printable(topic)
        for schema, channel, message in self._log.messages({topic, *side} if side else topic):
            if channel.topic != topic:
                item = side[channel.topic](schema, channel, message)
                if item is not None:
                    also[channel.topic].append(item)
                continue
            to_message, to_image = self._decoder(schema, channel), self._image_decoder(schema, topic)
            try:
                decoded = to_message(message.data)
                image, encoding = to_8bit(*to_image(decoded))
            except image_codecs.UnsupportedImage as error:
                if not sources:  # how the log is written, not damage: say so at once
                    raise LogError(f"{self.path}: {name}: {one_line(error)}") from None
                skipped.undecodable(topic, self._t(message.log_time), error)
                continue
            except Exception as error:  # a damaged payload: protobuf, CDR or image codec errors
                skipped.undecodable(topic, self._t(message.log_time), error)
                continue
            shape_now = (image.shape[1], image.shape[0])
            if size is None:
                size = shape_now
            elif shape_now != size:
                first = size
                skipped.add((topic, "size"), lambda n, t=self._t(message.log_time), odd=shape_now: (
                    f"{n} {name} frame(s) not of the stream's {first[0]}x{first[1]} px (first at t {t:.2f} s: "
                    f"{odd[0]}x{odd[1]}): skipped"))
                continue
            stamp = image_codecs.stamp_ns(decoded)
            if stamp is not None and stamp > reader_caps.MAX_TIME_NS:
                skipped.add((topic, "stamp"), lambda n, s=stamp: (
                    f"{n} {name} frame(s) stamped at no physical time (first: {s} ns, past "
                    "reader_caps.MAX_TIME_NS): their log time used instead"))
                stamp = None
            sources.add("header stamp" if stamp is not None else "log time")
            self.frame_time_source = ("header stamp, log time where absent" if len(sources) > 1
                                      else next(iter(sources)))
            seq = message.sequence if message.sequence > last_seq else last_seq + 1
            last_seq = seq
            device_t = message.publish_time / 1e9 if message.publish_time != message.log_time else None
            yield Frame(image=image, t=self._t(message.log_time if stamp is None else stamp), seq=seq,
                        device_t=device_t, encoding=encoding)
        if not sources and (skipped or self.losses):
            raise LogError(f"{self.path}: no readable frame on {name}{self._damage_note()}")

    def messages(self, topic: str) -> Iterator[tuple[float, dict]]:
        """(t, payload) per message of a JSON topic, streamed; protobuf topics (e.g. /events,
        /camera/annotations) come as dicts with the proto field names (MessageToDict). JSON is
        parsed strictly (no NaN or Infinity), and on rig's own topics checked against their
        description in rig.log.topics. A message that will not decode, or does not fit, is
        skipped and counted in losses."""
        read = self._payloads(topic)
        for schema, channel, message in self._log.messages(topic):
            item = read(schema, channel, message)
            if item is not None:
                yield item

    def _payloads(self, topic: str) -> Callable[[Schema | None, Channel, Any], tuple[float, dict] | None]:
        """messages()' reading of one message of topic: (t, payload), or None when skipped (counted)."""
        self._require_topic(topic)
        decoders: dict[int, Callable[[bytes], Any]] = {}
        skipped = self._log.skips()
        described = topics.JSON_BY_NAME.get(topic)
        check = schema_check.checker(described.json_schema) if described is not None else None

        def read(schema: Schema | None, channel: Channel, message: Any) -> tuple[float, dict] | None:
            decode = decoders.get(channel.id)
            if decode is None:
                decode = decoders[channel.id] = self._payload_decoder(schema, channel)
            try:
                payload = decode(message.data)
            except Exception as error:  # a damaged payload: JSON or protobuf errors
                skipped.undecodable(topic, self._t(message.log_time), error)
                return None
            if check is not None and channel.message_encoding == "json":
                wrong = check(payload, "")
                if wrong:
                    skipped.add((topic, "malformed"), lambda n, t=self._t(message.log_time), why=printable(wrong): (
                        f"{n} {printable(topic)} message(s) malformed (first at t {t:.2f} s: {why}): skipped"))
                    return None
            return self._t(message.log_time), payload
        return read

    # -- lifecycle ------------------------------------------------------------------------

    def close(self) -> None:
        self._log.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- metadata -------------------------------------------------------------------------------

    def _metadata_values(self, record: Metadata) -> dict:
        values = dict(record.metadata)
        name = printable(record.name)
        try:
            encoded = strict_json(values.pop(topics.JSON_KEYS, "[]"))
        except JsonError:
            encoded = []
            self._log.note(("metadata", record.name), f"metadata {name!r}: the list of JSON values is "
                                                      "unreadable: values left as text")
        for key in encoded if isinstance(encoded, list) else ():
            try:
                values[key] = strict_json(values[key])
            except (KeyError, TypeError, JsonError) as error:
                if isinstance(key, str):
                    values.pop(key, None)
                self._log.note(("metadata", record.name, str(key)), (
                    f"metadata {name!r}: value of {printable(key)!r} unreadable ({one_line(error)}): skipped"))
        for key in list(values):
            wrong = topics.field_problem(record.name, key, values[key])
            if wrong:
                del values[key]
                self._log.note(("metadata", record.name, key),
                               f"metadata {name!r}: {printable(wrong)}: skipped")
        return values

    def _time_offset_ns(self) -> int:
        """The clock record's offset, if it is a physical time (0 to MAX_TIME_NS), else 0 (noted)."""
        clock = self.metadata().get("clock", {})
        exact, seconds = clock.get("time_offset_ns"), clock.get("time_offset")
        if exact is not None:
            ns = exact
        elif seconds is not None:
            ns = round(seconds * 1e9) if abs(seconds) <= reader_caps.MAX_TIME_NS / 1e9 else None
        else:
            return 0
        if ns is None or not 0 <= ns <= reader_caps.MAX_TIME_NS:
            self._log.note(("metadata", "clock", "range"), (
                f"metadata 'clock': time offset {printable(exact if exact is not None else seconds)} is not a "
                "physical time: ignored, times are log times"))
            return 0
        return ns

    def _t(self, ns: int) -> float:
        return (ns - self._offset_ns) / 1e9

    # -- decoding -----------------------------------------------------------------------------

    def _payload_decoder(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        if channel.message_encoding == "json":
            return strict_json
        if channel.message_encoding == "protobuf":
            to_message = self._decoder(schema, channel)
            return lambda data: MessageToDict(to_message(data), preserving_proto_field_name=True)
        raise LogError(f"{self.path}: {printable(channel.topic)} has message encoding "
                       f"{printable(channel.message_encoding)!r}; messages() reads json and protobuf topics")

    def _image_decoder(self, schema: Schema | None, topic: str) -> image_codecs.ImageDecoder:
        name = schema.name if schema else ""
        decode = self._image_decoders.get(name) or image_codecs.decoder_for(name)
        if decode is None:
            raise LogError(f"{self.path}: {printable(topic)} has a channel with schema "
                           f"{printable(schema.name) if schema else 'none'!r}, not an image schema")
        self._image_decoders[name] = decode
        return decode

    def _decoder(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        decoder = self._decoders.get(channel.id)
        if decoder is None:
            where = f"{self.path}: {printable(channel.topic)}: schema {printable(schema.name) if schema else ''!r}"
            if schema is not None and len(schema.data) > reader_caps.MAX_SCHEMA_BYTES:
                raise LogError(f"{where} is {len(schema.data)} bytes, over the {reader_caps.MAX_SCHEMA_BYTES} byte "
                               "cap (reader_caps.MAX_SCHEMA_BYTES)")
            bound = None
            for factory in self._factories:
                try:
                    if isinstance(factory, Ros2DecoderFactory) and schema is not None \
                            and schema.encoding == "ros2msg":
                        bound = Ros2Bound(schema.name, schema.data.decode())
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                except Exception as error:  # a schema the factory cannot parse (damaged, foreign, over a cap)
                    raise LogError(f"{where} unreadable: {one_line(error)}") from None
                if decoder is not None:
                    break
            else:
                raise LogError(f"{self.path}: {printable(channel.topic)}: no decoder for message encoding "
                               f"{printable(channel.message_encoding)!r} with schema "
                               f"{printable(schema.encoding) if schema else 'none'!r}")
            if bound is not None:
                decoder = _bounded(decoder, bound)
            self._decoders[channel.id] = decoder
        return decoder

    # -- topics -------------------------------------------------------------------------------

    def _topic_list(self) -> str:
        return ", ".join(printable(t["topic"]) for t in self.summary()["topics"]) or "none"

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
        raise LogError(f"{self.path}: no topic {printable(topic)!r} (topics: {self._topic_list()})"
                       f"{self._damage_note()}")

    def _image_topic(self, topic: str | None) -> str:
        if topic is not None:
            schema = self._require_topic(topic)["schema"]
            if image_codecs.decoder_for(schema) is None:
                raise LogError(f"{self.path}: {printable(topic)} has schema {printable(schema)!r}, not an image "
                               f"schema (readable: {', '.join(image_codecs.image_schemas())})")
            return topic
        found = [t["topic"] for t in self.summary()["topics"]
                 if image_codecs.decoder_for(t["schema"]) is not None]
        if topics.IMAGE.name in found:
            return topics.IMAGE.name
        if len(found) == 1:
            return found[0]
        if not found:
            raise LogError(f"{self.path} has no image topic (topics: {self._topic_list()}){self._damage_note()}")
        raise LogError(f"{self.path} has several image topics ({', '.join(map(printable, found))}): choose one")


def _bounded(decode: Callable[[bytes], Any], bound: Ros2Bound) -> Callable[[bytes], Any]:
    """decode, refusing a message its schema lets decode to more objects than the cap."""

    def bounded(data: bytes) -> Any:
        bound.check(len(data))
        return decode(data)
    return bounded
