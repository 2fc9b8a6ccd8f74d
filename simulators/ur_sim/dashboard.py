"""The dashboard server (port 29999): one text command per line, one reply line each.

Replies use the wording of PolyScope 5's dashboard server, since ur_rtde compares some of them
exactly ("Stopped", "Protective stop releasing", ...). Unknown commands get PolyScope's
"could not understand: '<cmd>'".
"""
from __future__ import annotations

import socket
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from simulators.ur_sim.ports import DashboardHost

WELCOME = "Connected: Universal Robots Dashboard Server"
MAX_LINE = 1 << 16  # bytes in one command line


def reply(ctl: "DashboardHost", line: str) -> tuple[str, bool]:
    """The reply to one command line and whether the connection stays open."""
    cmd = line.strip()
    low = cmd.lower()
    with ctl.lock:
        if low == "polyscopeversion":
            return f"URSoftware {ctl.version_string} (Mar 22 2022)", True
        if low == "version":
            return f"Version information: {ctl.version_string}", True
        if low == "get serial number":
            return ctl.serial_number, True
        if low == "get robot model":
            return "UR5", True
        if low == "is in remote control":
            return "true" if ctl.remote_control else "false", True
        if low == "robotmode":
            return f"Robotmode: {ctl.robot_mode_name()}", True
        if low == "safetymode":
            return f"Safetymode: {ctl.safety_mode_name()}", True
        if low == "safetystatus":
            return f"Safetystatus: {ctl.safety_mode_name()}", True
        if low == "programstate":
            return f"{ctl.program_state_name()} {ctl.program_name or '<unnamed>'}", True
        if low == "running":
            return f"Program running: {'true' if ctl.runtime_state == ctl.PLAYING else 'false'}", True
        if low == "get loaded program":
            return "No program loaded", True
        if low == "isprogramsaved":
            return "true <unnamed>", True
        if low == "stop":  # answered "Stopped" also when nothing runs (ur_rtde relies on it)
            ctl.end_program("stopped from the dashboard")
            return "Stopped", True
        if low == "pause":
            if ctl.runtime_state != ctl.PLAYING:
                return "Failed to execute: pause", True
            ctl.pause_program()
            return "Pausing program", True
        if low == "play":
            if ctl.script is None or ctl.safety_stopped() or ctl.robot_mode != ctl.RUNNING:
                return "Failed to execute: play", True
            ctl.resume_program()
            return "Starting program", True
        if low == "power on":
            ctl.power_on()
            return "Powering on", True
        if low == "power off":
            ctl.power_off()
            return "Powering off", True
        if low == "brake release":
            ctl.brake_release()
            return "Brake releasing", True
        if low == "unlock protective stop":
            return ctl.unlock_protective_stop(), True
        if low == "close safety popup":
            return "closing safety popup", True
        if low == "restart safety":
            ctl.restart_safety()
            return "Restarting safety", True
        if low.startswith("popup"):
            return "showing popup", True
        if low == "close popup":
            return "closing popup", True
        if low.startswith("addtolog"):
            ctl.log(f"dashboard log: {cmd[len('addToLog'):].strip()[:200]}")  # one readable line
            return "Added log message", True
        if low.startswith("load "):
            return f"File not found: {cmd[5:].strip()}", True
        if low.startswith("setuserrole "):
            return f"Setting user role: {cmd[12:].strip()}", True
        if low == "get operational mode":
            return "NONE", True
        if low == "quit":
            return "Disconnected", False
        if low == "shutdown":
            return "Shutting down", False
    return f"could not understand: '{cmd}'", True


def serve(ctl: "DashboardHost", sock: socket.socket) -> None:
    """Connection thread: welcome line, then command/reply until the client leaves.

    Bytes are searched for the line end once each, so a long line costs linear time; a client
    that sends MAX_LINE bytes without one is not a dashboard client and is disconnected."""
    buf = bytearray()
    scanned = 0  # bytes of buf known to hold no line feed
    try:
        sock.sendall((WELCOME + "\n").encode())
        while True:
            end = buf.find(b"\n", scanned)
            if end < 0:
                scanned = len(buf)
                if scanned > MAX_LINE:
                    ctl.warn("dashboard line", f"dashboard: a line longer than {MAX_LINE} bytes; connection closed")
                    return
                chunk = sock.recv(65536)
                if not chunk:
                    return
                buf += chunk
                continue
            line = bytes(buf[:end])
            del buf[:end + 1]
            scanned = 0
            text, keep_open = reply(ctl, line.decode("utf-8", "replace"))
            sock.sendall((text + "\n").encode())
            if not keep_open:
                return
    except OSError:
        return
    finally:
        sock.close()
