"""GCS client layer: framing, typed controller errors, reply parsing. No motion logic here.

Framing (PI GCS 2): a command is one LF-terminated line; a reply is complete at the first LF
*not* preceded by a space (every line of a multi-line reply but the last ends in space+LF).
Single-byte commands (#5, #7, #24) are one raw byte without LF. Set commands never answer: the
controller latches an error code that ERR? returns and clears. Text is cp1252.

The port is read with our own deadline per reply (pyserial's readline applies its timeout per
byte and silently returns partial lines), so a controller that stops mid-reply, never answers or
answers junk ends in a StageError that names the port and the command.
"""
from __future__ import annotations

import os
import select
import socket
import stat
import threading
import time
from typing import Iterable

import numpy as np
import serial

from drivers.interfaces import LimitError, StageError

ERROR_MEANINGS = {
    0: "no error",
    1: "parameter syntax error",
    2: "unknown command",
    3: "command length out of limits or command buffer overrun",
    5: "unallowable move attempted on unreferenced axis, or move attempted with servo off",
    7: "position out of limits",
    8: "velocity out of limits",
    10: "controller was stopped by command",
    15: "invalid axis identifier",
    17: "parameter out of range",
    54: "unknown parameter",
    73: "motion commands are not allowed when wave generator is active",
    75: "generator started (WGO) without having selected a wave table (WSL)",
    77: "data record table does not hold enough recorded data",
}
STOPPED_BY_COMMAND = 10


class GCSError(StageError):
    """The controller refused a command: PI error `code` (`meaning`) after `command`."""

    def __init__(self, code: int, meaning: str, command: str, where: str = "PI controller"):
        self.code, self.meaning, self.command, self.where = code, meaning, command, where
        super().__init__(f"{where}: PI error {code} ({meaning}) after {command!r}")


class GCSLimitError(GCSError, LimitError):
    """The controller refused a position or velocity as out of its limits (PI errors 7, 8)."""


class GCSTimeout(StageError):
    """No complete reply within the timeout (controller silent, busy or disconnected)."""


class GCSProtocolError(StageError):
    """The controller answered, but not in GCS: junk bytes or a reply of the wrong shape."""


def gcs_error(code: int, command: str, where: str) -> GCSError:
    meaning = ERROR_MEANINGS.get(code, "unknown PI error code")
    return (GCSLimitError if code in (7, 8) else GCSError)(code, meaning, command, where)


def reply_end(buf: bytes | bytearray) -> int:
    """Index just past the reply terminator (LF not preceded by a space), or -1 if incomplete."""
    start = 0
    while True:
        i = buf.find(b"\n", start)
        if i < 0:
            return -1
        if i == 0 or buf[i - 1] != 0x20:
            return i + 1
        start = i + 1


def split_reply(raw: bytes, command: str, where: str) -> list[str]:
    """Decode one complete reply into its lines; junk (undecodable or control bytes) raises."""
    try:
        text = raw.decode("cp1252")
    except UnicodeDecodeError:
        raise GCSProtocolError(f"{where}: garbage in reply to {command!r}: {raw[:48]!r}") from None
    if any((ch < " " and ch not in "\n\r\t") or ch == "\x7f" for ch in text):
        raise GCSProtocolError(f"{where}: garbage in reply to {command!r}: {raw[:48]!r}")
    return [line.strip() for line in text[:-1].split(" \n")]


def parse_axis_values(lines: list[str], command: str, where: str) -> dict[str, str]:
    """`1=6.000000` lines -> {"1": "6.000000"}."""
    out = {}
    for line in lines:
        key, sep, value = line.partition("=")
        if not sep or not key.strip():
            raise GCSProtocolError(f"{where}: unexpected reply to {command!r}: {line!r}")
        out[key.strip()] = value.strip()
    return out


def parse_gcs_array(lines: list[str], command: str, where: str) -> tuple[dict[str, str], np.ndarray]:
    """GCS array reply (DRR?): `# KEY = VALUE` header lines, `# END_HEADER`, rows of floats.

    Returns (header, data of shape (NDATA, DIM)); checks NDATA and DIM against the rows.
    """
    header: dict[str, str] = {}
    try:
        end = lines.index("# END_HEADER")
    except ValueError:
        raise GCSProtocolError(f"{where}: no '# END_HEADER' in reply to {command!r}") from None
    for line in lines[:end]:
        key, sep, value = line.lstrip("#").partition("=")
        if not line.startswith("#") or not sep:
            raise GCSProtocolError(f"{where}: bad header line in reply to {command!r}: {line!r}")
        header[key.strip()] = value.strip()
    try:
        dim, ndata = int(header["DIM"]), int(header["NDATA"])
        rows = [[float(v) for v in line.split()] for line in lines[end + 1:] if line]
    except (KeyError, ValueError) as exc:
        raise GCSProtocolError(f"{where}: malformed array in reply to {command!r}: {exc}") from None
    data = np.array(rows, dtype=float).reshape(-1, dim) if rows else np.zeros((0, dim))
    if data.shape[0] != ndata or any(len(r) != dim for r in rows):
        raise GCSProtocolError(f"{where}: reply to {command!r} has {len(rows)} rows for NDATA={ndata}, DIM={dim}")
    return header, data


def _send_immediately(fd: int) -> None:
    """On a TCP link, switch Nagle off: a query written right after a set command would otherwise
    wait for the peer's delayed ACK (tens of ms per exchange). Only a socket is touched:
    socket.fromfd dups the descriptor, and on a serial device the dup leaked (the port's exclusive
    lock then held until exit, so the next connect in the same process was refused)."""
    try:
        if not stat.S_ISSOCK(os.fstat(fd).st_mode):
            return
        with socket.fromfd(fd, socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except OSError:
        pass  # not a socket: a serial device or pty has no Nagle to switch off


class GCSClient:
    """One GCS conversation over an open pyserial port (serial device or socket://).

    `lock` (re-entrant) serialises whole exchanges; hold it across a set command and its ERR?.
    The port must have been opened with timeout=0: this class waits with select() itself.
    """

    def __init__(self, port: serial.SerialBase, where: str, timeout: float):
        self.port = port
        self.where = where
        self.timeout = timeout
        self.lock = threading.RLock()
        self._fd = port.fileno()
        _send_immediately(self._fd)
        self._rx = bytearray()
        self._desynced = False
        self._stop_expected = False

    # -- bytes ---------------------------------------------------------------------------------
    def _write(self, data: bytes, command: str) -> None:
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise StageError(f"{self.where}: connection lost while sending {command!r}: {exc}") from exc

    def _read_reply(self, command: str) -> list[str]:
        deadline = time.monotonic() + self.timeout
        while True:
            end = reply_end(self._rx)
            if end >= 0:
                raw = bytes(self._rx[:end])
                del self._rx[:end]
                if self._rx:  # bytes past the terminator were never asked for
                    self._desynced = True
                try:
                    return split_reply(raw, command, self.where)
                except GCSProtocolError:
                    self._desynced = True
                    raise
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._desynced = True
                got = f" (received {bytes(self._rx[:48])!r})" if self._rx else ""
                raise GCSTimeout(f"{self.where}: no complete reply to {command!r} within {self.timeout:g} s{got}")
            try:
                ready, _, _ = select.select([self._fd], [], [], remaining)
                if ready:
                    self._rx += self.port.read(65536)
            except (serial.SerialException, OSError, ValueError) as exc:
                raise StageError(f"{self.where}: connection lost waiting for the reply to {command!r}: {exc}") from exc

    def _resync(self) -> None:
        """Drop stale bytes (late replies after a timeout) so the next reply is the right one."""
        if self._desynced:
            try:
                self.port.reset_input_buffer()
                self.port.read(65536)
            except (serial.SerialException, OSError) as exc:
                raise StageError(f"{self.where}: connection lost: {exc}") from exc
            self._rx.clear()
            self._desynced = False

    # -- GCS -----------------------------------------------------------------------------------
    def send(self, command: str) -> None:
        """A set command (no reply). Use set() unless a later ERR? covers it."""
        with self.lock:
            self._write(command.encode("cp1252") + b"\n", command)

    def query(self, command: str) -> list[str]:
        """A query; returns the reply lines (without the space+LF continuations)."""
        with self.lock:
            self._resync()
            self._write(command.encode("cp1252") + b"\n", command)
            return self._read_reply(command)

    def query_byte(self, code: int, name: str) -> str:
        """A single-byte query (#5, #7): one raw byte out, one line back."""
        with self.lock:
            self._resync()
            self._write(bytes([code]), name)
            lines = self._read_reply(name)
        if len(lines) != 1:
            raise GCSProtocolError(f"{self.where}: unexpected reply to {name}: {lines!r}")
        return lines[0]

    def stop_all(self) -> None:
        """#24 (stop all axes), written without the lock: the controller acts on it at once, even
        between the bytes of another command, so this is safe from any thread or signal handler."""
        self._stop_expected = True
        self._write(b"\x18", "#24")

    def error_code(self) -> int:
        lines = self.query("ERR?")
        try:
            (code,) = (int(x) for x in lines)
        except ValueError:
            raise GCSProtocolError(f"{self.where}: unexpected reply to 'ERR?': {lines!r}") from None
        return code

    def check_error(self, command: str) -> None:
        """ERR? after `command`; raise its error. Error 10 right after our own stop() is expected."""
        with self.lock:
            stop_expected, self._stop_expected = self._stop_expected, False
            code = self.error_code()
        if code and not (code == STOPPED_BY_COMMAND and stop_expected):
            raise gcs_error(code, command, self.where)

    def set(self, command: str) -> None:
        """A set command checked with ERR?."""
        with self.lock:
            self.send(command)
            self.check_error(command)

    def query_axes(self, command: str, axes: Iterable[str] | None = None) -> dict[str, str]:
        axes = list(axes) if axes is not None else None
        full = f"{command} {' '.join(axes)}" if axes else command
        values = parse_axis_values(self.query(full), full, self.where)
        if axes is not None and set(values) != set(axes):
            raise GCSProtocolError(f"{self.where}: reply to {full!r} names axes {sorted(values)}, expected {axes}")
        return values

    def query_floats(self, command: str, axes: Iterable[str]) -> dict[str, float]:
        values = self.query_axes(command, axes)
        try:
            return {k: float(v) for k, v in values.items()}
        except ValueError:
            raise GCSProtocolError(f"{self.where}: non-numeric reply to {command!r}: {values}") from None
