"""Hostile input against the simulated E-727: refused before any work, never stalling other clients.

Each abuse runs while a second client (the pty, as rig uses it) asks `*IDN?` and `POS?`; the
simulator's peak memory (VmHWM) stays bounded and it logs no traceback. Bounds are generous: the
machine is shared.
"""
from __future__ import annotations

import os
import resource
import signal
import socket
import time

import pytest
import serial

from drivers.pi_gcs import GCSClient
from simulators.pi_gcs_sim import WAVE_TABLE_POINTS, Link, NanoCubeController
from simulators.pi_gcs_sim import main as sim_main
from simulators.pty_link import MAX_CLIENTS

PROMPT = 1.0  # s, generous bound for one answer while an abuser misbehaves
MEMORY_MB = 200  # peak resident memory allowed to the simulator process


def status_mb(pid: int, field: str) -> float:
    """VmRSS / VmHWM of a process in MB, from /proc."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise KeyError(field)


def assert_answers(client: GCSClient, times: int = 3) -> float:
    """The client gets *IDN? and POS? answered promptly; returns the slowest answer in s."""
    slowest = 0.0
    for _ in range(times):
        t0 = time.monotonic()
        assert "E-727" in client.query("*IDN?")[0]
        assert set(client.query_axes("POS?")) == {"1", "2", "3"}
        slowest = max(slowest, time.monotonic() - t0)
    assert slowest < PROMPT
    return slowest


class Abused:
    """A simulator with TCP, a pty client, and checks for memory and stderr at the end."""

    def __init__(self, sim) -> None:
        self.sim = sim
        self.pid = sim.proc.pid
        self.rss_before = status_mb(self.pid, "VmRSS")
        self._port = serial.serial_for_url(sim.pty, baudrate=115200, timeout=0)
        self.pty = GCSClient(self._port, "pty", timeout=5.0)
        self.pty.set("SVO 1 1 2 1 3 1")
        self._tcp_ports: list[serial.SerialBase] = []

    def tcp_client(self, timeout: float = 5.0) -> GCSClient:
        p = serial.serial_for_url(f"socket://{self.sim.tcp}", timeout=0)
        self._tcp_ports.append(p)
        return GCSClient(p, "tcp", timeout=timeout)

    def raw_tcp(self) -> socket.socket:
        host, port = self.sim.tcp.split(":")
        return socket.create_connection((host, int(port)), timeout=5.0)

    def wait_served(self, timeout: float = 5.0) -> None:
        """Wait until a new TCP client gets *IDN? answered."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.raw_tcp() as sock:
                sock.settimeout(1.0)
                try:
                    sock.sendall(b"*IDN?\n")
                    if b"E-727" in sock.recv(4096):
                        return
                except OSError:
                    pass
            time.sleep(0.05)
        raise AssertionError("no new TCP client was served")

    def peak_mb(self) -> float:
        return status_mb(self.pid, "VmHWM")

    def finish(self) -> str:
        """Stop the simulator; its exit must be clean, its peak memory bounded, its stderr free of tracebacks."""
        for p in [self._port, *self._tcp_ports]:
            p.close()
        peak = self.peak_mb()
        self.sim.proc.send_signal(signal.SIGTERM)
        code = self.sim.proc.wait(10)
        err = self.sim.proc.stderr.read().decode(errors="replace")
        print(f"RSS before {self.rss_before:.1f} MB, peak {peak:.1f} MB; stderr: {err.strip()!r}")
        assert code == 0
        assert "Traceback" not in err
        assert peak < MEMORY_MB
        return err


@pytest.fixture
def abused(start_sim):
    return Abused(start_sim("--tcp", "0"))


# -- arguments ---------------------------------------------------------------------------------
HOSTILE_LINES = [
    ("WAV 1 X LIN INF 1 0 1 0 0", 25), ("WAV 1 X LIN NAN 1 0 1 0 0", 25), ("WAV 1 X LIN 1E12 1 0 1 0 0", 67),
    ("WAV 1 X SIN_P 1E18 1 0 1E18 0 5E17", 67), ("WAV 1 X LIN 50000000 1 0 50000000 0 0", 67),
    ("WAV 1 X LIN 1E400 1 0 1 0 0", 25), ("WAV 1 X LIN 10 NAN 0 10 0 0", 25), ("WAV 1 X LIN 10 1 INF 10 0 0", 25),
    ("WAV 1 X LIN 10 1E308 1E308 10 0 0", 17), ("WAV 1 X PNT 1 3 1 NAN 2", 25), ("WAV 1 X PNT 1 2 1 -INF", 25),
    ("WAV 1 X PNT 1 99999999999 1", 67), (f"WAV 1 X LIN {WAVE_TABLE_POINTS + 1} 1 0 10 0 0", 67),
    ("WGC 1 99999999999", 17), ("WTR 1 99999999999 1", 17), ("RTR 99999999999", 17),
    ("MOV 1 NAN", 25), ("MVR 1 INF", 25), ("VEL 1 NAN", 25), ("VEL 1 1E400", 25),
]


def test_hostile_arguments_answer_the_controllers_error_before_allocating(abused):
    gcs = abused.pty
    gcs.set(f"WAV 2 X LIN {WAVE_TABLE_POINTS} 10 0 {WAVE_TABLE_POINTS} 0 0")
    slowest = 0.0
    for line, code in HOSTILE_LINES + [("WAV 2 & LIN 1 1 0 1 0 0", 67), ("WAV 2 + PNT 1 2 1 NAN", 25)]:
        t0 = time.monotonic()
        gcs.send(line)
        assert gcs.error_code() == code, line
        slowest = max(slowest, time.monotonic() - t0)
        assert gcs.query("WAV? 1 1 2 1") == ["1 1=0", f"2 1={WAVE_TABLE_POINTS}"], line  # nothing changed
    print(f"slowest refusal {slowest * 1e3:.1f} ms")
    assert slowest < PROMPT
    gcs.send("WSL 1 1")
    gcs.send("WGO 1 1")
    assert gcs.error_code() == 75  # the NaN points never made a table to play
    assert_answers(gcs)
    assert abused.peak_mb() < MEMORY_MB
    assert abused.finish() == ""  # refused commands are answered, not logged


def test_a_nan_point_is_never_played():
    ctl = NanoCubeController()
    link = Link(ctl, None)
    link.feed(b"SVO 1 1\nWAV 1 X PNT 1 3 1 2 NAN\nWSL 1 1\nWGO 1 1\n")
    assert ctl.waves == {} and not ctl.generators[1].running


# -- stopping the wave generator ---------------------------------------------------------------
@pytest.mark.parametrize("how", ["STP", "#24", "WGO 1 0", "HLT 1"])
def test_the_wave_generator_stops_on_command_and_the_axis_holds(abused, how):
    gcs = abused.pty
    gcs.set("WAV 1 X SIN_P 2000 40 30 2000 0 1000")
    gcs.set("WSL 1 1")
    gcs.set("WGC 1 0")  # endless
    gcs.set("WGO 1 1")
    time.sleep(0.2)
    assert gcs.query_axes("WGO? 1") == {"1": "1"}
    if how == "#24":
        gcs.stop_all()
    else:
        gcs.send(how)
    assert gcs.query_axes("WGO? 1") == {"1": "0"}
    assert gcs.error_code() == (0 if how == "WGO 1 0" else 10)
    time.sleep(0.05)  # the 1 ms lag settles
    held = gcs.query_floats("POS?", ["1"])["1"]
    time.sleep(1.0)
    assert gcs.query_floats("POS?", ["1"])["1"] == pytest.approx(held, abs=1e-3)
    assert int(gcs.query_byte(5, "#5"), 16) & 1 == 0
    abused.finish()


# -- clients that misbehave --------------------------------------------------------------------
def _flood_without_reading(sock: socket.socket, line: bytes, seconds: float = 1.0) -> int:
    """Send `line` over and over without reading a reply, until the simulator stops taking it."""
    sock.setblocking(False)
    sent, deadline = 0, time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            sent += sock.send(line * 256)
        except BlockingIOError:
            time.sleep(0.01)
    return sent


@pytest.mark.parametrize("query", ["*IDN?", "DRR? 1 100000 1 2 3"])
def test_a_client_that_never_reads_stalls_nobody(abused, query):
    gcs = abused.pty
    if query.startswith("DRR?"):
        gcs.set("RTR 1")
        gcs.set("DRT 0 4 0")  # record from now, every servo cycle
        time.sleep(1.0)
    other = abused.tcp_client()
    abuser = abused.raw_tcp()
    t0 = time.monotonic()
    sent = _flood_without_reading(abuser, query.encode() + b"\n")
    slowest = max(assert_answers(gcs, 10), assert_answers(other, 10))
    print(f"{query}: abuser sent {sent} bytes in {time.monotonic() - t0:.2f} s; slowest answer to others "
          f"{slowest * 1e3:.1f} ms")
    assert sent < 64 << 20  # the simulator stopped reading it (only kernel buffers filled)
    assert abused.peak_mb() < MEMORY_MB
    abuser.close()
    time.sleep(0.2)
    assert_answers(other)
    abused.finish()


def test_more_connections_than_select_can_watch(abused):
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < 1300:
        pytest.skip(f"needs 1300 file descriptors here, the limit is {soft}")
    t0 = time.monotonic()
    crowd = [abused.raw_tcp() for _ in range(1100)]
    print(f"1100 connections in {time.monotonic() - t0:.2f} s")
    assert_answers(abused.pty)
    assert abused.sim.proc.poll() is None
    served = 0
    for sock in crowd:  # the first MAX_CLIENTS are served, the rest closed at once
        sock.settimeout(2.0)
        sock.sendall(b"*IDN?\n")
        try:
            served += b"E-727" in sock.recv(4096)
        except (ConnectionResetError, BrokenPipeError, TimeoutError):
            pass
    assert served == MAX_CLIENTS
    for sock in crowd:
        sock.close()
    abused.wait_served()  # the server notices the closes in its own time
    assert_answers(abused.tcp_client())
    err = abused.finish()
    assert err.count("TCP clients connected") == 1  # logged once, not per refused client


def test_running_out_of_file_descriptors_pauses_accepting_only(abused):
    pid = abused.pid
    open_fds = len(os.listdir(f"/proc/{pid}/fd"))
    _, hard = resource.prlimit(pid, resource.RLIMIT_NOFILE)
    resource.prlimit(pid, resource.RLIMIT_NOFILE, (open_fds + 4, hard))
    hogs = [abused.raw_tcp() for _ in range(12)]  # 4 accepted, the rest wait in the backlog
    time.sleep(0.5)
    assert_answers(abused.pty)
    for sock in hogs:
        sock.close()
    t0 = time.monotonic()
    late = abused.tcp_client(timeout=5.0)
    assert_answers(late)  # accepting resumed once descriptors were free again
    print(f"accepting again {time.monotonic() - t0:.2f} s after the descriptors were freed")
    err = abused.finish()
    assert err.count("cannot accept TCP clients") == 1


def test_an_endless_line_costs_linear_time_and_no_memory(abused):
    abuser = abused.raw_tcp()
    chunk = b"MOV 1 " + b"9" * (1 << 20)
    t0 = time.monotonic()
    for _ in range(8):  # 8 MiB without a line feed
        abuser.sendall(chunk)
    abuser.sendall(b"\nERR?\n")
    abuser.settimeout(10.0)
    assert abuser.recv(64) == b"3\n"  # command too long, refused whole
    elapsed = time.monotonic() - t0
    print(f"8 MiB line refused in {elapsed:.2f} s")
    assert elapsed < 10.0
    assert_answers(abused.pty)
    abuser.close()
    abused.finish()


@pytest.mark.parametrize("port", ["99999", "-1"])
def test_a_port_out_of_range_is_a_usage_error(capsys, port):
    with pytest.raises(SystemExit) as info:
        sim_main(["--tcp", port])
    assert info.value.code == 2 and "--tcp must be a port 0..65535" in capsys.readouterr().err


def test_a_port_in_use_is_one_line_and_exit_1(capsys):
    with socket.create_server(("127.0.0.1", 0)) as taken:
        assert sim_main(["--tcp", str(taken.getsockname()[1])]) == 1
    err = capsys.readouterr().err
    assert "cannot listen on 127.0.0.1:" in err and "Traceback" not in err
