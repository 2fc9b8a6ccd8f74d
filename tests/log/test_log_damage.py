"""Damaged logs: what is readable is read, what is not is listed in LogReader.losses, never a traceback."""
import io
import json
import struct
import tracemalloc

import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import Writer

from drivers.interfaces import Frame
from tests.helpers.log_frames import noisy_image
from rig.log import topics
from rig.cli.main import main
from rig.log.reader import LogError, LogReader
from rig.log.writer import Recorder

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


def t_s(ns: int) -> str:
    return f"{(ns - OFFSET_NS) / 1e9:.2f}"


def skipped_line(chunks, last: int, k: int, at: int, reason: str) -> str:
    """The loss line for a scan that stopped at byte `at` after framing chunks[last] and resumed at chunks[k]."""
    resume = chunks[k].chunk_start_offset
    return (f"record header at byte {at} damaged ({reason}): bytes {at}-{resume - 1} skipped, scanning resumed "
            f"at the next chunk (byte {resume}); any messages logged "
            f"t {t_s(chunks[last].message_end_time)}-{t_s(chunks[k].message_start_time)} s lost")


@pytest.mark.parametrize("where", ["opcode", "length"])
def test_a_damaged_record_header_in_a_crashed_log_is_skipped_to_the_next_chunk(log, where):
    """A crashed log (no footer, so scanned) with chunk 5's header damaged mid-file: the scan
    resumes at chunk 6, so only chunk 5's frames are lost, and the loss line names the bytes skipped."""
    path, data, chunks = log
    crashed = data[:chunks[9].chunk_start_offset]
    whole, _ = seqs(write(path, crashed))
    at = chunks[5].chunk_start_offset
    damaged = bytearray(crashed)
    if where == "opcode":
        damaged[at] = 0x42  # no such opcode
        reason = "opcode 0x42"
    else:
        damaged[at + 8] ^= 0xFF  # the top byte of its length: far past the end of the file
        length = struct.unpack_from("<Q", damaged, at + 1)[0]
        reason = f"chunk of {length} bytes runs past the end"
    got, losses = seqs(write(path, damaged))
    lost = held(data, chunks[5])[0]
    assert got == [i for i in whole if i not in lost]
    assert len(got) == len(whole) - len(lost) > first_frame(data, chunks[6])  # frames after the damage too
    assert losses == [skipped_line(chunks, 4, 6, at, reason)]


def test_a_chunk_length_damaged_within_the_file_costs_no_frames(log):
    """Chunk 5's record length damaged to a value that still fits in the file. The chunk itself
    reads (its fields carry their own lengths and its CRC passes), but the scan then jumps into
    chunk 7's data and stops on the garbage there. It resumes at the first whole chunk after the
    last chunk it framed (chunk 6), not after the garbage, so chunks 6 and 7 are read too."""
    path, data, chunks = log
    crashed = data[:chunks[9].chunk_start_offset]
    whole, _ = seqs(write(path, crashed))
    at = chunks[5].chunk_start_offset
    inside_7 = chunks[7].chunk_start_offset + chunks[7].chunk_length // 2
    damaged = bytearray(crashed)
    struct.pack_into("<Q", damaged, at + 1, inside_7 - at - 9)  # the length counts from after the header
    got, losses = seqs(write(path, damaged))
    assert got == whole
    assert len(losses) == 1 and losses[0].startswith("record header at byte ")
    assert (f"the records after the chunk at byte {at} misframed, scanning resumed at the next chunk "
            f"(byte {chunks[6].chunk_start_offset})") in losses[0], losses


def test_the_search_for_the_next_chunk_streams(log):
    """16 MB of noise between a damaged header and the next chunk: searched in blocks, so memory
    stays at about a block (1 MiB), not the bytes skipped."""
    path, data, chunks = log
    at, resume = chunks[5].chunk_start_offset, chunks[6].chunk_start_offset
    noise = np.random.default_rng(5).bytes(16 << 20)
    damaged = data[:at] + b"\x42" + data[at + 1:resume] + noise + data[resume:chunks[9].chunk_start_offset]
    out = write(path, damaged)
    tracemalloc.start()
    try:
        with LogReader(out) as reader:
            got = [f.seq for f in reader.frames()]
            losses = reader.losses
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert got == [i for i in range(first_frame(data, chunks[9])) if i not in held(data, chunks[5])[0]]
    assert [line.split(";")[0] for line in losses] == [
        f"record header at byte {at} damaged (opcode 0x42): bytes {at}-{resume + len(noise) - 1} skipped, "
        f"scanning resumed at the next chunk (byte {resume + len(noise)})"]
    assert peak < 4e6, f"peak {peak / 1e6:.1f} MB searching {len(noise) / 1e6:.0f} MB"


def test_a_damaged_message_index_header_costs_no_frames(log):
    path, data, chunks = log
    at = chunks[3].chunk_start_offset + chunks[3].chunk_length  # its first message index
    damaged = bytearray(data[:chunks[9].chunk_start_offset])
    damaged[at] = 0x42
    got, losses = seqs(write(path, damaged))
    assert got == list(range(first_frame(data, chunks[9])))
    assert losses == [skipped_line(chunks, 3, 4, at, "opcode 0x42")]


def test_a_damaged_record_header_with_no_chunk_after_it_ends_the_scan(log):
    path, data, chunks = log
    at = chunks[8].chunk_start_offset
    damaged = bytearray(data[:chunks[9].chunk_start_offset])
    damaged[at] = 0x42
    got, losses = seqs(write(path, damaged))
    assert got == list(range(first_frame(data, chunks[8])))
    assert losses == [f"record header at byte {at} damaged (opcode 0x42): the remaining "
                      f"{len(damaged) - at} bytes unreadable, lost"]


def test_info_verify_reads_every_chunk(log, capsys):
    """`rig info` reads the index only; --verify reads every chunk: exit 0 when clean, 1 with
    the damage noted (a finding about the log, not bad input)."""
    path, data, chunks = log
    capsys.readouterr()
    assert main(["info", str(path), "--verify"]) == 0
    clean = capsys.readouterr().out
    assert "note:" not in clean and "verified: every chunk and attachment read back intact" in clean
    bad = chunks[4]
    damaged = write(path, flipped(data, bad.chunk_start_offset + bad.chunk_length // 2))
    assert main(["info", str(damaged)]) == 0  # the index alone looks sound
    assert "note:" not in capsys.readouterr().out
    assert main(["info", str(damaged), "--verify"]) == 1
    out = capsys.readouterr().out
    assert [line for line in out.splitlines() if "note:" in line] == [f"  note: {chunk_lost(data, bad)}"]
    assert "verified" not in out
    assert main(["info", str(damaged), "--verify", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["losses"] == [chunk_lost(data, bad)]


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
