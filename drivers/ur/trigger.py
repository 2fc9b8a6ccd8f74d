"""Stage-triggered frames from a UR standard digital output: when to set it, when its edges were. No I/O.

A UR controller has no pulse generator to arm, and rig's motion runs in ur_rtde's own control
script, so the output is set from the host: on each cycle's packet (drivers.ur.output_stream)
the driver sets it high over RTDE inputs (ur_rtde's RTDEIOInterface) when a frame is due on the
host clock, every `cycles_per_frame`
controller cycles from the trajectory's t0, and low again half a frame after the edge. The
controller applies an RTDE input in the cycle after it arrives, so every edge lands on a
controller cycle (2 ms on an e-Series), late by the link and the host's wake-up: the edges are
about periodic, not exactly.

Their times come from the controller: the first RTDE packet whose actual_digital_output_bits shows
the output high carries the timestamp of the cycle it went high in, which the RTDE clock offset
(drivers.clock_offset) maps to the host clock. If packets between the last low one and that first
high one are missing (a stream slower than the controller), the edge lies somewhere between them:
it is put at the earliest cycle the command could have reached the controller in, and counted in
`inexact`. A level is commanded only once the previous one shows in the stream, so a late host
never squeezes a pulse into one cycle, where it would be no edge at all.
"""
from __future__ import annotations

import math

from ground.errors import BadInput

OUTPUTS = range(8)  # standard digital outputs DO0..DO7


class OutputTrigger:
    """The pulse plan and the edge timing of one output; `cycle` is the controller period in s."""

    def __init__(self, output: int, cycle: float, fps: float) -> None:
        if output not in OUTPUTS:
            raise BadInput(f"trigger output must be a standard digital output 0..7, got {output!r}")
        self.output = output
        self.cycle = cycle
        self.cycles_per_frame = max(2, round(1.0 / (fps * cycle)))  # a high cycle needs a low one before it
        self.period = self.cycles_per_frame * cycle
        self.inexact = 0  # edges between two packets that were not consecutive cycles
        self.late = 0  # frames due while the previous pulse was still on: skipped
        self.reset(math.inf)

    def reset(self, t0: float) -> None:
        """A new run of pulses, the first due at host time t0."""
        self.t0 = t0
        self._next = 0  # index of the next frame due
        self._sent: bool | None = None  # level last commanded
        self._sent_at = -math.inf  # host time of the last high command
        self._edge_host = -math.inf  # host time of the last edge seen
        self._first: float | None = None  # controller time of the run's first edge
        self._seen_t: float | None = None  # controller time of the last packet seen
        self._seen_level = False

    def command(self, now: float) -> bool | None:
        """The level to set at host time `now`, or None to leave the output as it is."""
        if self._sent and self._seen_level and now >= self._edge_host + self.period / 2:
            self._sent = False
            return False
        due = self.t0 + self._next * self.period
        if now < due or self._sent or self._seen_level:
            return None
        passed = int((now - self.t0) // self.period)  # frames due by now: a stalled host skips those past
        self.late += passed - self._next
        self._next = passed + 1
        self._sent, self._sent_at = True, now
        return True

    def observe(self, device_t: float, bits: int, offset: float) -> tuple[float, float] | None:
        """One new RTDE packet (controller timestamp, actual_digital_output_bits; offset = host -
        controller clock). On a rising edge: (host time, controller time since the run's first edge)."""
        level = bool(bits >> self.output & 1)
        previous, self._seen_t = self._seen_t, device_t
        rising = level and not self._seen_level and previous is not None
        self._seen_level = level
        if not rising:
            return None
        edge = device_t
        if device_t - previous > 1.5 * self.cycle:  # unread packets in between: the earliest it can be
            arrived = self.cycle * math.ceil((self._sent_at - offset) / self.cycle - 1e-6)
            edge = min(device_t, max(previous + self.cycle, arrived))
            self.inexact += 1
        self._edge_host = edge + offset
        if self._first is None:
            self._first = edge
        return self._edge_host, edge - self._first

    def describe(self) -> dict:
        return {"output": self.output, "cycles_per_frame": self.cycles_per_frame, "inexact_edges": self.inexact,
                "late_frames": self.late}
