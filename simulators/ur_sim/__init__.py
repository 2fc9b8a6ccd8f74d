"""Simulated Universal Robots e-series controller for the real ur_rtde client (a separate process).

Serves, on one loopback address, what ur_rtde 1.6.5 needs from a PolyScope 5.11 controller
(Universal Robots' RTDE and dashboard server guides): RTDE on 30004 (every output variable the client may ask for,
with the client's types), the dashboard on 29999, and the script port 30003, where the uploaded
rtde_control program is emulated through its register protocol. A UR5e arm (joints + TCP) moves
as commanded at the 500 Hz controller rate. Fault injection: --protective-stop-after,
--emergency-stop-after, --no-remote-control.

It must run in its own process: ur_rtde's Python constructors hold the GIL while they block.
Entry points: `main(argv)`, `rig sim ur [--host H]`, `python -m simulators.ur_sim`; the
first stdout line is `ur: HOST` once all three ports listen.
"""
from simulators.ur_sim.controller import Controller, main

__all__ = ["Controller", "main"]
