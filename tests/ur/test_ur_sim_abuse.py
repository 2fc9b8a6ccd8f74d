"""Hostile clients against the simulated UR controller: each costs only itself.

While an abuser misbehaves, a watcher streams `timestamp` at 500 Hz over RTDE (the controller
clock must keep real time without long gaps) and a dashboard client gets answers; the simulator's
peak memory (VmHWM) stays bounded and its log holds no traceback. Bounds are generous: the
machine is shared.
"""
from __future__ import annotations

import os
import re
import resource
import socket
import struct
import threading
import time

import pytest

from simulators.ur_sim.controller import MAX_CONNECTIONS
from simulators.ur_sim.dashboard import MAX_LINE
from simulators.ur_sim.process import URSimulatorProcess
from simulators.ur_sim.rtde import MAX_OUTPUT_FIELDS, MAX_OUTPUT_RECIPES, OUTPUT_TYPES
from tests.helpers.ur_helpers import RawRTDE, packet

PROMPT = 1.0  # s, generous bound for one dashboard answer while an abuser misbehaves
# what abuse may add to the simulator's resident memory over its own at start (which numba's compiled
# kinematics set: about 155 MB with their cache warm, more while a fresh clone compiles them)
MEMORY_GROWTH_MB = 60
CLOCK_RATE = 0.9  # controller seconds per wall second, at least
ROUTINE_LINE = re.compile(r"^ur_sim \S+: (scheduling|lag behind real time): ")
MAX_GAP = 0.35  # s between two U packets to the watcher, at most (the unfixed simulator gave 445 ms)


def status_mb(pid: int, field: str) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise KeyError(field)


def closed_by_peer(sock: socket.socket, timeout: float = 3.0) -> bool:
    """True if the simulator closes the connection (reading and discarding whatever comes first)."""
    sock.settimeout(timeout)
    try:
        while sock.recv(65536):
            pass
        return True
    except TimeoutError:
        return False
    except OSError:  # reset, or closed here meanwhile
        return True


class Watcher(threading.Thread):
    """Streams `timestamp` at 500 Hz: the controller clock rate and the longest gap between packets."""

    def __init__(self, host: str) -> None:
        super().__init__(daemon=True)
        self.rtde = RawRTDE(host, timeout=5.0)
        self.rtde.request("V", struct.pack(">H", 2))
        assert self.rtde.setup_outputs(["timestamp"]) == 1
        self.rtde.request("S")
        self.samples: list[tuple[float, float]] = []  # (wall, controller timestamp)
        self.running = True
        self.start()

    def run(self) -> None:
        while self.running:
            try:
                body = self.rtde.receive()
            except (OSError, AssertionError):
                return
            if len(body) == 9:
                self.samples.append((time.monotonic(), struct.unpack(">d", body[1:])[0]))

    def measure(self, seconds: float) -> tuple[float, float]:
        """(controller clock rate, longest gap in s) over the next `seconds`."""
        first = len(self.samples)
        time.sleep(seconds)
        window = self.samples[first:]
        assert len(window) > 10, "the watcher got no stream"
        rate = (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0])
        gap = max(b[0] - a[0] for a, b in zip(window, window[1:]))
        return rate, gap

    def stop(self) -> None:
        self.running = False
        self.rtde.close()


class Dashboard:
    def __init__(self, host: str, timeout: float = 5.0) -> None:
        self.sock = socket.create_connection((host, 29999), timeout=timeout)
        self.file = self.sock.makefile("rb")
        assert self.file.readline().startswith(b"Connected: Universal Robots Dashboard Server")

    def ask(self, command: str) -> str:
        self.sock.sendall(command.encode() + b"\n")
        return self.file.readline().decode().strip()

    def close(self) -> None:
        self.file.close()
        self.sock.close()


def assert_dashboard_answers(host: str) -> float:
    """A fresh dashboard client gets answered promptly; returns the time it took in s."""
    t0 = time.monotonic()
    d = Dashboard(host)
    try:
        assert d.ask("robotmode") == "Robotmode: RUNNING"
        assert d.ask("PolyscopeVersion").startswith("URSoftware 5.11")
    finally:
        d.close()
    took = time.monotonic() - t0
    assert took < PROMPT, f"dashboard took {took:.2f} s"
    return took


class Abused:
    """A simulator, a watcher on it, and the checks at the end: memory, exit, no traceback."""

    def __init__(self, tmp_path) -> None:
        self.log_path = tmp_path / "ur_sim.stderr"
        self._log = open(self.log_path, "w")
        self.sim = URSimulatorProcess(stderr=self._log)
        self.host = self.sim.host
        self.pid = self.sim.proc.pid
        self.rss_before = status_mb(self.pid, "VmRSS")
        self.watcher = Watcher(self.host)

    def keeps_time(self, seconds: float = 2.0) -> tuple[float, float]:
        rate, gap = self.watcher.measure(seconds)
        print(f"controller clock {rate:.3f}x real time, longest gap {gap * 1e3:.1f} ms")
        assert rate > CLOCK_RATE and gap < MAX_GAP, f"clock {rate:.3f}x, gap {gap * 1e3:.0f} ms"
        return rate, gap

    def finish(self) -> str:
        self.watcher.stop()
        peak = status_mb(self.pid, "VmHWM")
        code = self.sim.stop()
        self._log.close()
        err = self.log_path.read_text()
        print(f"RSS before {self.rss_before:.1f} MB, peak {peak:.1f} MB; stderr: {err.strip()[:600]!r}")
        assert code == 0
        assert "Traceback" not in err
        assert peak - self.rss_before < MEMORY_GROWTH_MB
        # what the abuse made it say: without the lines every run logs (its scheduling, its lag)
        return "\n".join(line for line in err.splitlines() if not ROUTINE_LINE.search(line))


@pytest.fixture
def abused(tmp_path):
    a = Abused(tmp_path)
    yield a
    a.sim.stop()


def test_output_recipes_are_capped_and_the_clock_keeps_real_time(abused):
    names = list(OUTPUT_TYPES)
    abuser = RawRTDE(abused.host, timeout=5.0)
    abuser.request("V", struct.pack(">H", 2))
    per_recipe = MAX_OUTPUT_FIELDS // MAX_OUTPUT_RECIPES
    ids = [abuser.setup_outputs([names[(i * per_recipe + j) % len(names)] for j in range(per_recipe)])
           for i in range(255)]
    assert ids[:MAX_OUTPUT_RECIPES] == list(range(1, MAX_OUTPUT_RECIPES + 1))
    assert set(ids[MAX_OUTPUT_RECIPES:]) == {0}  # refused, like a variable the controller lacks
    abuser.request("S")
    drained = threading.Thread(target=lambda: closed_by_peer(abuser.sock, 10.0), daemon=True)
    drained.start()  # the abuser reads its (large) stream, so it is not dropped as a slow reader
    abused.keeps_time()
    assert_dashboard_answers(abused.host)
    abuser.close()
    err = abused.finish()
    assert err.count("output recipes") == 1


def test_a_client_that_never_reads_its_replies_stalls_nobody(abused):
    abuser = socket.create_connection((abused.host, 30004))
    abuser.setblocking(False)
    sent, deadline = 0, time.monotonic() + 1.0
    request = packet("v") * 1000
    while time.monotonic() < deadline:
        try:
            sent += abuser.send(request)
        except BlockingIOError:
            time.sleep(0.01)
    print(f"abuser sent {sent} bytes of requests without reading a reply")
    abused.keeps_time()
    assert_dashboard_answers(abused.host)
    abuser.close()
    abused.finish()


MALFORMED = {
    "size 0": b"\x00\x00V", "size 1": b"\x00\x01V", "size 2": b"\x00\x02O",
    "version without payload": packet("V"), "version, 1 byte": packet("V", b"\x00"),
    "outputs without frequency": packet("O"), "outputs, 4 bytes": packet("O", b"\x00" * 4),
}


@pytest.mark.parametrize("what", list(MALFORMED))
def test_a_short_packet_closes_its_connection_with_one_log_line(abused, what):
    sock = socket.create_connection((abused.host, 30004), timeout=5.0)
    sock.sendall(MALFORMED[what])
    assert closed_by_peer(sock)
    sock.close()
    abused.keeps_time(1.0)
    err = abused.finish()
    assert len(err.strip().splitlines()) == 1 and "connection closed" in err


def test_odd_packets_that_keep_framing_are_ignored(abused):
    rtde = RawRTDE(abused.host, timeout=5.0)
    rtde.sock.sendall(packet("U", b"\x07" + b"\x00" * 3) * 100 + packet("Z", b"junk") * 100 + packet("U"))
    assert rtde.request("V", struct.pack(">H", 2)) == b"\x01"  # still served, in order
    abused.keeps_time(1.0)
    rtde.close()
    err = abused.finish()
    assert err.count("unknown recipe") == 1 and err.count("unknown packet type") == 1


def test_an_endless_dashboard_line_costs_linear_time(abused):
    abuser = socket.create_connection((abused.host, 29999), timeout=5.0)
    t0 = time.monotonic()
    try:
        for _ in range(8):  # 8 MiB without a line feed
            abuser.sendall(b"x" * (1 << 20))
    except (BrokenPipeError, ConnectionResetError):
        pass  # closed past MAX_LINE
    assert closed_by_peer(abuser)
    print(f"8 MiB line: closed after {time.monotonic() - t0:.2f} s")
    assert time.monotonic() - t0 < 5.0
    abuser.close()
    d = Dashboard(abused.host)
    t0 = time.monotonic()
    long = "addToLog " + "y" * (MAX_LINE - 20)
    d.sock.sendall(("robotmode\n" * 5000 + long + "\n").encode())
    replies = [d.file.readline() for _ in range(5001)]
    print(f"5000 pipelined commands and one {MAX_LINE - 11}-byte line: {time.monotonic() - t0:.2f} s")
    assert replies[-2].strip() == b"Robotmode: RUNNING" and replies[-1].strip() == b"Added log message"
    assert time.monotonic() - t0 < 10.0
    d.close()
    abused.keeps_time(1.0)
    abused.finish()


def test_an_endless_script_is_bounded(abused):
    for payload in (b"x" * (8 << 20), b"def prog():\n" + b"  sleep(1)\n" * (1 << 20)):
        abuser = socket.create_connection((abused.host, 30003), timeout=5.0)
        t0 = time.monotonic()
        try:
            abuser.sendall(payload)
        except (BrokenPipeError, ConnectionResetError):
            pass
        assert closed_by_peer(abuser)
        print(f"{len(payload) >> 20} MiB script: closed after {time.monotonic() - t0:.2f} s")
        abuser.close()
    abused.keeps_time(1.0)
    assert_dashboard_answers(abused.host)
    err = abused.finish()
    assert err.count("connection closed") == 2


def test_the_dashboard_accepts_again_after_running_out_of_file_descriptors(abused):
    pid = abused.pid
    open_fds = len(os.listdir(f"/proc/{pid}/fd"))
    _, hard = resource.prlimit(pid, resource.RLIMIT_NOFILE)
    resource.prlimit(pid, resource.RLIMIT_NOFILE, (open_fds + 3, hard))
    hogs = [socket.create_connection((abused.host, 29999), timeout=5.0) for _ in range(10)]
    time.sleep(0.5)  # 3 accepted, the rest wait in the backlog: EMFILE
    abused.keeps_time(1.0)
    for sock in hogs:
        sock.close()
    t0 = time.monotonic()
    took = assert_dashboard_answers(abused.host) if _retry_connect(abused.host) else None
    print(f"dashboard answered {time.monotonic() - t0:.2f} s after the descriptors were freed ({took})")
    err = abused.finish()
    assert "cannot accept clients (Too many open files)" in err
    assert err.count("cannot accept") == 1


def _retry_connect(host: str, timeout: float = 5.0) -> bool:
    """Wait until the dashboard accepts and welcomes a client again."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            Dashboard(host, timeout=1.0).close()
            return True
        except (OSError, AssertionError):
            time.sleep(0.1)
    raise AssertionError("the dashboard never accepted again")


def test_connections_past_the_cap_are_closed_at_once(abused):
    started = time.monotonic()
    crowd = [socket.create_connection((abused.host, 29999), timeout=5.0) for _ in range(200)]
    welcomed = 0
    for sock in crowd:
        sock.settimeout(5.0)
        try:
            welcomed += sock.recv(64).startswith(b"Connected")
        except (ConnectionResetError, TimeoutError):
            pass
    assert welcomed == MAX_CONNECTIONS - 1, f"{welcomed} welcomed"  # the watcher holds one
    abused.keeps_time(1.0)
    for sock in crowd:
        sock.close()
    _retry_connect(abused.host)  # the server notices the closes in its own time
    assert_dashboard_answers(abused.host)
    err = abused.finish()
    periods = 1 + int((time.monotonic() - started) // 10)  # the refusal is logged at most once per 10 s
    assert 1 <= err.count("clients connected") <= periods, err
