"""Every controller cycle's timestamp and digital output bits, in order, over an RTDE connection of its own.

The trigger's edge times need the first packet that shows an output high and the one before it.
ur_rtde's receive interface keeps only the newest packet, and a driver thread on a busy host
skips some (runs of tens of ms), which would leave an edge somewhere in the gap. Here one output
recipe (timestamp, actual_digital_output_bits) at the controller rate is read from the TCP stream
in order, so a host that falls behind reads the cycles late but never loses one. The protocol is
Universal Robots' RTDE (port 30004, protocol version 2): V, O, S requests, then U packets.
"""
from __future__ import annotations

import socket
import struct
import threading
from typing import Callable

from drivers.interfaces import StageError

RTDE_PORT = 30004
HEADER = struct.Struct(">HB")
VERSION, SETUP_OUTPUTS, START, PAUSE, DATA, TEXT = 86, 79, 83, 80, 85, 77
VARIABLES = ("timestamp", "actual_digital_output_bits")
TYPES = b"DOUBLE,UINT64"
PAYLOAD = struct.Struct(">BdQ")  # recipe id, timestamp, bits


class OutputStream:
    """Calls on_packet(controller timestamp, output bits, host clock at arrival) for every packet,
    from a thread of its own, until close()."""

    def __init__(self, host: str, frequency: float, on_packet: Callable[[float, int, float], None], *,
                 now: Callable[[], float], timeout: float = 2.0) -> None:
        self.name = f"ur:{host} output stream"
        self._on_packet = on_packet
        self._now = now
        self.packets = 0
        self.failure: str | None = None  # why the stream ended early, if it did
        try:
            self._sock = socket.create_connection((host, RTDE_PORT), timeout=timeout)
        except OSError as exc:
            raise StageError(f"{self.name}: {exc}") from None
        try:
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._request(VERSION, struct.pack(">H", 2), b"\x01", "protocol version 2")
            reply = self._exchange(SETUP_OUTPUTS, struct.pack(">d", frequency) + ",".join(VARIABLES).encode())
            if reply[1:] != TYPES or reply[0] == 0:
                raise StageError(f"{self.name}: controller refused the output recipe ({reply[1:]!r})")
            self._recipe = reply[0]
            self._request(START, b"", b"\x01", "start")
        except (OSError, StageError) as exc:
            self._sock.close()
            raise exc if isinstance(exc, StageError) else StageError(f"{self.name}: {exc}") from None
        self._sock.settimeout(None)
        self._thread = threading.Thread(target=self._read_loop, name=self.name, daemon=True)
        self._thread.start()

    def _exchange(self, kind: int, payload: bytes) -> bytes:
        self._sock.sendall(HEADER.pack(len(payload) + 3, kind) + payload)
        while True:
            got, body = self._packet()
            if got == kind:
                return body
            if got != TEXT:
                raise StageError(f"{self.name}: expected a reply of type {kind}, got {got}")

    def _request(self, kind: int, payload: bytes, accepted: bytes, what: str) -> None:
        if self._exchange(kind, payload)[:1] != accepted:
            raise StageError(f"{self.name}: controller refused {what}")

    def _packet(self) -> tuple[int, bytes]:
        size, kind = HEADER.unpack(self._exact(HEADER.size))
        return kind, self._exact(size - HEADER.size)

    def _exact(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self._sock.recv(n - len(data))
            if not chunk:
                raise ConnectionError("controller closed the connection")
            data += chunk
        return data

    def _read_loop(self) -> None:
        try:
            while True:
                kind, body = self._packet()
                host_t = self._now()
                if kind == DATA and len(body) == PAYLOAD.size and body[0] == self._recipe:
                    _, stamp, bits = PAYLOAD.unpack(body)
                    self.packets += 1
                    self._on_packet(stamp, bits, host_t)
        except (OSError, ValueError, struct.error) as exc:
            if self.failure is None:
                self.failure = str(exc) or type(exc).__name__

    def close(self) -> None:
        """End the stream (idempotent); the reader thread ends with it."""
        if self.failure is None:
            self.failure = "closed"
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
