"""The simulated E-727 over its pty: every GCS command, error codes, wave generator, data recorder."""
from __future__ import annotations

import os
import signal
import socket
import time

import numpy as np
import pytest
import serial

from drivers.pi_gcs import GCSClient, GCSError, GCSTimeout
from drivers.pi_gcs.gcs import parse_gcs_array
from simulators.pi_gcs_sim import main as sim_main


def floats(client: GCSClient, command: str, axes=("1", "2", "3")) -> list[float]:
    values = client.query_floats(command, axes)
    return [values[a] for a in axes]


def wait_on_target(client: GCSClient, timeout: float = 2.0) -> None:
    deadline = time.monotonic() + timeout
    while client.query_axes("ONT?") != {"1": "1", "2": "1", "3": "1"}:
        assert time.monotonic() < deadline, "axes never on target"
        time.sleep(0.005)


def test_identity_syntax_version_and_axes(gcs):
    (idn,) = gcs.query("*IDN?")
    assert "Physik Instrumente" in idn and "E-727" in idn
    assert gcs.query("CSV?") == ["2.0"]
    assert gcs.query("SAI?") == ["1", "2", "3"] == gcs.query("SAI? ALL")
    assert floats(gcs, "TMN?") == [0.0, 0.0, 0.0] and floats(gcs, "TMX?") == [100.0, 100.0, 100.0]
    assert gcs.query("SPA? 1 0x0E000200") == ["1 0x0E000200=5.000000e-05"]


def test_servo_and_velocity_settings(gcs):
    assert gcs.query_axes("SVO?") == {"1": "1", "2": "1", "3": "1"}
    gcs.set("SVO 2 0")
    assert gcs.query_axes("SVO? 2") == {"2": "0"}
    gcs.set("VEL 1 250 3 5000")
    assert floats(gcs, "VEL?") == [250.0, 1000.0, 5000.0]
    gcs.set("VCO 1 0")
    assert gcs.query_axes("VCO?") == {"1": "0", "2": "1", "3": "1"}


def test_mov_follows_vel_then_settles(gcs):
    gcs.set("VEL 1 100")
    t0 = time.monotonic()
    gcs.set("MOV 1 10 2 20")
    assert floats(gcs, "MOV?") == [10.0, 20.0, 0.0]
    time.sleep(0.05)
    x, y, _ = floats(gcs, "POS?")
    elapsed = time.monotonic() - t0
    assert 0 < x < 100 * elapsed + 0.01  # velocity limited at 100 um/s
    assert y == pytest.approx(20.0, abs=1e-3)  # 1000 um/s: there after 20 ms
    assert int(gcs.query_byte(5, "#5"), 16) & 1  # axis 1 still moving
    assert gcs.query_axes("ONT? 1") == {"1": "0"}
    wait_on_target(gcs)
    assert floats(gcs, "POS?") == pytest.approx([10.0, 20.0, 0.0], abs=0.01)
    assert gcs.query_byte(5, "#5") == "0"
    assert gcs.query_byte(7, "#7") == "\xb1"


def test_mvr_is_relative_to_target(gcs):
    gcs.set("MOV 1 10")
    gcs.set("MVR 1 5 2 2.5")
    assert floats(gcs, "MOV?") == [15.0, 2.5, 0.0]


def test_hlt_and_stp_stop_and_latch_error_10(gcs):
    gcs.set("VEL 1 100 2 100")
    gcs.set("MOV 1 50 2 50")
    time.sleep(0.05)
    gcs.send("HLT 1")
    assert gcs.error_code() == 10
    held = floats(gcs, "MOV?")[0]
    assert 0 < held < 50
    time.sleep(0.05)
    assert floats(gcs, "POS?")[0] == pytest.approx(held, abs=0.01)
    assert floats(gcs, "POS?")[1] > held  # axis 2 kept moving
    gcs.send("STP")
    assert gcs.error_code() == 10
    assert gcs.error_code() == 0  # ERR? cleared it
    y = floats(gcs, "MOV?")[1]
    time.sleep(0.05)
    assert floats(gcs, "POS?")[1] == pytest.approx(y, abs=1e-6)


@pytest.mark.parametrize("command, code", [
    ("MOV 1", 1), ("MOV 1 abc", 1), ("FOO 1 2", 2), ("MOV 1 150", 7), ("MOV 2 -1", 7), ("MVR 1 101", 7),
    ("VEL 1 0", 8), ("VEL 1 20000", 8), ("MOV 4 1", 15), ("SVO 1 2", 17), ("WGC 9 1", 17),
    ("WAV 1 X PNT 2 1 5", 17), ("WGO 1 1", 75), ("MOV 1 1 " + "9" * 5000, 3),
])
def test_refused_commands_latch_their_error(gcs, command, code):
    before = floats(gcs, "MOV?")
    gcs.send(command)
    assert gcs.error_code() == code
    assert gcs.error_code() == 0
    assert floats(gcs, "MOV?") == before  # refused means nothing changed


def test_move_with_servo_off_is_error_5(gcs):
    gcs.set("SVO 3 0")
    gcs.send("MOV 3 10")
    assert gcs.error_code() == 5


def test_unknown_query_gets_no_reply_then_error_2(gcs):
    short = GCSClient(gcs.port, gcs.where, timeout=0.2)
    with pytest.raises(GCSTimeout, match="no complete reply to 'XYZ\\?' within 0.2 s"):
        short.query("XYZ?")
    assert gcs.error_code() == 2
    with pytest.raises(GCSTimeout):
        short.query("POS? 7")  # a refused query is silent too
    assert gcs.error_code() == 15
    with pytest.raises(GCSTimeout):
        short.query("SPA? 1 0x12345678")
    assert gcs.error_code() == 54


def test_set_raises_typed_error(gcs):
    with pytest.raises(GCSError) as info:
        gcs.set("MOV 1 120")
    assert info.value.code == 7 and info.value.meaning == "position out of limits"
    assert "PI error 7 (position out of limits) after 'MOV 1 120'" in str(info.value)


def upload(gcs: GCSClient, table: int, values: np.ndarray, chunk: int = 50) -> None:
    for first in range(0, values.size, chunk):
        part = values[first:first + chunk]
        gcs.send(f"WAV {table} {'X' if first == 0 else '&'} PNT 1 {part.size} " + " ".join(f"{v:.4f}" for v in part))
    gcs.check_error("WAV PNT")


def record_actual(gcs: GCSClient, rtr: int) -> None:
    for t in (1, 2, 3):
        gcs.set(f"DRC {t} {t} 2")
    gcs.set(f"RTR {rtr}")
    gcs.set("DRT 0 9 0")


def read_recorder(gcs: GCSClient, n: int, tables: str = "1 2 3") -> tuple[dict, np.ndarray]:
    command = f"DRR? 1 {n} {tables}"
    return parse_gcs_array(gcs.query(command), command, "sim")


def test_wave_generator_plays_pnt_table(gcs):
    """A 0.5 s ramp-and-back table on axis 1 at WTR 10 (0.5 ms per point), read back by the recorder."""
    gcs.set("MOV 1 20")
    wait_on_target(gcs)
    table = 20 + 10 * np.sin(np.linspace(0, np.pi, 1000)) ** 2
    upload(gcs, 1, table)
    assert gcs.query("WAV? 1 1") == ["1 1=1000"]
    gcs.set("WSL 1 1")
    gcs.set("WGC 1 1")
    gcs.set("WTR 1 10 1")
    assert gcs.query("WSL? 1") == ["1=1"] and gcs.query("WGC? 1") == ["1=1"] and gcs.query("WTR? 1") == ["1=10 1"]
    record_actual(gcs, 10)
    gcs.set("WGO 1 1")
    assert gcs.query("WGO? 1") == ["1=1"]
    gcs.send("MOV 1 5")
    assert gcs.error_code() == 73
    time.sleep(0.25)
    mid = floats(gcs, "POS? 1", ("1",))[0]
    assert 20.5 < mid <= 30.01
    time.sleep(0.35)
    assert gcs.query("WGO? 1") == ["1=0"]  # one cycle played, generator stopped by itself
    header, data = read_recorder(gcs, 1000, "1")
    assert header["NAME0"] == "Real Position of Axis 1" and float(header["SAMPLE_TIME"]) == pytest.approx(5e-4)
    lag = 1e-3 / 5e-4  # 1 ms servo lag in samples
    expected = np.interp(np.arange(1000) - lag, np.arange(1000), table)
    assert np.max(np.abs(data[:, 0] - expected)) < 0.05
    gcs.set("MOV 1 5")  # allowed again after the wave


def test_lin_and_sin_p_segments(gcs):
    gcs.set("WAV 1 X LIN 100 10 5 80 10 20")
    gcs.set("WAV 1 & LIN 50 -10 15 50 0 0")
    gcs.set("WAV 2 X SIN_P 400 20 40 400 100 200")
    gcs.set("WAV 2 + SIN_P 400 2 0 400 0 200")
    assert gcs.query("WAV? 1 1 2 1") == ["1 1=150", "2 1=400"]
    gcs.set("MOV 1 5 2 50")
    wait_on_target(gcs)
    gcs.set("WSL 1 1 2 2")
    gcs.set("WGC 1 1 2 1")
    gcs.set("WTR 0 1 0")  # one point per servo cycle, no interpolation
    for t, axis, opt in ((1, 1, 1), (2, 2, 1)):
        gcs.set(f"DRC {t} {axis} {opt}")
    gcs.set("DRC 3 3 0")
    assert gcs.query("DRC?")[:3] == ["1=1 1", "2=2 1", "3=3 0"]
    gcs.set("RTR 1")
    gcs.set("DRT 0 9 0")
    assert gcs.query("RTR?") == ["1"] and gcs.query("DRT? 1") == ["1=9 0"]
    gcs.set("WGO 1 1 2 1")
    time.sleep(0.1)
    counts = gcs.query_axes("DRL? 1 2 3")
    assert counts["1"] == counts["2"] and int(counts["1"]) >= 400 and counts["3"] == "0"  # table 3 is off
    _, data = read_recorder(gcs, 400, "1 2")
    lin, sin = data[:150, 0], data[:400, 1]
    assert lin[0] == 5 and lin[10] == 5 and lin[90] == pytest.approx(15) and lin[99] == pytest.approx(15)
    assert lin[100] == pytest.approx(15) and lin[149] == pytest.approx(5.2)
    assert np.all(np.diff(lin[10:91]) >= 0) and np.diff(lin[10:12])[0] < np.diff(lin[49:51])[0]  # speed-up
    # SIN_P: 40 + 20 (1 - cos) / 2 shifted by 100 points, plus a 2 um bump
    i = (np.arange(400) - 100) % 400
    base = 40 + 20 * (1 - np.cos(np.pi * i / 200)) / 2
    bump = 2 * (1 - np.cos(np.pi * np.arange(400) / 200)) / 2
    np.testing.assert_allclose(sin, base + bump, atol=1e-5)


def test_recorder_immediate_trigger_records_commanded_and_actual(gcs):
    gcs.set("DRC 1 1 1")
    gcs.set("DRC 2 1 2")
    gcs.set("RTR 20")
    gcs.set("DRT 0 4 0")
    gcs.set("MOV 1 10")
    time.sleep(0.1)
    count = int(gcs.query_axes("DRL? 1")["1"])
    assert 100 <= count <= 200  # 1 ms per sample
    header, data = read_recorder(gcs, 50, "1 2")
    assert header["DIM"] == "2" and header["NDATA"] == "50" and "Commanded" in header["NAME0"]
    assert np.all(data[:, 1] <= data[:, 0] + 1e-9)  # actual lags the commanded ramp
    short = GCSClient(gcs.port, gcs.where, timeout=0.2)
    with pytest.raises(GCSTimeout):
        short.query(f"DRR? {count + 100000} 1 1")  # past the recorded data: refused, silent
    assert gcs.error_code() == 77
    assert gcs.query("HDR?")[0] == "#RecordOptions"


def test_tcp_transport_speaks_the_same_gcs(start_sim):
    sim = start_sim("--tcp", "0")
    host, port = sim.tcp.split(":")
    assert host == "127.0.0.1"
    p = serial.serial_for_url(f"socket://{sim.tcp}", timeout=0)
    client = GCSClient(p, "tcp sim", timeout=1.0)
    assert client.query("SAI?") == ["1", "2", "3"]
    client.set("SVO 1 1")
    client.set("MOV 1 3")
    time.sleep(0.05)
    assert floats(client, "POS? 1", ("1",))[0] == pytest.approx(3, abs=0.01)
    p.close()
    with socket.socket() as s:  # loopback only: no listener on another local address
        addrs = {a[4][0] for a in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)} - {"127.0.0.1"}
        for addr in addrs:
            assert s.connect_ex((addr, int(port))) != 0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sim_exits_cleanly_on_signal(start_sim, sig):
    sim = start_sim()
    assert os.path.exists(sim.pty)
    sim.proc.send_signal(sig)
    assert sim.proc.wait(5) == 0


def test_sim_main_rejects_bad_options(capsys):
    with pytest.raises(SystemExit) as info:
        sim_main(["--start", "150"])
    assert info.value.code == 2 and "--start must be within" in capsys.readouterr().err
