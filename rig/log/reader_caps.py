"""The log reader's caps: what a log may declare before rig refuses to act on it.

A log is input from anywhere, and its lengths, sizes and counts are claims: believed as they are,
a few bytes can ask for gigabytes of memory or hours of work. Each cap bounds one such claim; what
is refused is skipped and named in the reader's losses (a note), or, where nothing is left to
read, a one-line LogError. They are read at the moment of use, so a caller (or a test) may change
them: ``rig.log.reader_caps.MAX_CHUNK_BYTES = 4 << 30``.
"""
from __future__ import annotations

MAX_CHUNK_BYTES = 256 << 20
"""Largest uncompressed size a chunk may declare (and inflate to): over it the chunk is not
decompressed. A chunk is held in memory with its records, so about twice this at worst; rig
writes 1 MiB chunks, and the mcap libraries' defaults are of that order."""

MAX_RECORD_BYTES = 272 << 20
"""Largest chunk, message or attachment record read into memory (its body length): a chunk of
MAX_CHUNK_BYTES stored uncompressed, with room for its header."""

MAX_INDEX_RECORD_BYTES = 16 << 20
"""Largest record of any other kind (schema, channel, metadata, index, statistics): these become
many small Python objects, so they are held to less."""

MAX_SUMMARY_BYTES = 64 << 20
"""Largest summary section (index) read; over it the log is scanned instead."""

MAX_RESYNC_BYTES = 256 << 20
"""How far past a damaged record header the scan searches for the next whole chunk (holes in a
sparse file are skipped without reading and do not count)."""

MAX_SCHEMA_BYTES = 1 << 20
"""Largest schema (protobuf descriptor set, ROS 2 message definition) parsed."""

MAX_DECODED_OBJECTS = 1_000_000
"""Most Python objects a ROS 2 message may decode to, bounded from its schema and byte length
before it is decoded (fixed arrays of empty types cost no bytes but one object per element)."""

MAX_IMAGE_SIDE = 16384
"""Widest and tallest image decoded, in pixels (from the PNG/JPEG header or the raw fields)."""

MAX_IMAGE_BYTES = 512 << 20
"""Largest decoded image: width x height x channels x bytes per sample."""

MAX_TIME_NS = (1 << 63) - 1
"""Latest time (ns since 1970) taken as physical: later stamps and clock offsets are refused,
as seconds that large lose the frame interval in a float."""

MAX_JSON_DEPTH = 32
"""Deepest nesting of a JSON payload or metadata value."""
