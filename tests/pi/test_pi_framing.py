"""GCS framing: reply termination, continuation lines, single-byte commands, array replies."""
from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from drivers.pi_gcs.gcs import (GCSProtocolError, parse_axis_values, parse_gcs_array, reply_end,
                                split_reply)


def read_reply(port: serial.Serial, timeout: float = 1.0) -> bytes:
    """Raw bytes up to the first LF not preceded by a space (what a GCS client must wait for)."""
    buf = bytearray()
    deadline = time.monotonic() + timeout
    while reply_end(buf) < 0:
        assert time.monotonic() < deadline, f"incomplete reply {bytes(buf)!r}"
        buf += port.read(max(1, port.in_waiting))
    return bytes(buf)


@pytest.mark.parametrize("buf, end", [
    (b"", -1), (b"0", -1), (b"0\n", 2), (b"1 \n2 \n3", -1), (b"1 \n2 \n3\n", 8), (b"\n", 1),
    (b"1 \n2\nextra", 5),
])
def test_reply_end_waits_for_lf_without_leading_space(buf, end):
    assert reply_end(buf) == end


def test_split_reply_joins_continuations():
    assert split_reply(b"1=6.000000 \n2=0.000000 \n3=0.000000\n", "POS?", "x") == [
        "1=6.000000", "2=0.000000", "3=0.000000"]
    assert split_reply("\xb1\n".encode("cp1252"), "#7", "x") == ["\xb1"]


@pytest.mark.parametrize("raw", [b"\x1b\x9d\xff\n", b"1=\x00\x02\n", b"\x81\n"])
def test_split_reply_rejects_junk(raw):
    with pytest.raises(GCSProtocolError, match="garbage in reply to 'POS\\?'"):
        split_reply(raw, "POS?", "sim")


def test_parse_axis_values_and_malformed():
    assert parse_axis_values(["1=1", "B=0.5"], "ONT?", "x") == {"1": "1", "B": "0.5"}
    with pytest.raises(GCSProtocolError, match="unexpected reply to 'POS\\?'"):
        parse_axis_values(["hello"], "POS?", "sim")


def test_parse_gcs_array_header_and_rows():
    lines = ["# TYPE = 1", "# SEPARATOR = 32", "# DIM = 2", "# SAMPLE_TIME = 5.0e-04", "# NDATA = 3",
             "# NAME0 = Real Position of Axis 1", "# NAME1 = Real Position of Axis 2", "# END_HEADER",
             "1.0 2.0", "3.0 4.0", "5.0 6.0"]
    header, data = parse_gcs_array(lines, "DRR? 1 3", "x")
    assert header["NAME1"] == "Real Position of Axis 2" and float(header["SAMPLE_TIME"]) == 5e-4
    np.testing.assert_array_equal(data, [[1, 2], [3, 4], [5, 6]])
    with pytest.raises(GCSProtocolError, match="3 rows for NDATA=4"):
        parse_gcs_array(lines[:4] + ["# NDATA = 4"] + lines[5:], "DRR?", "x")
    with pytest.raises(GCSProtocolError, match="END_HEADER"):
        parse_gcs_array(lines[:7], "DRR?", "x")


def test_multiline_reply_over_pty(port):
    port.write(b"SAI?\n")
    assert read_reply(port) == b"1 \n2 \n3\n"
    port.write(b"POS?\n")
    assert read_reply(port) == b"1=0.000000 \n2=0.000000 \n3=0.000000\n"
    port.write(b"POS? 2\n")
    assert read_reply(port) == b"2=0.000000\n"


def test_commands_are_case_insensitive(port):
    port.write(b"sai? all\n")
    assert read_reply(port) == b"1 \n2 \n3\n"
    port.write(b"*idn?\n")
    assert b"E-727" in read_reply(port)


def test_single_byte_commands_have_no_lf(port):
    port.write(b"\x07")
    assert read_reply(port) == b"\xb1\n"
    port.write(b"SVO 1 1\nMOV 1 50\n\x05")
    assert read_reply(port) == b"1\n"  # axis 1 still moving: bit 0 of the hex mask
    port.write(b"\x18")  # #24 stop all: no reply, latches error 10
    port.write(b"ERR?\n")
    assert read_reply(port) == b"10\n"
    port.write(b"ERR?\n")
    assert read_reply(port) == b"0\n"


def test_single_byte_acts_inside_a_line(port):
    """#24 is executed at once even between the bytes of another command (that line still completes)."""
    port.write(b"SVO 1 1\nMOV 1 80\n")
    port.write(b"PO\x18S?\n")
    reply = read_reply(port)
    assert reply.startswith(b"1=") and float(reply.split(b"=")[1].split()[0]) < 80
    port.write(b"ERR?\n")
    assert read_reply(port) == b"10\n"

