"""Fuzz: a real rig log cut at random bytes and with random single bytes flipped. `rig analyze` and
`rig info` (also with --verify) always end with 0, 1 or 2 (analyze also 3: not trustworthy) and no traceback; a damaged chunk costs its
frames, not the run, and a damaged record header in a scanned log costs the bytes up to the next chunk."""
import random

import pytest
from mcap.reader import make_reader

from rig.cli.main import main

PROTOCOL = '''
"""A short translation for the fuzz test: 4 s at 15 fps, 96x72 px."""
from rig.run.profiles import constant, dwell, ramp
from rig.run.protocol import Capture, EstimatorSpec, Protocol
from rig.core.units import um, um_s

V = um_s(6, 0, 0)
PROTOCOL = Protocol(
    name="fuzz_translation",
    description="6 um/s along +x for 3 s",
    start=um(44, 50, 50),
    profile=dwell(0.5, name="hold") + ramp((0, 0, 0), V, accel=1e-3, name="accelerate")
    + constant(V, 3.0, name="forward") + ramp(V, (0, 0, 0), accel=1e-3, name="decelerate")
    + dwell(0.5, name="stop"),
    capture=Capture(width=96, height=72, fps=15.0, scale=2.0e6, look_at=um(50, 50), marker_radius_px=4.0),
    estimator=EstimatorSpec("smo", model="translation", settings={"tau_p": 0.1}),
)
'''
CHUNK_DATA = 9 + 8 + 8 + 8 + 4 + 4 + len("zstd") + 8  # a chunk record's bytes before its compressed data


@pytest.fixture(scope="module")
def rig_log(tmp_path_factory):
    """(bytes of a real `rig run` log, its chunk indexes) (~6 chunks, 67 frames)."""
    folder = tmp_path_factory.mktemp("fuzz")
    protocol = folder / "fuzz_translation.py"
    protocol.write_text(PROTOCOL)
    out = folder / "run.mcap"
    assert main(["run", str(protocol), "--out", str(out), "--plot", str(folder / "run.png")]) == 0
    with open(out, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 5
    return out.read_bytes(), chunks


def run(capsys, *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def check(capsys, path, label: str) -> tuple[int, str]:
    """analyze, info and info --verify on one damaged log: a clean exit code, and one error line
    when not 0 (but for --verify's 1: damage found, noted on stdout)."""
    for command in (["analyze"], ["info"], ["info", "--verify"]):
        code, out, err = run(capsys, *command, str(path))
        # 3: analysed, but not trustworthy (a log cut short, frames lost with a chunk: the verdict says so)
        assert code in ((0, 1, 2, 3) if command == ["analyze"] else (0, 1, 2)), f"{label}: rig {command} exited {code}"
        assert "Traceback" not in out + err, f"{label}: rig {command}: {err}"
        if command[-1] == "--verify" and code == 1:
            assert not err and "  note: " in out, f"{label}: {out}{err}"
        elif code == 3:
            assert len(err.splitlines()) == 1 and err.startswith("rig: not trustworthy: "), f"{label}: {err}"
        elif code:
            assert len(err.splitlines()) == 1 and err.startswith("rig: error: "), f"{label}: {err}"
        if command == ["analyze"]:
            result = code, out
    return result


def in_chunk_data(chunks, offset: int) -> bool:
    return any(c.chunk_start_offset + CHUNK_DATA <= offset < c.chunk_start_offset + c.chunk_length for c in chunks)


def test_random_cuts(rig_log, tmp_path, capsys):
    data, chunks = rig_log
    path = tmp_path / "cut.mcap"
    third = chunks[2].chunk_start_offset + chunks[2].chunk_length
    for size in sorted(random.Random(20240601).sample(range(8, len(data)), 20)):
        path.write_bytes(data[:size])
        code, out = check(capsys, path, f"cut at {size}")
        if size > third:  # several chunks of frames left: analysed, and the cut reported
            assert code in (0, 3), f"cut at {size}"  # analysed (3: the verdict sees the loss)
            assert "file cut short" in out and " lost" in out, f"cut at {size}: {out}"


@pytest.mark.parametrize("cut", [False, True], ids=["indexed", "scanned"])
def test_random_byte_flips(rig_log, tmp_path, capsys, cut):
    """In a whole log (read through its index) and in one cut short (read by a scan)."""
    data, chunks = rig_log
    if cut:
        data = data[:chunks[-1].chunk_start_offset + 1000]
    path = tmp_path / "flipped.mcap"
    path.write_bytes(data)
    intact = check(capsys, path, "no flip")  # what the log says undamaged (the same path, so the same text)
    rng = random.Random(20240602)
    damaged_chunks = 0
    for _ in range(20 if not cut else 10):
        offset, bit = rng.randrange(8, len(data)), 1 << rng.randrange(8)
        damaged = bytearray(data)
        damaged[offset] ^= bit
        path.write_bytes(bytes(damaged))
        code, out = check(capsys, path, f"bit {bit:#04x} at byte {offset}")
        # frames remain: a scan also needs the channel records, in the first chunks of images
        if in_chunk_data(chunks, offset) and offset >= chunks[2 if cut else 0].chunk_start_offset:
            damaged_chunks += 1
            # a flip the decompressor never reads (a zstd frame's padding bits, its unchecked checksum)
            # leaves every decoded byte as it was, which the chunk's CRC confirms: the same analysis
            lost = "unreadable (" in out and " lost" in out
            assert code in (0, 3) and (lost or (code, out) == intact), f"flip at {offset}: {out}"
    assert damaged_chunks >= 5  # most of a rig log is chunks of frames


@pytest.mark.parametrize("byte", [0, 8], ids=["opcode", "length"])
def test_damaged_chunk_headers_in_a_scanned_log(rig_log, tmp_path, capsys, byte):
    """Each chunk header of a cut log damaged in turn (an unknown opcode, or a length far past
    the end): the scan resumes at the next chunk, so the run is still analysed."""
    data, chunks = rig_log
    data = data[:chunks[-1].chunk_start_offset + 1000]
    path = tmp_path / "header.mcap"
    # the first chunks hold the channel records; the last one is cut, so the one before has none after it
    for chunk in chunks[2:-2]:
        damaged = bytearray(data)
        damaged[chunk.chunk_start_offset + byte] ^= 0x40 if byte == 0 else 0xFF
        path.write_bytes(bytes(damaged))
        code, out = check(capsys, path, f"header of the chunk at {chunk.chunk_start_offset}")
        assert code in (0, 3) and f"record header at byte {chunk.chunk_start_offset} damaged" in out \
            and "scanning resumed at the next chunk" in out, out
