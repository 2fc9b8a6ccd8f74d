"""The rtde_control script that ur_rtde uploads to port 30003, emulated cycle by cycle.

ur_rtde drives its script through RTDE registers: the client writes a command code to
input_int_register_0 (+ parameters in input_double_register_0.. and input_int_register_1..); the
script answers in output_int_register_0 (1 ready for a command, 2 done with it) and reports
asynchronous moves in output_int_register_2. This module reproduces that handshake exactly as the
script's main loop runs it (one pass per 2 ms controller cycle), for the commands rig uses:
movel (3), speedj (9), speedl (10), speedStop (15), servoStop (16), servoL (24),
triggerProtectiveStop (31), stopL (33), stopJ (34), setWatchdog (35), stopScript (255), clear (0).
setWatchdog arms the controller's RTDE watchdog (rtde_set_watchdog(input_int_register_0, f,
"stop")): the program stops if no client writes that register for 1/f s.
"""
from __future__ import annotations

import math
from typing import Callable

from simulators.ur_sim.robot import Arm, Motion, MoveL, ServoL, SpeedJ, SpeedL, StopJ, StopL

READY = 1
DONE = 2
# codes the script treats as real-time: processed every cycle, answered with READY at once
REALTIME = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
STOP_SCRIPT = 255
# input_double_register_0.. each command reads: a non-finite one is a runtime error on a real
# controller (the program stops, the arm holds), here a protective stop before the arm is touched
DOUBLES_READ = {3: 8, 9: 7, 10: 7, 24: 10, 15: 1, 16: 1, 33: 1, 34: 1, 35: 1}


class Registers:
    """The controller's general-purpose RTDE registers (48 int, 48 double, 128 bit each way)."""

    def __init__(self) -> None:
        self.in_int = [0] * 48
        self.in_double = [0.0] * 48
        self.in_bits = 0
        self.out_int = [0] * 48
        self.out_double = [0.0] * 48
        self.out_bits = 0


class ControlScript:
    """One running rtde_control program. `cycle()` is one pass of its main loop; False = it exited."""

    def __init__(self, arm: Arm, regs: Registers, int_offset: int, float_offset: int,
                 protective_stop: Callable[[str], None], log: Callable[[str], None]) -> None:
        self.arm = arm
        self.regs = regs
        self.int_offset = int_offset
        self.float_offset = float_offset
        self.protective_stop = protective_stop
        self.log = log
        self.executing = False
        self.waiting: Motion | None = None  # a blocking command's motion; the loop resumes when done
        self.async_motion: Motion | None = None  # an asynchronous move/stop ("move thread")
        self.speed_type = 0  # 0 after speedl, 1 after speedj: which stop speedStop uses
        self.watchdog: tuple[int, float] | None = None  # (input int register, min frequency)
        self.async_wr_count = 0
        self.async_op_id = 0
        self._write_async_progress(-1)
        self._signal(READY)

    # -- registers -----------------------------------------------------------------------------
    def _int(self, i: int) -> int:
        return self.regs.in_int[i + self.int_offset]

    def _double(self, i: int) -> float:
        return self.regs.in_double[i + self.float_offset]

    def _doubles(self, start: int, n: int) -> list[float]:
        first = start + self.float_offset
        return self.regs.in_double[first:first + n]

    def _signal(self, state: int) -> None:
        self.regs.out_int[0 + self.int_offset] = state

    def _write_async_progress(self, value: int) -> None:
        """Same bit layout as the script: op id bits 24-30, write count 16-23, running bit 15."""
        self.async_wr_count = 0 if self.async_wr_count >= 127 else self.async_wr_count + 1
        if value == 0:
            self.async_op_id = 0 if self.async_op_id >= 127 else self.async_op_id + 1
        reg = self.async_wr_count * 65536 + self.async_op_id * 16777216
        if value >= 0:
            reg += min(value, 32767) + 32768
        self.regs.out_int[2 + self.int_offset] = reg

    # -- main loop -----------------------------------------------------------------------------
    def cycle(self) -> bool:
        if self.async_motion is not None and (self.async_motion.done or self.arm.motion is not self.async_motion):
            self.async_motion = None
            self._write_async_progress(-1)
        if self.waiting is not None:
            if not self.waiting.done and self.arm.motion is self.waiting:
                return True
            self.waiting = None
            self._signal(DONE)
            return True
        cmd = self._int(0)
        if cmd in REALTIME:
            self._process(cmd)
            self._signal(READY)
            return True
        if cmd == 0:
            self.executing = False
            self._signal(READY)
            return True
        if self.executing:
            return True
        self.executing = True
        return self._process(cmd)

    def _stop_async_move(self) -> None:
        if self.async_motion is not None:
            self.async_motion = None
            self._write_async_progress(-1)

    def _process(self, cmd: int) -> bool:
        """Run one command; blocking ones set `waiting` and signal DONE when their motion ends."""
        arm = self.arm
        bad = [i for i, v in enumerate(self._doubles(0, DOUBLES_READ.get(cmd, 0))) if not math.isfinite(v)]
        if bad:
            self.protective_stop(f"rtde_control command {cmd}: input_double_register_{bad[0] + self.float_offset} "
                                 "is not a finite number")
            self._signal(DONE)
            return True
        if cmd == 3:  # movel(pose, a, v), async in input_int_register_1
            pose, speed, accel = self._doubles(0, 6), self._double(6), self._double(7)
            self._stop_async_move()
            move = arm.start(MoveL(arm, pose, speed, accel))
            if self._int(1) == 1:
                self.async_motion = move
                self._write_async_progress(0)
            else:
                self.waiting = move
                return True
        elif cmd == 10:  # speedl(xd, a, t)
            self.speed_type = 0
            if isinstance(arm.motion, SpeedL):
                arm.motion.set(self._doubles(0, 6), self._double(6))
            else:
                arm.start(SpeedL(self._doubles(0, 6), self._double(6)))
            return True
        elif cmd == 9:  # speedj(qd, a, t)
            self.speed_type = 1
            if isinstance(arm.motion, SpeedJ):
                arm.motion.set(self._doubles(0, 6), self._double(6))
            else:
                arm.start(SpeedJ(self._doubles(0, 6), self._double(6)))
            return True
        elif cmd == 24:  # servoL(pose, v, a, t, lookahead, gain): inverse kinematics + servoj
            if isinstance(arm.motion, ServoL):
                arm.motion.set(self._doubles(0, 6), self._double(9))
            else:
                arm.start(ServoL(self._doubles(0, 6), self._double(9)))
            return True
        elif cmd in (15, 16):  # speedStop(a) / servoStop(a)
            decel = self._double(0)
            stop = StopJ(decel) if cmd == 15 and self.speed_type == 1 else StopL(decel)
            self.waiting = arm.start(stop)
            return True
        elif cmd in (33, 34):  # stopL(a, async) / stopJ(a, async)
            decel, asynchronous = self._double(0), self._int(1) == 1
            self._stop_async_move()
            stop = arm.start(StopL(decel) if cmd == 33 else StopJ(decel))
            if asynchronous:
                self.async_motion = stop
                self._write_async_progress(0)
            else:
                self.waiting = stop
                return True
        elif cmd == 35:  # setWatchdog(min_frequency)
            frequency = self._double(0)
            self.watchdog = (self.int_offset, frequency) if frequency > 0 else None
        elif cmd == 31:
            self.protective_stop("triggerProtectiveStop() from the control script")
        elif cmd == STOP_SCRIPT:
            return False
        else:
            self.log(f"rtde_control command {cmd} is not simulated; answering done without doing it")
        self._signal(DONE)
        return True
