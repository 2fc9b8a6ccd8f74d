"""Trigger output planning for the PI driver: which edges fire the camera, as GCS commands. No I/O.

Line OUT1 (TRIGGER_LINE) fires the camera on each rising edge, periodic from `lead_frames` frames
before the trajectory start (the schedule's lead-in: frames at rest, as an untriggered run has):
- wave mode: the generator trigger (CTO mode 4). The wave table's point period (WTR) is chosen so
  that a whole number k >= 2 of points spans one frame; TWS sets the line high at every k-th point
  (1, 1 + k, ...) and low elsewhere, so each edge is the output cycle of a wave point and the
  trigger is exactly as periodic as the wave. Frame period = k * WTR servo cycles. The lead-in is
  lead_frames x k points holding the start pose at the head of the table (WGO goes out that much
  before t0), so the motion starts on an edge and every exposure stays on the generator's clock;
  this is all an E-727 needs (its CTO modes are 0, 2, 3 and 4).
- stream mode: a time-interval trigger (CTO mode 1, TriggerStep = the frame period in s, whole
  servo cycles) enabled with TRO lead_frames periods before the first setpoint. A real E-727 has
  no such mode and refuses the CTO at connect; stage-triggered frames on one need mode=wave.
The frame period is the camera's requested one rounded to what the controller can keep; the
schedule (drivers.trigger) carries the period actually used.
"""
from __future__ import annotations

import math

from drivers.interfaces import LimitError
from drivers.pi_gcs.profile import rate_divider

TRIGGER_LINE = 1
MODE_TIME, MODE_GENERATOR = 1, 4
TWS_PER_COMMAND = 10  # (line point switch) triples per TWS line: 30 arguments of the E-727's 32
TRIGGER_TAIL = 0.5  # s a triggered wave holds the end pose, so frames go on after the trajectory


def time_trigger_cycles(fps: float, servo_time: float) -> int:
    """Servo cycles per frame for a time-interval trigger (at least 1)."""
    return max(1, round(1.0 / (fps * servo_time)))


def wave_trigger_plan(duration: float, servo_time: float, rate_hz: float, fps: float,
                      max_points: int, lead_frames: int = 0) -> tuple[int, int, int]:
    """(WTR, wave points, points per frame k >= 2) for a triggered wave: lead_frames x k points
    holding the start (frames at rest before the motion), then points covering duration.

    WTR is as near the frame period / k as whole cycles allow, with k the most points per frame
    the driver's rate_hz allows (k >= 2: a high point needs a low one before it to make an edge)."""
    coarsest, _ = rate_divider(duration + lead_frames / fps, servo_time, rate_hz, max_points)
    frame_cycles = 1.0 / (fps * servo_time)
    k = max(2, int(frame_cycles // coarsest))
    wtr = max(1, round(frame_cycles / k))
    points = lead_frames * k + int(math.ceil(duration / (servo_time * wtr) - 1e-9)) + 1
    if points > max_points:
        raise LimitError(f"a wave of {duration:.3f} s triggering frames at {fps:g} Hz needs {points} points, "
                         f"the table holds {max_points}: lower the frame rate or shorten the trajectory")
    return wtr, points, k


def trigger_points(n_points: int, k: int) -> list[int]:
    """1-based wave points at which the line goes high: 1, 1 + k, ... up to n_points."""
    return list(range(1, n_points + 1, k))


def tws_commands(points: list[int], line: int = TRIGGER_LINE) -> list[str]:
    """TWS lines setting `line` high at each point (after a TWC has set every point low)."""
    out = []
    for first in range(0, len(points), TWS_PER_COMMAND):
        chunk = points[first:first + TWS_PER_COMMAND]
        out.append("TWS " + " ".join(f"{line} {p} 1" for p in chunk))
    return out


def generator_trigger_command(axis: str, line: int = TRIGGER_LINE) -> str:
    """CTO: `line` follows the TWS levels of the wave generator of `axis`."""
    return f"CTO {line} 2 {axis} {line} 3 {MODE_GENERATOR}"


def time_trigger_command(axis: str, period: float, line: int = TRIGGER_LINE) -> str:
    """CTO: `line` fires every `period` s while enabled."""
    return f"CTO {line} 2 {axis} {line} 3 {MODE_TIME} {line} 1 {period:.9f}"
