"""A short handshake with plain sockets before ur_rtde's constructors.

ur_rtde's constructors hold the GIL and can hang on a silent peer, so URStage first checks with
socket timeouts that a controller answers RTDE (port 30004) and, before PolyScope X, the dashboard
server (29999), and reads the controller's identity for the log on the way.
"""
from __future__ import annotations

import socket
import struct

from drivers.interfaces import StageError

RTDE_PORT = 30004
DASHBOARD_PORT = 29999
PREFLIGHT_TIMEOUT = 2.0  # s per socket operation


def preflight(host: str, name: str) -> dict:
    """The controller's identity (version; serial, model and PolyScope version from the dashboard),
    or a StageError naming `name` that says which step failed."""
    def connect(port: int) -> socket.socket:
        try:
            return socket.create_connection((host, port), timeout=PREFLIGHT_TIMEOUT)
        except socket.timeout:
            raise StageError(f"{name}: no answer from {host}:{port} within {PREFLIGHT_TIMEOUT:g} s "
                             f"(wrong address, or the controller is off?)") from None
        except OSError as exc:
            raise StageError(f"{name}: cannot connect to {host}:{port}: {exc.strerror or exc}") from None

    try:
        with connect(RTDE_PORT) as sock:
            if not _request(sock, ord("V"), struct.pack(">H", 2))[:1] == b"\x01":
                raise StageError(f"{name}: controller refused RTDE protocol version 2")
            version = struct.unpack(">IIII", _request(sock, ord("v"), b"")[:16])
    except (OSError, ConnectionError, struct.error) as exc:
        if isinstance(exc, socket.timeout):
            raise StageError(f"{name}: {host}:{RTDE_PORT} accepted but did not answer the RTDE "
                             f"handshake within {PREFLIGHT_TIMEOUT:g} s") from None
        raise StageError(f"{name}: RTDE handshake with {host}:{RTDE_PORT} failed: {exc}") from None
    identity = {"controller_version": ".".join(str(v) for v in version)}
    if version[0] >= 10:  # PolyScope X: no dashboard server
        return identity
    try:
        with connect(DASHBOARD_PORT) as sock:
            reader = sock.makefile("rb")
            reader.readline()  # welcome
            for key, command in (("polyscope", "PolyscopeVersion"), ("serial_number", "get serial number"),
                                 ("robot_model", "get robot model")):
                sock.sendall(command.encode() + b"\n")
                identity[key] = reader.readline().decode("utf-8", "replace").strip()
    except (OSError, ConnectionError) as exc:
        raise StageError(f"{name}: dashboard server {host}:{DASHBOARD_PORT} did not answer: {exc}") from None
    return identity


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionError("connection closed")
        data += chunk
    return data


def _request(sock: socket.socket, kind: int, payload: bytes) -> bytes:
    """One RTDE request; packets of other kinds before the answer are skipped."""
    sock.sendall(struct.pack(">HB", len(payload) + 3, kind) + payload)
    while True:
        size, got = struct.unpack(">HB", _recv_exact(sock, 3))
        body = _recv_exact(sock, size - 3)
        if got == kind:
            return body
