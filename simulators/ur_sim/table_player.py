"""rig's `rig_table` URScript program (a table of setpoints played on the controller's cycle), emulated.

The program text carries its constants (`  NAME = number` lines), its reference orientation
(`REFERENCE = p[0, 0, 0, rx, ry, rz]`) and its table (`TABLE = [p[x, y, z, yaw, 0, 0], ...]`);
this module reads them from the text and runs the program's loop one pass per controller cycle,
as the controller would:

- waiting: the cycle counter (output int 18) counts up from 0 each cycle, state (output int 19)
  1, until input int 18 (the start cycle) is positive and reached; input int 19 < 0 ends it (4);
- playing (2): each cycle the row at t = (counter - start) x DT, interpolated, becomes a speedl
  velocity: the rows' slope plus GAIN x the error against the actual TCP pose (clamped); it stops
  the arm (stopl) and ends with state 3 after the last row, 4 when input int 19 < 0, 5 when the
  counter passes input int 19 (the host's lease ran out), 6 when the arm is further behind than
  FOLLOW_LIMIT / YAW_FOLLOW_LIMIT;
- the program ends once that stopl reaches rest.
"""
from __future__ import annotations

import math
import re
from typing import Callable

import numpy as np

from simulators.ur_sim import kinematics as kin
from simulators.ur_sim.robot import Arm, SpeedL, StopL
from simulators.ur_sim.script import Registers

NAME = "rig_table"
START_IN, HORIZON_IN, COUNTER_OUT, STATE_OUT = 18, 19, 18, 19
WAITING, PLAYING, DONE, STOPPED, STARVED, BEHIND = 1, 2, 3, 4, 5, 6
_CONSTANT = re.compile(r"^  ([A-Z_]+) = (-?[0-9.e+-]+)$", re.M)
_REFERENCE = re.compile(r"REFERENCE = p\[([^\]]*)\]")
_ROW = re.compile(r"p\[([^\]]*)\]")
_NEEDED = ("DT", "STEP", "GAIN", "CORRECTION", "YAW_CORRECTION", "ACCEL", "MAX_SPEED", "MAX_YAW_RATE",
           "STOP_DECEL", "FOLLOW_LIMIT", "YAW_FOLLOW_LIMIT")


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Program:
    """The constants, reference orientation and table of one rig_table program text (ValueError if
    it is not one)."""

    def __init__(self, text: str) -> None:
        constants = {name: float(value) for name, value in _CONSTANT.findall(text)}
        missing = [name for name in _NEEDED if name not in constants]
        reference = _REFERENCE.search(text)
        body = text.split("TABLE = [", 1)
        if missing or reference is None or len(body) < 2:
            raise ValueError(f"not a rig_table program (missing {missing or 'REFERENCE/TABLE'})")
        rows = [[float(v) for v in row.split(",")[:4]] for row in _ROW.findall(body[1].split("]\n", 1)[0] + "]")]
        if len(rows) < 2:
            raise ValueError("rig_table program with fewer than two rows")
        self.c = constants
        self.table = np.array(rows)
        self.reference = kin.rotvec_to_matrix(np.array([float(v) for v in reference.group(1).split(",")[3:6]]))


class TablePlayer:
    """One running rig_table program; `cycle()` is one pass of its loop, False once it ended."""

    watchdog = None  # the program keeps its own lease instead of the RTDE watchdog

    def __init__(self, arm: Arm, regs: Registers, program: Program, log: Callable[[str], None]) -> None:
        self.c, self.table, self.reference = program.c, program.table, program.reference
        self.arm = arm
        self.regs = regs
        self.log = log
        self.k = -1
        self.start = 0
        self.state = WAITING
        self.stopping: StopL | None = None
        regs.out_int[STATE_OUT] = WAITING

    def cycle(self) -> bool:
        regs = self.regs
        if self.stopping is not None:  # stopl blocks until the arm is at rest, then the program ends
            return not (self.stopping.done or self.arm.motion is not self.stopping)
        self.k += 1
        regs.out_int[COUNTER_OUT] = self.k
        if self.state == WAITING:
            self.start = regs.in_int[START_IN]
            if self.start <= 0 or self.k < self.start:
                if regs.in_int[HORIZON_IN] < 0:
                    regs.out_int[STATE_OUT] = STOPPED
                    return False
                return True
            self.state = PLAYING
            regs.out_int[STATE_OUT] = PLAYING
        return self._play()

    def _finish(self, state: int, decel: float) -> bool:
        self.state = state
        self.regs.out_int[STATE_OUT] = state
        self.stopping = self.arm.start(StopL(decel))
        return True

    def _play(self) -> bool:
        c, horizon = self.c, self.regs.in_int[HORIZON_IN]
        if horizon < 0:
            return self._finish(STOPPED, c["STOP_DECEL"])
        if self.k > horizon:
            self.log(f"rig_table: the host's lease ended at cycle {horizon} (now {self.k}); stopping the arm")
            return self._finish(STARVED, c["STOP_DECEL"])
        x = (self.k - self.start) * c["DT"] / c["STEP"]
        i = math.floor(x)
        if i >= len(self.table) - 1:
            return self._finish(DONE, c["ACCEL"])
        f = x - i
        a, b = self.table[i], self.table[i + 1]
        ref = a + (b - a) * f
        arm = self.arm
        e = ref[:3] - arm.p
        turn = arm.r @ (_rot_z(ref[3]) @ self.reference).T
        eyaw = -float(kin.matrix_to_rotvec(turn)[2])
        error = float(np.linalg.norm(e))
        if error > c["FOLLOW_LIMIT"] or abs(eyaw) > c["YAW_FOLLOW_LIMIT"]:
            self.log(f"rig_table: the arm is {error * 1e3:.2f} mm / {abs(eyaw) * 1e3:.1f} mrad behind; stopping it")
            return self._finish(BEHIND, c["STOP_DECEL"])
        gain = c["GAIN"]
        scale = c["CORRECTION"] / (gain * error) if gain * error > c["CORRECTION"] else 1.0
        v = (b[:3] - a[:3]) / c["STEP"] + gain * e * scale
        yaw_correction = max(-c["YAW_CORRECTION"], min(c["YAW_CORRECTION"], gain * eyaw))
        wz = max(-c["MAX_YAW_RATE"], min(c["MAX_YAW_RATE"], (b[3] - a[3]) / c["STEP"] + yaw_correction))
        speed = float(np.linalg.norm(v))
        if speed > c["MAX_SPEED"]:
            v = v * c["MAX_SPEED"] / speed
        velocity = [*v.tolist(), 0.0, 0.0, wz]
        if isinstance(arm.motion, SpeedL):
            arm.motion.set(velocity, c["ACCEL"])
        else:
            arm.start(SpeedL(velocity, c["ACCEL"]))
        return True
