"""What the port servers need from the controller, as narrow Protocols.

The RTDE and dashboard servers are handed the controller, but see it only through these: they
depend on a handful of verbs and readings, not on the controller module (which imports them)."""
from __future__ import annotations

import threading
from typing import Any, Protocol


class Logger(Protocol):
    def log(self, msg: str) -> None:
        """One line on the simulator's log."""

    def warn(self, key: str, msg: str) -> None:
        """Log `msg` unless the same `key` was logged recently (an abuser cannot flood the log)."""


class RtdeHost(Logger, Protocol):
    """The controller as the RTDE server uses it: input registers and connection bookkeeping."""

    def claim_inputs(self, conn: Any, names: list[str]) -> set[str]:
        """Reserve input names for one connection; returns those another connection holds."""

    def rtde_closed(self, conn: Any) -> None:
        """A connection ended: release its inputs and recipes."""

    def write_inputs(self, names: list[str], values: list) -> None:
        """Set input registers from a client's data package."""


class DashboardHost(Logger, Protocol):
    """The controller as the dashboard server uses it: power, brakes, program, safety, status."""

    PLAYING: int
    RUNNING: int
    lock: threading.Lock
    program_name: str | None
    remote_control: bool
    robot_mode: int
    runtime_state: int
    script: Any
    serial_number: str
    version_string: str

    def brake_release(self) -> None: ...
    def end_program(self, why: str) -> None: ...
    def pause_program(self) -> None: ...
    def power_off(self) -> None: ...
    def power_on(self) -> None: ...
    def program_state_name(self) -> str: ...
    def restart_safety(self) -> None: ...
    def resume_program(self) -> None: ...
    def robot_mode_name(self) -> str: ...
    def safety_mode_name(self) -> str: ...
    def safety_stopped(self) -> bool: ...
    def unlock_protective_stop(self) -> str: ...
