"""Damaged logs: what is readable is read, what is not is listed in LogReader.losses, never a traceback."""
import io
import struct

import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import Writer

from drivers.interfaces import Frame
from log_frames import noisy_image
from rig import topics
from rig.cli import main
from rig.logreader import LogError, LogReader
from rig.recorder import Recorder

N = 60
OFFSET_NS = round(1.7e18)


@pytest.fixture
def log(tmp_path):
    """60 small frames and their features in ~20 chunks (a flush every 3 frames), with metadata
    and an attachment; returns (path, bytes, chunk indexes). A chunk closes after a frame, so its
    frame's features open the next one."""
    path = tmp_path / "whole.mcap"
    with Recorder(path, time_offset=1.7e9, chunk_size=8000) as rec:
        rec.metadata("protocol", {"name": "damage", "duration_s": 2.0})
        rec.attach("damage.py", b"PROTOCOL = None", "text/x-python", 0.0)
        for i in range(N):
            rec.image(Frame(noisy_image(i, 64, 48), t=i / 30, seq=i))
            rec.features(i / 30, i, [[float(i), 0.0]])
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 10
    return path, path.read_bytes(), chunks


def write(path, data: bytes | bytearray):
    out = path.with_name("damaged.mcap")
    out.write_bytes(bytes(data))
    return out


def flipped(data: bytes, *offsets: int) -> bytearray:
    damaged = bytearray(data)
    for offset in offsets:
        damaged[offset] ^= 0xFF
    return damaged


def seqs(path) -> tuple[list[int], list[str]]:
    with LogReader(path) as reader:
        frames = list(reader.frames())
        for frame in frames[::7]:
            np.testing.assert_array_equal(frame.image, noisy_image(frame.seq, 64, 48))
        return [f.seq for f in frames], reader.losses


def held(data: bytes, chunk) -> tuple[list[int], list[int]]:
    """The seqs of the frames and of the features a chunk holds (channels 1 and 2)."""
    records = breakup_chunk(Chunk.read(ReadDataStream(io.BytesIO(data[chunk.chunk_start_offset + 9:]))))
    return tuple([m.sequence for m in records if isinstance(m, Message) and m.channel_id == c] for c in (1, 2))


def chunk_lost(data: bytes, chunk, reason: str = "CRC mismatch") -> str:
    frames, features = held(data, chunk)
    t0, t1 = ((t - OFFSET_NS) / 1e9 for t in (chunk.message_start_time, chunk.message_end_time))
    return (f"chunk at byte {chunk.chunk_start_offset} unreadable ({reason}): {len(frames) + len(features)} "
            f"messages ({len(frames)} /camera/image, {len(features)} /features), t {t0:.2f}-{t1:.2f} s, lost")


def first_frame(data: bytes, chunk) -> int:
    return held(data, chunk)[0][0]


def test_a_chunk_failing_its_crc_costs_only_its_messages(log):
    path, data, chunks = log
    bad = chunks[4]
    got, losses = seqs(write(path, flipped(data, bad.chunk_start_offset + bad.chunk_length // 2)))
    lost = held(data, bad)[0]
    assert got == [i for i in range(N) if i not in lost]
    assert losses == [chunk_lost(data, bad)]


def test_a_damaged_chunk_header_does_not_desync_the_indexed_read(log):
    path, data, chunks = log
    bad = chunks[2]
    got, losses = seqs(write(path, flipped(data, bad.chunk_start_offset + 3)))  # its length
    assert got == [i for i in range(N) if i not in held(data, bad)[0]]
    assert losses == [chunk_lost(data, bad, "record header damaged")]


def test_a_damaged_summary_falls_back_to_scanning(log):
    path, data, chunks = log
    summary_start = chunks[-1].chunk_start_offset + chunks[-1].chunk_length + 200
    got, losses = seqs(write(path, flipped(data, summary_start)))
    assert got == list(range(N))
    assert losses == ["index (summary section) unreadable (CRC mismatch): the log is read by scanning"]


def test_a_cut_log_says_how_many_bytes_were_lost(log):
    path, data, chunks = log
    end = chunks[6].chunk_start_offset + 1000
    got, losses = seqs(write(path, data[:end]))
    assert got == list(range(first_frame(data, chunks[6])))
    t0, t1 = ((t - OFFSET_NS) / 1e9 for t in (chunks[6].message_start_time, chunks[6].message_end_time))
    assert losses == [f"file cut short (not closed cleanly): the last 1000 bytes, a partly written chunk, "
                      f"t {t0:.2f}-{t1:.2f} s, unreadable, lost"]
    # cut just after a chunk's message indexes, i.e. between records: nothing is lost
    got, losses = seqs(write(path, data[:chunks[6].chunk_start_offset]))
    assert len(got) == first_frame(data, chunks[6]) and losses == []


def test_a_bad_chunk_in_a_cut_log_is_counted_from_the_message_indexes_after_it(log):
    path, data, chunks = log
    bad = chunks[3]
    damaged = flipped(data, bad.chunk_start_offset + 200)[:chunks[8].chunk_start_offset]
    got, losses = seqs(write(path, damaged))
    lost = held(data, bad)[0]
    assert got == [i for i in range(first_frame(data, chunks[8])) if i not in lost]
    assert losses == [chunk_lost(data, bad)]


def test_a_damaged_record_header_ends_a_scan_with_the_rest_reported(log):
    path, data, chunks = log
    at = chunks[5].chunk_start_offset
    damaged = bytearray(data[:chunks[9].chunk_start_offset])
    damaged[at] = 0x42  # no such opcode
    got, losses = seqs(write(path, damaged))
    assert got == list(range(first_frame(data, chunks[5])))
    assert losses == [f"record header at byte {at} damaged (opcode 0x42): the remaining "
                      f"{len(damaged) - at} bytes unreadable, lost"]


def test_damaged_metadata_and_attachment_are_skipped(log):
    path, data, _ = log
    damaged = bytearray(data)
    name_at = data.index(b"protocol") - 4  # the metadata record's name length
    damaged[name_at:name_at + 4] = struct.pack("<I", 10**6)
    damaged[data.index(b"PROTOCOL = None")] ^= 0x01
    with LogReader(write(path, damaged)) as reader:
        meta = reader.metadata()
        assert "protocol" not in meta and meta["clock"]["time_offset_ns"] == round(1.7e18)
        assert reader.attachments() == []
        assert [f.seq for f in reader.frames()] == list(range(N))
        assert reader.losses == [f"metadata record at byte {name_at - 9} unreadable (damaged metadata record "
                                 "(EndOfFile)): skipped",
                                 f"attachment record at byte {data.index(b'damage.py') - 4 - 16 - 9} unreadable "
                                 "(CRC mismatch): skipped"]


def test_undecodable_messages_in_a_good_chunk_are_skipped_and_counted_once(tmp_path):
    path = tmp_path / "payloads.mcap"
    good = RawImage(width=8, height=6, encoding="mono8", step=8, data=noisy_image(0, 8, 6).tobytes())
    short = RawImage(width=8, height=6, encoding="mono8", step=8, data=b"\x00" * 10)
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema(topics.IMAGE.schema_name, "protobuf", topics.IMAGE.schema_data)
        channel = writer.register_channel(topics.IMAGE.name, "protobuf", schema)
        good, short = good.SerializeToString(), short.SerializeToString()
        payloads = [good, b"\xff\xff\xff", short, good, good, good]
        for i, payload in enumerate(payloads):
            writer.add_message(channel, i * 10**8, payload, i * 10**8, i)
        writer.finish()
    with LogReader(path) as reader:
        for _ in range(2):  # a log read twice still counts its damage once
            assert [f.seq for f in reader.frames()] == [0, 3, 4, 5]
        [line] = reader.losses
        assert line.startswith("2 /camera/image message(s) undecodable (first at t 0.10 s: Error parsing message")
        assert line.endswith("): skipped, lost")


def test_lost_channel_records_leave_a_cut_log_without_images(log):
    path, data, chunks = log
    damaged = flipped(data, chunks[0].chunk_start_offset + 100)[:chunks[5].chunk_start_offset]
    with LogReader(write(path, damaged)) as reader:
        with pytest.raises(LogError, match=r"has no image topic \(topics: none\); damaged log: chunk at byte "
                                           rf"{chunks[0].chunk_start_offset} unreadable \(zstd: "):
            next(reader.frames())
        assert any("on channel 1, whose channel record was lost: skipped, lost" in line for line in reader.losses)


def test_a_log_with_no_readable_frame_is_bad_input(log, capsys):
    path, data, chunks = log
    damaged = flipped(data, *(c.chunk_start_offset + 100 for c in chunks))
    out = write(path, damaged)
    with LogReader(out) as reader:
        with pytest.raises(LogError, match=f"no readable frame on /camera/image; damaged log: chunk at byte "
                                           f"{chunks[0].chunk_start_offset} unreadable"):
            list(reader.frames())
    capsys.readouterr()
    assert main(["analyze", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and f"(and {len(chunks) - 1} more)" in err
