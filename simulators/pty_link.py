"""Pseudo-terminal plumbing for wire-level simulators: open a raw pty, serve it, run a simulator process.

`open_raw_pty()` gives a simulator its end of a pty pair; `StreamServer` serves byte-stream sessions
on that pty and on TCP clients, none able to stall another; `SimulatorProcess` starts a simulator
module as a child process and reads the `pty: /dev/pts/N` (and `tcp: HOST:PORT`) lines it prints
first. Run as `python -m simulators.pty_link` it is a raw echo server on a pty (every byte
read is written back), the no-parsing baseline for benchmarks.
"""
from __future__ import annotations

import errno
import os
import select
import selectors
import signal
import socket
import subprocess
import sys
import time
import tty
from pathlib import Path
from typing import Callable, Protocol

_REPO_ROOT = Path(__file__).resolve().parents[2]


def open_raw_pty() -> tuple[int, int, str]:
    """A pty pair in raw mode: (master fd, slave fd, slave device path).

    The caller keeps the slave fd open so the master never sees EIO when a client closes the
    device; clients open the slave path with pyserial like any serial port.
    """
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    return master, slave, os.ttyname(slave)


def write_all(fd: int, data: bytes) -> None:
    """os.write until every byte is out (a pty accepts at most its buffer size per call)."""
    view = memoryview(data)
    while view:
        try:
            n = os.write(fd, view)
        except BlockingIOError:
            select.select([], [fd], [], 0.1)
            continue
        view = view[n:]


READ_CHUNK = 4096  # bytes read from one client per turn: a session never holds more unexecuted input
HIGH_WATER = 1 << 16  # a session stops executing input while this much of its output is unsent
MAX_CLIENTS = 64  # TCP clients served at once; more are accepted and closed at once
ACCEPT_BACKOFF = 0.2  # s without accepting after the process ran out of file descriptors
WARN_EVERY = 10.0  # s: the same problem is logged at most this often
_EXHAUSTED = frozenset({errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM})


class Session(Protocol):
    """One client's protocol state. The server appends input with `receive`; `pump` executes it
    until the input is used up or `outbox` (replies not yet written) reaches HIGH_WATER."""

    outbox: bytearray

    def receive(self, data: bytes) -> None: ...

    def pump(self) -> None: ...

    @property
    def pending(self) -> bool: ...  # received input not executed yet


class _Channel:
    """A session on one file descriptor: the pty master (never closed) or a TCP client."""

    def __init__(self, fileobj: int | socket.socket, session: Session) -> None:
        self.fileobj = fileobj
        self.session = session
        self.events = 0
        if isinstance(fileobj, socket.socket):
            self.read: Callable[[], bytes] = lambda: fileobj.recv(READ_CHUNK)
            self.write: Callable[[bytearray], int] = fileobj.send
        else:
            self.read = lambda: os.read(fileobj, READ_CHUNK)
            self.write = lambda data: os.write(fileobj, data)

    @property
    def is_pty(self) -> bool:
        return not isinstance(self.fileobj, socket.socket)


class StreamServer:
    """Serves sessions on a pty master and TCP clients with non-blocking reads and writes.

    A client that stops reading keeps only its own output buffered (up to HIGH_WATER plus one
    reply) and is not read from meanwhile, like a device behind a full serial line; everyone else
    is served on. Running out of file descriptors pauses accepting briefly instead of ending the
    server; past MAX_CLIENTS new clients are closed at once. Each kind of problem is logged at most
    every WARN_EVERY s, so an abuser cannot flood the log.
    """

    def __init__(self, new_session: Callable[[], Session], master: int, listener: socket.socket | None = None,
                 *, max_clients: int = MAX_CLIENTS, log: Callable[[str], None] | None = None) -> None:
        self._new_session = new_session
        self._listener = listener
        self._max_clients = max_clients
        self._log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self._sel = selectors.DefaultSelector()
        self._clients: set[_Channel] = set()
        self._warned: dict[str, float] = {}
        self._accept_resume: float | None = None
        os.set_blocking(master, False)
        self._update(_Channel(master, new_session()))
        if listener is not None:
            listener.setblocking(False)
            self._sel.register(listener, selectors.EVENT_READ, None)

    @property
    def clients(self) -> int:
        return len(self._clients)

    def serve(self, running: Callable[[], bool], poll: float = 0.2) -> None:
        """Serve until `running()` is False (checked at least every `poll` s)."""
        while running():
            timeout = poll
            if self._accept_resume is not None:
                timeout = max(0.0, min(poll, self._accept_resume - time.monotonic()))
                if timeout == 0.0:
                    self._accept_resume = None
                    self._sel.register(self._listener, selectors.EVENT_READ, None)
            for key, events in self._sel.select(timeout):
                if key.data is None:
                    self._accept()
                else:
                    self._service(key.data, events)

    def close(self) -> None:
        for ch in list(self._clients):
            self._drop(ch)
        self._sel.close()

    # -- clients -------------------------------------------------------------------------------
    def _accept(self) -> None:
        assert self._listener is not None
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in _EXHAUSTED:
                    self._warn("accept", f"cannot accept TCP clients ({exc.strerror}); retrying every "
                                         f"{ACCEPT_BACKOFF} s")
                    self._sel.unregister(self._listener)
                    self._accept_resume = time.monotonic() + ACCEPT_BACKOFF
                return  # ECONNABORTED and the like: that client is gone, the listener is fine
            if len(self._clients) >= self._max_clients:
                self._warn("full", f"{self._max_clients} TCP clients connected; closing new ones until one leaves")
                sock.close()
                continue
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            ch = _Channel(sock, self._new_session())
            self._clients.add(ch)
            self._update(ch)

    def _service(self, ch: _Channel, events: int) -> None:
        if events & selectors.EVENT_READ:
            try:
                data = ch.read()
            except (BlockingIOError, InterruptedError):
                data = None
            except OSError:
                data = b""
            if data == b"" and not ch.is_pty:
                self._drop(ch)
                return
            if data:
                ch.session.receive(data)
        session = ch.session
        while True:  # execute, write; again while the writes made room and input is left
            session.pump()
            if not self._flush(ch):
                return
            if not (session.pending and len(session.outbox) < HIGH_WATER):
                break
        self._update(ch)

    def _flush(self, ch: _Channel) -> bool:
        """Write what the kernel takes now; False if the client is gone (and dropped)."""
        out = ch.session.outbox
        while out:
            try:
                n = ch.write(out)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if ch.is_pty:
                    self._warn("pty", f"pty write failed ({exc.strerror}); output discarded")
                    out.clear()
                    break
                self._drop(ch)
                return False
            del out[:n]
        return True

    def _update(self, ch: _Channel) -> None:
        """Listen for input only while the session can take it, for writability only while output waits."""
        s = ch.session
        want = (selectors.EVENT_READ if not s.pending and len(s.outbox) < HIGH_WATER else 0) | \
               (selectors.EVENT_WRITE if s.outbox else 0)
        if want == ch.events:
            return
        if ch.events == 0:
            self._sel.register(ch.fileobj, want, ch)
        elif want == 0:
            self._sel.unregister(ch.fileobj)
        else:
            self._sel.modify(ch.fileobj, want, ch)
        ch.events = want

    def _drop(self, ch: _Channel) -> None:
        if ch.events:
            self._sel.unregister(ch.fileobj)
            ch.events = 0
        if not ch.is_pty:
            self._clients.discard(ch)
            ch.fileobj.close()

    def _warn(self, key: str, msg: str) -> None:
        now, last = time.monotonic(), self._warned.get(key)
        if last is None or now - last >= WARN_EVERY:
            self._warned[key] = now
            self._log(msg)


class StopSignals:
    """SIGTERM/SIGINT end a simulator's serve loop cleanly: it runs while `running` is True.
    Install it before announcing the device, since whoever reads that line may signal at once."""

    def __init__(self) -> None:
        self.running = True
        signal.signal(signal.SIGTERM, self._stop)
        signal.signal(signal.SIGINT, self._stop)

    def _stop(self, signum: int, frame: object) -> None:
        self.running = False


class SimulatorProcess:
    """A simulator module (`python -m MODULE ARGS`) running as a child process.

    Attributes after start: `pty` (slave device path), `tcp` ("HOST:PORT" or None). Use as a
    context manager; `kill()` simulates a controller that dies (SIGKILL, no goodbye).
    """

    def __init__(self, module: str, args: list[str] | None = None, *, startup_timeout: float = 10.0):
        self.module = module
        self.args = list(args or [])
        self.startup_timeout = startup_timeout
        self.proc: subprocess.Popen[bytes] | None = None
        self.pty: str | None = None
        self.tcp: str | None = None

    def start(self) -> "SimulatorProcess":
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(_REPO_ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        self.proc = subprocess.Popen([sys.executable, "-m", self.module, *self.args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=env, cwd=_REPO_ROOT)
        self.pty = self._read_field("pty")
        if "--tcp" in self.args:
            self.tcp = self._read_field("tcp")
        return self

    def _read_field(self, key: str) -> str:
        assert self.proc is not None and self.proc.stdout is not None
        deadline = time.monotonic() + self.startup_timeout
        line = b""
        while not line.endswith(b"\n"):
            remaining = deadline - time.monotonic()
            ready, _, _ = select.select([self.proc.stdout], [], [], max(0.0, remaining))
            if not ready:
                self.stop()
                raise RuntimeError(f"{self.module}: no '{key}:' line within {self.startup_timeout} s")
            chunk = os.read(self.proc.stdout.fileno(), 1)
            if not chunk:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                self.stop()
                raise RuntimeError(f"{self.module} exited before printing '{key}:': {err.strip()}")
            line += chunk
        text = line.decode().strip()
        if not text.startswith(f"{key}: "):
            self.stop()
            raise RuntimeError(f"{self.module}: expected '{key}: ...', got {text!r}")
        return text[len(key) + 2:]

    def kill(self) -> None:
        """SIGKILL: the controller vanishes mid-conversation."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM and wait; returns the exit code (SIGKILL if it does not exit in time)."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()
        return self.proc.returncode

    def __enter__(self) -> "SimulatorProcess":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def echo_main() -> int:
    """Echo every byte back on a fresh pty until SIGTERM/SIGINT (benchmark baseline)."""
    master, slave, path = open_raw_pty()
    stop = StopSignals()
    print(f"pty: {path}", flush=True)
    while stop.running:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            write_all(master, os.read(master, 65536))
    os.close(master)
    os.close(slave)
    return 0


if __name__ == "__main__":
    sys.exit(echo_main())
