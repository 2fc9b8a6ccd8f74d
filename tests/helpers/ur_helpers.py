"""Helpers the UR tests import by name (a module of their own: `conftest` is a name every test
folder has, so importing from it depends on which folder pytest loaded first)."""
from __future__ import annotations

import socket
import struct
import subprocess
import sys
import time

from tests.helpers import ROOT, child_env


def wait_for(predicate, timeout: float, interval: float = 0.01):
    """Poll until predicate() is truthy; returns its value or None after timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    return None


def run_python(code: str, timeout: float) -> subprocess.CompletedProcess:
    """Run code in a fresh interpreter (for ur_rtde calls that could hang), killed after timeout."""
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=child_env())


def packet(kind: str, payload: bytes = b"") -> bytes:
    """One RTDE packet: size, type, payload."""
    return struct.pack(">HB", len(payload) + 3, ord(kind)) + payload


class RawRTDE:
    """A minimal RTDE client on a plain socket (exact bytes, no ur_rtde), to look at the
    controller's exact replies and to misbehave on purpose."""

    def __init__(self, host: str, timeout: float = 2.0) -> None:
        self.sock = socket.create_connection((host, 30004), timeout=timeout)

    def request(self, kind: str, payload: bytes = b"") -> bytes:
        self.sock.sendall(packet(kind, payload))
        return self.receive(kind)

    def receive(self, kind: str | None = None) -> bytes:
        size, got = struct.unpack(">HB", self._exact(3))
        body = self._exact(size - 3)
        assert kind is None or chr(got) == kind
        return body

    def setup_outputs(self, names: list[str], frequency: float = 500.0) -> int:
        return self.request("O", struct.pack(">d", frequency) + ",".join(names).encode())[0]

    def _exact(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            assert chunk, "controller closed the connection"
            data += chunk
        return data

    def close(self) -> None:
        self.sock.close()
