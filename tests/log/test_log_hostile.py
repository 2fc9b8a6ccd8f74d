"""Hostile logs: each built to make an unbounded reader allocate gigabytes, loop for minutes, block,
or print lies, and each read in a child process within bounded time and memory, with a note (or a
one-line LogError) saying what was refused."""
import os
import signal
import struct
import subprocess
import sys
import zlib

import cv2
import lz4.frame
import pytest
import zstandard
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap_protobuf.schema import build_file_descriptor_set

from tests.helpers import mcap_bytes as mb
from tests.helpers import child_env
from tests.helpers.hostile import probe
from tests.helpers.log_frames import noisy_image
from rig.log import topics

T0 = 1_700_000_000_000_000_000
W, H = 64, 48
GOOD = W * H  # bytes of one good mono8 frame


def raw(i: int, width: int = W, height: int = H, data: bytes | None = None, stamp_s: int | None = None) -> bytes:
    image = RawImage(width=width, height=height, encoding="mono8", step=width,
                     data=noisy_image(i, width, height).tobytes() if data is None else data)
    if stamp_s is not None:
        image.timestamp.seconds = stamp_s
    return image.SerializeToString()


def image_records(payloads: list[bytes], first: int = 0, schema: bool = True) -> bytes:
    """Schema and channel (if schema) and one /camera/image message per payload."""
    head = (mb.schema(1, topics.IMAGE.schema_name, "protobuf", topics.IMAGE.schema_data)
            + mb.channel(1, 1, topics.IMAGE.name, "protobuf")) if schema else b""
    return head + b"".join(mb.message(1, first + k, T0 + (first + k) * 33_000_000, p) for k, p in enumerate(payloads))


def frames_chunk(first: int, n: int, schema: bool = False) -> bytes:
    inner = image_records([raw(first + k) for k in range(n)], first, schema)
    return mb.chunk(inner, T0 + first * 33_000_000, T0 + (first + n - 1) * 33_000_000)


def indexed(chunks: list[bytes], counts: int) -> bytes:
    """A complete log of these chunk records, its summary indexing every one."""
    log = mb.Log()
    entries = []
    for data in chunks:
        offset = log.add(data)
        entries.append(mb.chunk_index(T0, T0, offset, len(data)))
    summary = [mb.schema(1, topics.IMAGE.schema_name, "protobuf", topics.IMAGE.schema_data),
               mb.channel(1, 1, topics.IMAGE.name, "protobuf"), *entries,
               mb.statistics(counts, T0, T0 + counts * 33_000_000, {1: counts}, len(chunks))]
    return log.finish(summary)


def write(tmp_path, name: str, data: bytes):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def frame_count(result: dict) -> int:
    return len(result["frames"].get(topics.IMAGE.name, []))


def noted(result: dict, *words: str) -> str:
    """The loss line holding every word; the log was otherwise read and `rig info --verify` exit 1."""
    lines = [line for line in result.get("losses", []) if all(w in line for w in words)]
    assert lines, result.get("losses", result)
    assert result["info"] == 1 and "  note: " in result["info_out"], result["info_out"]
    return lines[0]


@pytest.fixture(scope="module")
def zstd_4gib() -> bytes:
    """zstd data inflating to 4 GiB of zeros (about 130 kB)."""
    compressor = zstandard.ZstdCompressor(level=1).compressobj()
    block = bytes(64 << 20)
    return b"".join([*(compressor.compress(block) for _ in range(64)), compressor.flush()])


@pytest.fixture(scope="module")
def lz4_1gib() -> bytes:
    compressor = lz4.frame.LZ4FrameCompressor()
    block = bytes(64 << 20)
    return b"".join([compressor.begin(), *(compressor.compress(block) for _ in range(16)), compressor.flush()])


# -- decompression bombs -------------------------------------------------------------------------

@pytest.mark.parametrize("declared", ["honest", "lying"])
@pytest.mark.parametrize("codec", ["zstd", "lz4"])
def test_decompression_bombs(tmp_path, zstd_4gib, lz4_1gib, codec, declared):
    """A chunk inflating to 4 GiB (zstd) or 1 GiB (lz4) between two good ones: declared as such it
    is over MAX_CHUNK_BYTES and never decompressed; declared as 1 MiB it is decompressed into
    1 MiB + 1 byte and refused there. The good chunks' frames are read either way."""
    bomb = zstd_4gib if codec == "zstd" else lz4_1gib
    size = (4 << 30 if codec == "zstd" else 1 << 30) if declared == "honest" else 1 << 20
    chunks = [frames_chunk(0, 3, schema=True), mb.chunk(b"", T0, T0, codec, bomb, declared=size), frames_chunk(3, 3)]
    result = probe(write(tmp_path, "bomb.mcap", indexed(chunks, 6)), f"{codec} bomb, size {declared}")
    assert frame_count(result) == 6
    if declared == "honest":
        noted(result, f"declares {size} bytes uncompressed, over the", "MAX_CHUNK_BYTES")
    else:
        noted(result, f"{codec}: more than the {size} bytes it declares")


# -- image bombs ---------------------------------------------------------------------------------

def png_claiming(width: int, height: int, colour: int = 2, bits: int = 8) -> bytes:
    def part(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, bits, colour, 0, 0, 0)
    rows = zlib.compress(bytes(1 + width * 3) * 4)  # a few rows of the image it claims
    return b"\x89PNG\r\n\x1a\n" + part(b"IHDR", ihdr) + part(b"IDAT", rows) + part(b"IEND", b"")


def jpeg_claiming(width: int, height: int) -> bytes:
    ok, data = cv2.imencode(".jpg", noisy_image(0, 16, 16))
    data = bytearray(data.tobytes())
    sof = data.index(b"\xff\xc0")
    struct.pack_into(">HH", data, sof + 5, height, width)
    return bytes(data)


def compressed_log(payloads: list[bytes]) -> bytes:
    descriptor = build_file_descriptor_set(CompressedImage).SerializeToString()
    inner = (mb.schema(1, "foxglove.CompressedImage", "protobuf", descriptor)
             + mb.channel(1, 1, "/cam", "protobuf")
             + b"".join(mb.message(1, k, T0 + k * 33_000_000, CompressedImage(data=p, format="png").SerializeToString())
                        for k, p in enumerate(payloads)))
    log = mb.Log()
    log.add(mb.chunk(inner, T0, T0 + len(payloads) * 33_000_000))
    return log.cut()  # scanned: no summary needed


@pytest.mark.parametrize("bomb", ["png 30000x30000", "png 16000x16000 rgba16", "jpeg 60000x60000"])
def test_compressed_image_bombs_are_refused_from_their_header(tmp_path, bomb):
    if bomb.startswith("jpeg"):
        bad = jpeg_claiming(60000, 60000)
    elif "rgba16" in bomb:
        bad = png_claiming(16000, 16000, colour=6, bits=16)
    else:
        bad = png_claiming(30000, 30000)
    ok, good = cv2.imencode(".png", noisy_image(1, W, H))
    result = probe(write(tmp_path, "image_bomb.mcap", compressed_log([good.tobytes(), bad, good.tobytes()])),
                   f"image bomb {bomb}")
    assert len(result["frames"]["/cam"]) == 2
    [line] = [line for line in result["losses"] if "undecodable" in line]
    assert "1 /cam message(s) undecodable" in line and "not decoded" in line
    assert ("MAX_IMAGE_BYTES" if "rgba16" in bomb else "MAX_IMAGE_SIDE") in line


def test_raw_images_that_disagree_with_their_data_or_are_empty(tmp_path):
    payloads = [raw(0), raw(1, 100_000, 100_000, data=b"\0" * 100), raw(2, data=b"\0" * 100),
                raw(3, 0, 0, data=b""), raw(4)]
    log = mb.Log()
    log.add(mb.chunk(image_records(payloads), T0, T0 + 5 * 33_000_000))
    result = probe(write(tmp_path, "raw.mcap", log.cut()), "raw image lies, 0x0")
    assert frame_count(result) == 2
    [line] = [line for line in result["losses"] if "undecodable" in line]
    assert line.startswith("3 /camera/image message(s) undecodable (first at t 1700000000.03 s: raw mono8 "
                           "image is 100000x100000, over the 16384 px cap")


def test_a_frame_size_changing_mid_stream_is_skipped_and_noted(tmp_path):
    payloads = [raw(0), raw(1), raw(2, 32, 24), raw(3), raw(4, 32, 24)]
    log = mb.Log()
    log.add(mb.chunk(image_records(payloads), T0, T0 + 5 * 33_000_000))
    result = probe(write(tmp_path, "sizes.mcap", log.cut()), "frame size change")
    assert [f[1:] for f in result["frames"][topics.IMAGE.name]] == [[W, H]] * 3
    assert ("2 /camera/image frame(s) not of the stream's 64x48 px "
            "(first at t 1700000000.07 s: 32x24): skipped") in result["losses"]


# -- amplification and lies in the container ---------------------------------------------------

def test_a_chunk_index_repeating_one_chunk_reads_it_once(tmp_path):
    """3000 index entries pointing at one 30-frame chunk: 30 frames, not 90,000."""
    log = mb.Log()
    data = frames_chunk(0, 30, schema=True)
    offset = log.add(data)
    entries = [mb.chunk_index(T0, T0, offset, len(data))] * 3000
    summary = [mb.schema(1, topics.IMAGE.schema_name, "protobuf", topics.IMAGE.schema_data),
               mb.channel(1, 1, topics.IMAGE.name, "protobuf"), *entries,
               mb.statistics(30, T0, T0, {1: 30}, 3000)]
    result = probe(write(tmp_path, "repeats.mcap", log.finish(summary)), "chunk index x3000")
    assert frame_count(result) == 30
    noted(result, "index lists 2999 chunk(s) again or inside another one: ignored")


def test_a_record_claiming_2_62_bytes_inside_a_chunk_is_reported_by_verify(tmp_path):
    """A message record inside a chunk (whose CRC holds) claims 2^62 bytes: read as it says, it
    would swallow the four frames after it; they are lost, and said to be, not passed as intact."""
    inner = image_records([raw(0)])
    inner += mb.message(1, 1, T0 + 33_000_000, raw(1), length=1 << 62)
    inner += b"".join(mb.message(1, k, T0 + k * 33_000_000, raw(k)) for k in range(2, 6))
    result = probe(write(tmp_path, "swallow.mcap", indexed([mb.chunk(inner, T0, T0)], 6)), "record of 2^62 bytes")
    assert frame_count(result) == 1
    noted(result, "misframed inside (a message at byte", f"claims {1 << 62} bytes", "unreadable, lost")


def test_a_log_whose_writer_was_killed_fails_verify(tmp_path):
    """SIGKILL between flushes leaves whole chunks and no footer: every frame written reads, and
    `rig info --verify` exits 1 saying the file was cut short, as the README promises."""
    path = tmp_path / "killed.mcap"
    writer = ("import time\n"
              "from tests.helpers.log_frames import noisy_image\nfrom drivers.interfaces import Frame\n"
              "from rig.log.writer import Recorder\n"
              f"rec = Recorder({str(path)!r}, flush_interval=0.1)\n"
              "for i in range(5):\n    rec.image(Frame(noisy_image(i, 64, 48), t=i / 30, seq=i))\n"
              "time.sleep(0.3); rec.event(0.2, 'info', 'flushed'); time.sleep(0.3)\n"
              "print('ready', flush=True); time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", writer], stdout=subprocess.PIPE, text=True, env=child_env())
    try:
        assert proc.stdout.readline().strip() == "ready"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    result = probe(path, "SIGKILLed writer")
    assert frame_count(result) == 5
    line = noted(result, "file cut short (not closed cleanly)")
    assert result["losses"] == [line]


def ros2_log(definition: str, messages: int, size: int) -> bytes:
    inner = (mb.schema(1, "sensor_msgs/msg/Image", "ros2msg", definition.encode())
             + mb.channel(1, 1, "/ros/image", "cdr")
             + b"".join(mb.message(1, k, T0 + k, bytes(size)) for k in range(messages)))
    log = mb.Log()
    log.add(mb.chunk(inner, T0, T0 + messages, "zstd", zstandard.compress(inner), declared=len(inner)))
    return log.cut()


NOTHING = "\n================================================================================\nMSG: test_msgs/Nothing\n"


def test_a_ros2_schema_with_a_billion_element_array_is_refused(tmp_path):
    from tests.helpers.ros2_msgdefs import ROS_IMAGE
    definition = ROS_IMAGE.replace("uint8[] data\n", "uint8[] data\ntest_msgs/Nothing[1000000000] pad\n") + NOTHING
    result = probe(write(tmp_path, "ros2_fixed.mcap", ros2_log(definition, 3, 8 << 20)), "ros2 Nothing[1e9]")
    [error] = result["errors"]
    assert "/ros/image: schema 'sensor_msgs/msg/Image' unreadable" in error and "1000000" in error
    assert "MAX_DECODED_OBJECTS" in error


def test_a_ros2_message_that_could_decode_to_millions_of_objects_is_skipped(tmp_path):
    """A variable-length array of an empty type: 8 MiB of zeros (tiny in a zstd chunk) would be
    8 million objects per message; each is refused before decoding."""
    from tests.helpers.ros2_msgdefs import ROS_IMAGE
    definition = ROS_IMAGE.replace("uint8[] data\n", "uint8[] data\ntest_msgs/Nothing[] pad\n") + NOTHING
    result = probe(write(tmp_path, "ros2_dynamic.mcap", ros2_log(definition, 3, 8 << 20)), "ros2 Nothing[] x 8 MiB")
    [error] = result["errors"]
    assert "no readable frame on /ros/image; damaged log: 3 /ros/image message(s) undecodable" in error
    assert "could decode to" in error and "MAX_DECODED_OBJECTS" in error


# -- times ---------------------------------------------------------------------------------------

def test_stamps_of_2_62_seconds_fall_back_to_the_log_time(tmp_path):
    log = mb.Log()
    log.add(mb.chunk(image_records([raw(k, stamp_s=1 << 62) for k in range(4)]), T0, T0))
    result = probe(write(tmp_path, "stamps.mcap", log.cut()), "stamps of 2^62 s")
    times = [f[0] for f in result["frames"][topics.IMAGE.name]]
    assert times == [(T0 + k * 33_000_000) / 1e9 for k in range(4)]  # distinct, not collapsed
    noted(result, "4 /camera/image frame(s) stamped at no physical time "
          f"(first: {(1 << 62) * 10**9} ns", "their log time used instead")


@pytest.mark.parametrize("offset", ["1e30", "NaN", "true"])
def test_a_clock_offset_that_is_no_physical_time_is_ignored(tmp_path, offset):
    log = mb.Log()
    exact = "1" + "0" * 30 if offset == "1e30" else offset
    log.add(mb.metadata("clock", {"time_offset_ns": exact, "_json": '["time_offset_ns"]'}))
    log.add(mb.chunk(image_records([raw(k) for k in range(3)]), T0, T0))
    result = probe(write(tmp_path, "offset.mcap", log.cut()), f"clock offset {offset}")
    times = [f[0] for f in result["frames"][topics.IMAGE.name]]
    assert times == [(T0 + k * 33_000_000) / 1e9 for k in range(3)]
    assert any("metadata 'clock'" in line for line in result["losses"]), result["losses"]


# -- files that are not logs ---------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_non_regular_files_are_refused_without_blocking(tmp_path, kind):
    if kind == "fifo":
        path = tmp_path / "pipe.mcap"
        os.mkfifo(path)
    else:
        path = tmp_path / "zero.mcap"
        path.symlink_to("/dev/zero")
    result = probe(path, f"non-regular file: {kind}")
    assert result["error"] == f"{path}: is {'a FIFO' if kind == 'fifo' else 'a character device'}, not an MCAP " \
                              "log (only regular files are read)"
    assert result["info"] == 2 and result["stderr"].startswith("rig: error: ")


def test_an_8_gb_sparse_file_is_read_in_bounded_time(tmp_path):
    """Three frames, then 8 GB of hole, then the closing magic: the footer is zeros, so the log is
    scanned; the hole is skipped, not read, in the search for a chunk after it."""
    log = mb.Log()
    log.add(frames_chunk(0, 3, schema=True))
    path = write(tmp_path, "sparse.mcap", log.cut())
    with open(path, "r+b") as f:
        f.truncate(8 << 30)
        f.seek(0, os.SEEK_END)
        f.write(mb.MAGIC)
    result = probe(path, "8 GB sparse file")
    assert frame_count(result) == 3
    assert result["losses"][0].startswith("index (summary section) unreadable (record header damaged)")
    noted(result, "record header at byte", "damaged (opcode 0x00): the remaining", "bytes unreadable, lost")


# -- text from the log ---------------------------------------------------------------------------

def test_control_characters_in_names_are_escaped_and_json_is_strict(tmp_path, capsys):
    """A topic and schema named to retitle and clear the terminal print as inert escapes."""
    import json

    from rig.cli.main import main

    evil = "\x1b]0;TITLE\x07\x1b[2J"
    log = mb.Log()
    inner = (mb.schema(1, evil, "jsonschema", b"{}") + mb.channel(1, 1, "/x" + evil, "json")
             + mb.message(1, 0, T0, b'{"t": 1.0}'))
    log.add(mb.metadata("evil" + evil, {"k" + evil: "v" + evil}))
    log.add(mb.chunk(inner, T0, T0))
    path = write(tmp_path, "evil.mcap", log.cut())
    capsys.readouterr()
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x07" not in out
    assert "/x\\x1b]0;TITLE\\x07\\x1b[2J" in out
    assert main(["info", str(path), "--json"]) == 0

    def no_constants(name):
        raise ValueError(f"bare {name}")
    parsed = json.loads(capsys.readouterr().out, parse_constant=no_constants)
    assert parsed["summary"]["topics"][0]["topic"] == "/x" + evil  # JSON carries the name, escaped by JSON
