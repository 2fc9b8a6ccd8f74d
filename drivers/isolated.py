"""A Stage driven from a child process, so a crash in a native driver library cannot take the rig down.

ur_rtde reconnects on its own when the link drops, from its receive thread as well as from the
sending call, and its reconnect can crash the process (seen: SIGSEGV when the controller was
killed mid-run; the C++ reconnect throws from inside a catch block and races the other thread).
In a child process such a crash is only the child's death: the rig sees it as a StageError naming
the signal, stops, closes its log and exits 1, as for any lost link. The arm is then stopped by
the controller itself (the driver sets its RTDE watchdog), since the child's sockets are closed.

The child owns the real driver object and answers one call at a time over a pipe. stop() does not
use the call pipe: it writes one byte to a pipe of its own, which a thread in the child turns
into the driver's stop(), so it stays immediate and safe from a signal handler even while another
call is waiting (a multiprocessing.Event is not: its set() waits for the waiter, forever if the
child died waiting).

Stage-triggered frames. arm_trigger() arms the driver's trigger in the child, whose schedule
(drivers.trigger) is observed edge by edge; a thread there sends each edge as it comes over a
third pipe, and a thread here adds it to the schedule the camera holds, so an edge reaches the
camera without waiting for the next call. The pipe's end (the child gone) ends the schedule.

Priority. The child asks for real-time scheduling (drivers.realtime.raise_priority: SCHED_FIFO,
else a better nice value, else nothing) before the driver's threads start, so they inherit it,
and describe() says what it got (`process_priority`); after connect, gc.freeze() moves the
set-up's objects out of the collector's reach, so a collection in the driver's cycle walks only
what the run allocates.

Signals. The child shares the rig's process group, so a Ctrl-C, a closed terminal (SIGHUP) or
the quit key (SIGQUIT) reach it too: it ignores them, as they belong to the rig, which stops the stage
and closes it through the pipe. SIGTERM (multiprocessing's terminate(), a kill of the group)
stops and closes the driver before the child ends. If the rig goes away without a word (even
SIGKILL), the pipe ends and the child stops and closes the driver itself; only if the child dies
too does the controller's own watchdog have to stop the arm.
"""
from __future__ import annotations

import gc
import importlib
import multiprocessing
import signal
import threading
from typing import Any, Sequence

from drivers.interfaces import Clock, LimitError, StageError, StageLimits, StageSample, Trajectory
from drivers.realtime import raise_priority
from drivers.trigger import TriggerSchedule

CALL_TIMEOUT = 10.0  # s, for calls that only talk to the driver (poll, actual, limits, ...)
CONNECT_TIMEOUT = 60.0  # s, connect includes the driver's own connection timeouts
_ERRORS = {"LimitError": LimitError, "StageError": StageError}


def _forward_edges(schedule: TriggerSchedule, edges) -> None:
    """The child's half of a trigger: its begin, every edge, then its end, over the edges pipe."""
    try:
        schedule.wait(None)
        edges.send(("begin", schedule.period))
        k = 0
        while (edge := schedule.edge(k)) is not None:
            edges.send(("edge", *edge))
            k += 1
        edges.send(("end", schedule.failure))
    except OSError:
        pass  # the rig is gone


def _serve(conn, stop_requests, edges, module: str, cls: str, args: tuple, kwargs: dict) -> None:
    """The child: build the driver on the shared monotonic clock and run calls until close."""
    from drivers.clock import MonotonicClock

    for signum in (signal.SIGINT, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(signum, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    priority = raise_priority()  # before the driver's threads start: they inherit it
    try:
        stage = getattr(importlib.import_module(module), cls)(*args, MonotonicClock(), **kwargs)
    except Exception as error:
        conn.send(("error", type(error).__name__, str(error)))
        return
    conn.send(("ok", stage.name))

    def stopper() -> None:
        while True:
            try:
                stop_requests.recv_bytes()
            except (EOFError, OSError):
                gone = True  # the rig is gone: stop now, even while the main loop waits in a call
            else:
                gone = False
            try:
                stage.stop()
            except Exception:
                pass  # the next call reports the fault
            if gone:
                return  # the main loop closes the driver once its call returns

    threading.Thread(target=stopper, name="stop requests", daemon=True).start()
    closed = False
    schedule: TriggerSchedule | None = None
    try:
        while not closed:
            try:
                method, call_args = conn.recv()
            except (EOFError, OSError):  # the rig is gone: leave nothing moving
                return
            try:
                closed = method == "close"  # answered, then the child ends (a failed close included)
                if closed:
                    stage.stop()  # here, not by the stop thread: stop strictly before close
                if method == "start" and schedule is not None:  # the rig's lead-in, set on its copy of the schedule
                    *call_args, schedule.lead_frames = call_args
                result = getattr(stage, method)(*call_args)
                if method == "connect":  # set up: the collector need not walk these objects again
                    gc.freeze()
                if method == "describe" and isinstance(result, dict):
                    result = {**result, "process_priority": priority}
                if method == "arm_trigger":  # the schedule stays here; its edges go over their own pipe
                    schedule = result
                    threading.Thread(target=_forward_edges, args=(result, edges), name="trigger edges",
                                     daemon=True).start()
                    result = None
                reply = ("ok", result)
            except Exception as error:
                reply = ("error", type(error).__name__, str(error))
            try:
                conn.send(reply)
            except OSError:  # the rig died during the call: nobody to answer
                return
            except Exception as error:  # a result that cannot be pickled
                conn.send(("error", type(error).__name__, str(error)))
    finally:  # the rig gone or a SIGTERM: leave nothing moving
        if not closed:
            stage.stop()
            stage.close()


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


class IsolatedStage:
    """Implements drivers.interfaces.Stage by forwarding to `module.cls(*args, clock, **kwargs)`
    built in a child process (the driver's clock there is MonotonicClock, the same time base)."""

    def __init__(self, label: str, clock: Clock, module: str, cls: str, *args: Any, **kwargs: Any) -> None:
        if clock.is_virtual:
            raise StageError(f"{label}: this driver runs in real time; it needs a real clock, not a virtual one")
        self.name = label
        self._clock = clock
        context = multiprocessing.get_context("spawn")
        self._conn, child_conn = context.Pipe()
        stop_reader, self._stop_writer = context.Pipe(duplex=False)
        self._edges, edges_writer = context.Pipe(duplex=False)
        self._edges_thread: threading.Thread | None = None
        self._schedule: TriggerSchedule | None = None  # armed: the rig's copy, whose lead-in start() hands on
        self._process = context.Process(target=_serve, name=f"{label} driver", daemon=True,
                                        args=(child_conn, stop_reader, edges_writer, module, cls, args, kwargs))
        self._lock = threading.Lock()
        self._closed = False
        self._process.start()
        child_conn.close()
        stop_reader.close()
        edges_writer.close()
        self.name = self._reply("start", CONNECT_TIMEOUT)

    @property
    def driver_pid(self) -> int:
        """The driver process's pid: what an operator (or a test that stalls it) watches from outside."""
        return self._process.pid

    # -- the Stage interface ---------------------------------------------------------------------
    def connect(self) -> None:
        self._call("connect", timeout=CONNECT_TIMEOUT)

    def limits(self) -> StageLimits:
        return self._call("limits")

    def check(self, trajectory: Trajectory) -> None:
        self._call("check", trajectory)

    def move_to(self, pose: Sequence[float], timeout: float = 30.0) -> None:
        self._call("move_to", list(pose), timeout, timeout=timeout + CALL_TIMEOUT)

    def start(self, trajectory: Trajectory, t0: float) -> float:
        if self._schedule is not None:  # armed: the child's schedule gets the lead-in the rig set on this one
            return float(self._call("start", trajectory, t0, self._schedule.lead_frames))
        return float(self._call("start", trajectory, t0))

    def poll(self) -> list[StageSample]:
        return self._call("poll")

    def actual(self) -> StageSample:
        return self._call("actual")

    def describe(self) -> dict:
        described = self._call("describe")
        trigger = described.get("trigger") if isinstance(described, dict) else None
        if self._schedule is not None and isinstance(trigger, dict) and "lead_frames" in trigger:
            trigger["lead_frames"] = self._schedule.lead_frames  # the rig's, handed to the child at start()
        return described

    def arm_trigger(self, fps: float) -> TriggerSchedule:
        """The driver's trigger output, armed in the child; its edges arrive here as they happen."""
        self._call("arm_trigger", fps)
        schedule = self._schedule = TriggerSchedule(fps)
        self._edges_thread = threading.Thread(target=self._receive_edges, args=(schedule,), daemon=True,
                                              name=f"{self.name} trigger edges")
        self._edges_thread.start()
        return schedule

    def _receive_edges(self, schedule: TriggerSchedule) -> None:
        try:
            while True:
                kind, *values = self._edges.recv()
                if kind == "begin":
                    schedule.begin_observed(values[0])
                elif kind == "edge":
                    schedule.add(*values)
                else:  # every edge of the run is here by now
                    schedule.end(self._clock.now(), values[0])
                    return
        except (EOFError, OSError):  # the child is gone: no edge will come
            schedule.end(self._clock.now(), f"{self.name}: driver process ended")

    def stop(self) -> None:
        """Immediate and signal-safe: no I/O on the call pipe (see the module docstring)."""
        if not self._closed:
            try:
                self._stop_writer.send_bytes(b"s")
            except OSError:
                pass  # the child is gone: nothing of ours is moving the stage any more

    def close(self) -> None:
        """Stop, close the driver in the child and end it; idempotent, bounded in time."""
        if self._closed:
            return
        try:
            if self._process.is_alive():
                self._call("close")  # the child stops, then closes, the driver
        except StageError:
            self.stop()  # hung (or dead): the stop thread may still reach the driver before the end
        finally:
            self._closed = True
            self._process.join(timeout=5.0)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(timeout=5.0)
            self._conn.close()
            self._stop_writer.close()
            if self._edges_thread is not None:
                self._edges_thread.join(timeout=1.0)
            self._edges.close()

    # -- the pipe --------------------------------------------------------------------------------
    def _call(self, method: str, *args: Any, timeout: float | None = None) -> Any:
        timeout = CALL_TIMEOUT if timeout is None else timeout
        with self._lock:
            if self._closed:
                raise StageError(f"{self.name}: closed")
            try:
                self._conn.send((method, args))
            except (BrokenPipeError, OSError):
                raise self._died() from None
            return self._reply(method, timeout)

    def _reply(self, method: str, timeout: float) -> Any:
        try:
            ready = self._conn.poll(timeout)
            reply = self._conn.recv() if ready else None
        except (EOFError, OSError):
            raise self._died() from None
        if reply is None:
            self._process.kill()
            raise StageError(f"{self.name}: driver process did not answer {method} within {timeout:g} s "
                             "(stopped it; the controller's watchdog stops the arm)")
        if reply[0] == "ok":
            return reply[1]
        _, kind, message = reply
        raise _ERRORS.get(kind, StageError)(message if kind in _ERRORS else f"{self.name}: {kind}: {message}")

    def _died(self) -> StageError:
        self._process.join(timeout=2.0)
        code = self._process.exitcode
        how = f"killed by {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"
        return StageError(f"{self.name}: driver process died ({how}): the link to the controller was lost; "
                          "the controller's watchdog stops the arm")
