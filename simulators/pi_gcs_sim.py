"""A simulated PI E-727 NanoCube controller speaking GCS on a pseudo-terminal (and optionally TCP).

Run: `python -m simulators.pi_gcs_sim [--tcp PORT]` (or `rig sim pi`). The first stdout
line is `pty: /dev/pts/N`; with --tcp a second line `tcp: 127.0.0.1:PORT` follows (PORT 0 picks a
free one). Everything on the wire is in the controller's units (um, um/s, s).

The controller state (`NanoCubeController`) is a pure function of commands and time: its servo
clock is time.monotonic() divided into 50 us cycles, advanced lazily whenever a command arrives.
Each cycle the setpoint moves toward the MOV target at VEL (or follows the wave generator), the
actual position follows the setpoint through a first-order lag, and the data recorder samples
every RTR cycles. Advancing is vectorised over blocks of cycles, so idle time costs almost nothing.
The trigger outputs (CTO, TRO, TWS, TWC; simulators.pi_trigger) emit their edges in the same
cycles; `--trigger-log PATH` writes each one down.

Hostile input costs one refused command: every argument is checked (a finite number, within the
controller's limits, a wave table's size known before a point is computed) and answered with the
E-727's error code; the clients are served by `pty_link.StreamServer`, so none can stall another.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ground.errors import RigError
from simulators.pi_trigger import Refused, TriggerOutputs
from simulators.pty_link import HIGH_WATER, StopSignals, StreamServer, open_raw_pty

SERVO_TIME = 50e-6  # s, E-727 servo cycle (parameter 0x0E000200)
SERVO_TIME_PARAM = 0x0E000200
AXES = ("1", "2", "3")
TRAVEL = (0.0, 100.0)  # um, TMN/TMX
MAX_VELOCITY = 10000.0  # um/s, largest VEL the controller accepts
DEFAULT_VELOCITY = 1000.0  # um/s
SLEW_VCO_OFF = 1e5  # um/s: how fast the setpoint jumps when velocity control is off
ON_TARGET_WINDOW = 0.01  # um
N_WAVE_TABLES = 8
WAVE_TABLE_POINTS = 65536
N_RECORD_TABLES = 8
RECORDER_POINTS = 262144  # shared by all configured record tables
MAX_LINE = 4096  # bytes; longer commands overflow the input buffer (error 3)
BLOCK = 256  # cycles per vectorised lag block (beta**-BLOCK stays well inside float range)

ERR_SYNTAX, ERR_UNKNOWN, ERR_TOO_LONG, ERR_SERVO_OFF, ERR_POS_LIMIT, ERR_VEL_LIMIT = 1, 2, 3, 5, 7, 8
ERR_STOPPED, ERR_AXIS, ERR_RANGE, ERR_UNKNOWN_PARAM, ERR_WAVE_ACTIVE, ERR_NO_WAVE = 10, 15, 17, 54, 73, 75
ERR_INVALID_REAL, ERR_WAVE_TOO_LARGE, ERR_NOT_ENOUGH_DATA = 25, 67, 77
INT_MAX = 2**31 - 1  # integer arguments are 32-bit on the controller

GARBAGE = bytes([0x1B, 0x9D, 0xFF, 0x00, 0x15, 0x81, 0x7F, 0x02]) * 2 + b"\n"


class GCSFault(RigError):
    """A command the controller refuses: latches `code` for ERR?; a failed query sends nothing."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


@dataclass
class Generator:
    """Wave generator g drives axis g: plays its selected table `cycles` times, WTR cycles per point."""

    table: int = 0
    cycles: int = 1
    rate: int = 1
    interp: int = 1
    start_cycle: int | None = None  # servo cycle of the first output point while running

    @property
    def running(self) -> bool:
        return self.start_cycle is not None


@dataclass
class Recorder:
    """Data recorder: tables of (source axis, option) sampled every `rate` cycles after a trigger."""

    sources: dict[int, tuple[str, int]] = field(default_factory=lambda: {
        t: (AXES[(t - 1) % len(AXES)], 2 if t <= len(AXES) else 0) for t in range(1, N_RECORD_TABLES + 1)})
    trigger: int = 0
    rate: int = 10
    data: dict[int, np.ndarray] = field(default_factory=dict)
    count: int = 0
    capacity: int = 0
    next_cycle: int | None = None  # next servo cycle to sample, None when not recording

    def arm(self, cycle: int) -> None:
        active = [t for t, (_, opt) in self.sources.items() if opt]
        self.capacity = RECORDER_POINTS // max(1, len(active))
        self.data = {t: np.zeros(self.capacity) for t in active}
        self.count = 0
        self.next_cycle = cycle


class NanoCubeController:
    """GCS command interpreter and servo model of an E-727 with a P-611.3 NanoCube (axes 1 2 3)."""

    def __init__(self, *, lag: float = 1e-3, clock=time.monotonic, start_position: float = 0.0):
        self._clock = clock
        self._boot = clock()
        self.boot_time = self._boot  # the clock's reading at cycle 0
        self._beta = math.exp(-SERVO_TIME / lag)
        self.cycle = 0
        n = len(AXES)
        self.servo = np.zeros(n, bool)
        self.vco = np.ones(n, bool)
        self.vel = np.full(n, DEFAULT_VELOCITY)
        self.target = np.full(n, start_position)
        self.setpoint = np.full(n, start_position)
        self.actual = np.full(n, start_position)
        self.error = 0
        self.waves: dict[int, np.ndarray] = {}
        self.generators = {g: Generator() for g in range(1, n + 1)}
        self.recorder = Recorder()
        self.triggers = TriggerOutputs(SERVO_TIME, AXES)  # on_edge(line, cycle) sees every edge

    # -- servo model ---------------------------------------------------------------------------
    def now_cycle(self) -> int:
        return int((self._clock() - self._boot) / SERVO_TIME)

    def advance(self) -> None:
        """Run the servo loop from the last simulated cycle up to now."""
        end = self.now_cycle()
        self.triggers.advance(self.cycle + 1, end, self.generators, self.waves)
        while self.cycle < end:
            if self._steady():
                self._advance_steady(end)
            else:
                self._advance_block(min(end, self.cycle + BLOCK))

    def _steady(self) -> bool:
        return not any(g.running for g in self.generators.values()) and np.array_equal(self.setpoint, self.target)

    def _advance_steady(self, end: int) -> None:
        """Setpoints hold: the lag decays in closed form, sampled only where the recorder needs it."""
        c, a0, k0 = self.setpoint, self.actual, self.cycle
        rec = self.recorder
        if rec.next_cycle is not None and rec.count < rec.capacity and rec.next_cycle <= end:
            ks = np.arange(rec.next_cycle, end + 1, rec.rate)[: rec.capacity - rec.count]
            actual = c[:, None] + (a0 - c)[:, None] * self._beta ** (ks - k0)[None, :]
            self._record(ks, np.broadcast_to(c[:, None], actual.shape), actual)
        self.actual = c + (a0 - c) * self._beta ** (end - k0)
        self.cycle = end

    def _advance_block(self, end: int) -> None:
        ks = np.arange(self.cycle + 1, end + 1)
        sp = self._setpoints(ks)
        # a[m] = beta a[m-1] + (1 - beta) c[m], solved for the whole block at once
        p = self._beta ** np.arange(1, ks.size + 1)
        act = p * (self.actual[:, None] + (1.0 - self._beta) * np.cumsum(sp / p, axis=1))
        rec = self.recorder
        if rec.next_cycle is not None and rec.count < rec.capacity and rec.next_cycle <= end:
            sel = np.arange(rec.next_cycle, end + 1, rec.rate)[: rec.capacity - rec.count]
            self._record(sel, sp[:, sel - ks[0]], act[:, sel - ks[0]])
        self.setpoint, self.actual, self.cycle = sp[:, -1].copy(), act[:, -1].copy(), end

    def _setpoints(self, ks: np.ndarray) -> np.ndarray:
        sp = np.empty((len(AXES), ks.size))
        for i in range(len(AXES)):
            gen = self.generators[i + 1]
            if gen.running:
                sp[i] = self._wave_output(gen, ks, i)
            elif not self.servo[i]:
                sp[i] = self.setpoint[i]
            else:
                speed = self.vel[i] if self.vco[i] else SLEW_VCO_OFF
                dist = self.target[i] - self.setpoint[i]
                step = speed * SERVO_TIME * (ks - self.cycle)
                # land exactly on the target so the axis counts as settled (no float residue)
                sp[i] = np.where(step >= abs(dist), self.target[i], self.setpoint[i] + math.copysign(1.0, dist) * step)
        return sp

    def _wave_output(self, gen: Generator, ks: np.ndarray, axis: int) -> np.ndarray:
        table = self.waves[gen.table]
        n = table.size
        u = (ks - gen.start_cycle) / gen.rate  # output position in table points
        total = n * gen.cycles if gen.cycles > 0 else math.inf
        done = u >= total - 1
        idx = np.minimum(np.floor(u), total - 1).astype(np.int64)
        frac = np.where(done, 0.0, u - idx) if gen.interp else 0.0
        nxt = np.where(idx + 1 >= total, idx, idx + 1)
        out = table[idx % n] + frac * (table[nxt % n] - table[idx % n])
        if ks[-1] - gen.start_cycle >= total * gen.rate:
            # the last cycle played: the generator stops and the axis holds the final value
            gen.start_cycle = None
            self.target[axis] = out[-1]
        return out

    def _record(self, ks: np.ndarray, setpoints: np.ndarray, actual: np.ndarray) -> None:
        rec = self.recorder
        n = ks.size
        for t, buf in rec.data.items():
            axis, opt = rec.sources[t]
            row = AXES.index(axis)
            buf[rec.count:rec.count + n] = (setpoints if opt == 1 else actual)[row]
        rec.count += n
        rec.next_cycle = int(ks[-1]) + rec.rate if n else rec.next_cycle

    def _trigger(self, source: int) -> None:
        """Restart recording if the configured trigger matches (0, the default, means WGO like 9)."""
        if self.recorder.trigger == source or (source == 9 and self.recorder.trigger == 0):
            self.recorder.arm(self.cycle + 1)

    # -- moving --------------------------------------------------------------------------------
    def moving_mask(self) -> int:
        mask = 0
        for i in range(len(AXES)):
            busy = (self.generators[i + 1].running or self.setpoint[i] != self.target[i]
                    or abs(self.actual[i] - self.target[i]) > ON_TARGET_WINDOW)
            mask |= int(busy) << i
        return mask

    def _halt(self, axes: list[int], abrupt: bool) -> None:
        for i in axes:
            gen = self.generators[i + 1]
            gen.start_cycle = None
            if abrupt:
                self.setpoint[i] = self.actual[i]
            self.target[i] = self.setpoint[i]
        self.error = ERR_STOPPED

    # -- GCS interpreter -----------------------------------------------------------------------
    def single_byte(self, byte: int) -> str | None:
        """#5 moving mask, #7 ready, #24 stop all; any other control byte is an unknown command."""
        self.advance()
        if byte == 5:
            return f"{self.moving_mask():X}\n"
        if byte == 7:
            return "\xb1\n"
        if byte == 24:
            self._halt(list(range(len(AXES))), abrupt=True)
            return None
        self.error = ERR_UNKNOWN
        return None

    def handle(self, line: str) -> str | None:
        """Execute one command line; return the reply text (queries) or None (set commands)."""
        words = line.strip().upper().split()
        if not words:
            return None
        self.advance()
        name, args = words[0], words[1:]
        fn = _COMMANDS.get(name)
        if fn is None:
            self.error = ERR_UNKNOWN
            return None
        try:
            lines = fn(self, args)
        except GCSFault as fault:
            self.error = fault.code
            return None
        if lines is None:
            return None
        return " \n".join(lines) + "\n"

    # argument helpers
    def _axis(self, word: str) -> int:
        if word not in AXES:
            raise GCSFault(ERR_AXIS)
        return AXES.index(word)

    def _axes(self, args: list[str]) -> list[int]:
        return [self._axis(a) for a in args] if args else list(range(len(AXES)))

    def _pairs(self, args: list[str], conv=float) -> list[tuple[str, float]]:
        if not args or len(args) % 2:
            raise GCSFault(ERR_SYNTAX)
        return [(args[i], _number(args[i + 1], conv)) for i in range(0, len(args), 2)]

    def _axis_values(self, args: list[str], values: np.ndarray, fmt: str = "{:.6f}") -> list[str]:
        return [f"{AXES[i]}={fmt.format(values[i])}" for i in self._axes(args)]

    def _ids(self, args: list[str], valid: range) -> list[int]:
        ids = [int(_number(a, int)) for a in args] if args else list(valid)
        if any(i not in valid for i in ids):
            raise GCSFault(ERR_RANGE)
        return ids

    # commands: each takes the argument words and returns reply lines (queries) or None
    def cmd_idn(self, args):
        return ["(c)2026 Physik Instrumente (PI) GmbH & Co. KG (rig simulator), E-727, SIM0000001, 1.0.0"]

    def cmd_err(self, args):
        code, self.error = self.error, 0
        return [str(code)]

    def cmd_csv(self, args):
        return ["2.0"]

    def cmd_sai(self, args):
        if args not in ([], ["ALL"]):
            raise GCSFault(ERR_SYNTAX)
        return list(AXES)

    def cmd_svo(self, args):
        pairs = [(self._axis(a), int(v)) for a, v in self._pairs(args, int)]
        if any(v not in (0, 1) for _, v in pairs):
            raise GCSFault(ERR_RANGE)
        for i, on in pairs:
            self.servo[i] = bool(on)
            self.setpoint[i] = self.target[i] = self.actual[i]

    def cmd_svo_q(self, args):
        return self._axis_values(args, self.servo.astype(int), "{}")

    def cmd_vco(self, args):
        pairs = [(self._axis(a), int(v)) for a, v in self._pairs(args, int)]
        for i, on in pairs:
            self.vco[i] = bool(on)

    def cmd_vco_q(self, args):
        return self._axis_values(args, self.vco.astype(int), "{}")

    def _move(self, args, relative: bool):
        pairs = [(self._axis(a), v) for a, v in self._pairs(args)]
        new = self.target.copy()
        for i, v in pairs:
            if not self.servo[i]:
                raise GCSFault(ERR_SERVO_OFF)
            if self.generators[i + 1].running:
                raise GCSFault(ERR_WAVE_ACTIVE)
            new[i] = new[i] + v if relative else v
            if not TRAVEL[0] <= new[i] <= TRAVEL[1]:
                raise GCSFault(ERR_POS_LIMIT)
        self.target = new
        self._trigger(1)

    def cmd_mov(self, args):
        self._move(args, relative=False)

    def cmd_mvr(self, args):
        self._move(args, relative=True)

    def cmd_mov_q(self, args):
        return self._axis_values(args, self.target)

    def cmd_pos_q(self, args):
        return self._axis_values(args, self.actual)

    def cmd_ont_q(self, args):
        on = [int(not (self.moving_mask() >> i) & 1) for i in range(len(AXES))]
        return self._axis_values(args, on, "{}")

    def cmd_vel(self, args):
        pairs = [(self._axis(a), v) for a, v in self._pairs(args)]
        if any(not 0.0 < v <= MAX_VELOCITY for _, v in pairs):
            raise GCSFault(ERR_VEL_LIMIT)
        for i, v in pairs:
            self.vel[i] = v

    def cmd_vel_q(self, args):
        return self._axis_values(args, self.vel)

    def cmd_tmn_q(self, args):
        return self._axis_values(args, np.full(len(AXES), TRAVEL[0]))

    def cmd_tmx_q(self, args):
        return self._axis_values(args, np.full(len(AXES), TRAVEL[1]))

    def cmd_hlt(self, args):
        self._halt(self._axes(args), abrupt=False)

    def cmd_stp(self, args):
        if args:
            raise GCSFault(ERR_SYNTAX)
        self._halt(list(range(len(AXES))), abrupt=True)

    def cmd_spa_q(self, args):
        if len(args) != 2:
            raise GCSFault(ERR_SYNTAX)
        self._axis(args[0])
        if int(_number(args[1], lambda s: int(s, 0))) != SERVO_TIME_PARAM:
            raise GCSFault(ERR_UNKNOWN_PARAM)
        return [f"{args[0]} 0x{SERVO_TIME_PARAM:08X}={SERVO_TIME:.6e}"]

    # wave generator
    def cmd_wav(self, args):
        if len(args) < 3:
            raise GCSFault(ERR_SYNTAX)
        tbl = self._ids(args[:1], range(1, N_WAVE_TABLES + 1))[0]
        mode, shape, params = args[1], args[2], args[3:]
        if mode not in ("X", "&", "+"):
            raise GCSFault(ERR_SYNTAX)
        if any(g.running and g.table == tbl for g in self.generators.values()):
            raise GCSFault(ERR_WAVE_ACTIVE)
        old = self.waves.get(tbl, np.zeros(0))
        # the table's size is known from the arguments: refuse before computing a single point
        size = _segment_size(shape, params)
        total = size if mode == "X" else old.size + size if mode == "&" else max(old.size, size)
        if total > WAVE_TABLE_POINTS:
            raise GCSFault(ERR_WAVE_TOO_LARGE)
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below, not warned about
            segment = _segment(shape, params)
            if mode == "X":
                new = segment
            elif mode == "&":
                new = np.concatenate([old, segment])
            else:
                new = np.zeros(total)
                new[:old.size] += old
                new[:segment.size] += segment
        if not np.isfinite(new).all():  # finite arguments can still overflow (1E308 + 1E308)
            raise GCSFault(ERR_RANGE)
        self.waves[tbl] = new

    def cmd_wav_q(self, args):
        """WAV? tbl 1: number of points in the table."""
        if not args or len(args) % 2:
            raise GCSFault(ERR_SYNTAX)
        out = []
        for i in range(0, len(args), 2):
            tbl = self._ids([args[i]], range(1, N_WAVE_TABLES + 1))[0]
            if args[i + 1] != "1":
                raise GCSFault(ERR_RANGE)
            out.append(f"{tbl} 1={self.waves.get(tbl, np.zeros(0)).size}")
        return out

    def _gen_pairs(self, args, conv=int):
        return [(self._ids([g], range(1, len(AXES) + 1))[0], v) for g, v in self._pairs(args, conv)]

    def cmd_wsl(self, args):
        for g, tbl in self._gen_pairs(args):
            if tbl not in range(0, N_WAVE_TABLES + 1):
                raise GCSFault(ERR_RANGE)
            self.generators[g].table = int(tbl)

    def cmd_wsl_q(self, args):
        return [f"{g}={self.generators[g].table}" for g in self._ids(args, range(1, len(AXES) + 1))]

    def cmd_wgc(self, args):
        for g, cycles in self._gen_pairs(args):
            if not 0 <= cycles <= INT_MAX:
                raise GCSFault(ERR_RANGE)
            self.generators[g].cycles = int(cycles)

    def cmd_wgc_q(self, args):
        return [f"{g}={self.generators[g].cycles}" for g in self._ids(args, range(1, len(AXES) + 1))]

    def cmd_wtr(self, args):
        if len(args) != 3:
            raise GCSFault(ERR_SYNTAX)
        gens = self._ids([args[0]], range(0, len(AXES) + 1))
        rate, interp = int(_number(args[1], int)), int(_number(args[2], int))
        if not 1 <= rate <= INT_MAX or interp not in (0, 1):
            raise GCSFault(ERR_RANGE)
        for g in (gens if gens != [0] else self.generators):
            self.generators[g].rate, self.generators[g].interp = rate, interp

    def cmd_wtr_q(self, args):
        gens = self._ids(args, range(1, len(AXES) + 1))
        return [f"{g}={self.generators[g].rate} {self.generators[g].interp}" for g in gens]

    def cmd_wgo(self, args):
        pairs = self._gen_pairs(args)
        for g, mode in pairs:
            if mode not in (0, 1):
                raise GCSFault(ERR_RANGE)
            gen = self.generators[g]
            if mode and (gen.table not in self.waves or self.waves[gen.table].size == 0):
                raise GCSFault(ERR_NO_WAVE)
            if mode and not self.servo[g - 1]:
                raise GCSFault(ERR_SERVO_OFF)
        started = False
        for g, mode in pairs:
            gen = self.generators[g]
            if mode:
                gen.start_cycle = self.cycle + 1
                started = True
            elif gen.running:
                gen.start_cycle = None
                self.target[g - 1] = self.setpoint[g - 1]
        if started:
            self._trigger(9)

    def cmd_wgo_q(self, args):
        return [f"{g}={int(self.generators[g].running)}" for g in self._ids(args, range(1, len(AXES) + 1))]

    # data recorder
    def cmd_drc(self, args):
        if len(args) != 3:
            raise GCSFault(ERR_SYNTAX)
        tbl = self._ids(args[:1], range(1, N_RECORD_TABLES + 1))[0]
        axis = AXES[self._axis(args[1])]
        opt = int(_number(args[2], int))
        if opt not in (0, 1, 2):
            raise GCSFault(ERR_RANGE)
        self.recorder.sources[tbl] = (axis, opt)

    def cmd_drc_q(self, args):
        tbls = self._ids(args, range(1, N_RECORD_TABLES + 1))
        return [f"{t}={self.recorder.sources[t][0]} {self.recorder.sources[t][1]}" for t in tbls]

    def cmd_drt(self, args):
        if len(args) != 3:
            raise GCSFault(ERR_SYNTAX)
        self._ids(args[:1], range(0, N_RECORD_TABLES + 1))
        trig = int(_number(args[1], int))
        if trig not in (0, 1, 4, 9):
            raise GCSFault(ERR_RANGE)
        self.recorder.trigger = trig
        if trig == 4:
            self.recorder.arm(self.cycle + 1)

    def cmd_drt_q(self, args):
        tbls = self._ids(args, range(1, N_RECORD_TABLES + 1))
        return [f"{t}={self.recorder.trigger} 0" for t in tbls]

    def cmd_rtr(self, args):
        if len(args) != 1:
            raise GCSFault(ERR_SYNTAX)
        rate = int(_number(args[0], int))
        if not 1 <= rate <= INT_MAX:
            raise GCSFault(ERR_RANGE)
        self.recorder.rate = rate

    def cmd_rtr_q(self, args):
        return [str(self.recorder.rate)]

    def cmd_drl_q(self, args):
        tbls = self._ids(args, range(1, N_RECORD_TABLES + 1))
        return [f"{t}={self.recorder.count if t in self.recorder.data else 0}" for t in tbls]

    def cmd_hdr_q(self, args):
        return ["#RecordOptions", "0=Nothing is recorded", "1=Commanded Position of Axis",
                "2=Real Position of Axis", "#TriggerOptions", "0=Default", "1=Any command changing position",
                "4=Immediately", "9=Wave generator start", "end of help"]

    def cmd_drr_q(self, args):
        """DRR? start n [tbls]: recorded points start..start+n-1 (1-based), fewer if not yet recorded."""
        if len(args) < 2:
            raise GCSFault(ERR_SYNTAX)
        start, n = int(_number(args[0], int)), int(_number(args[1], int))
        rec = self.recorder
        tbls = self._ids(args[2:], range(1, N_RECORD_TABLES + 1)) if args[2:] else sorted(rec.data)
        if start < 1 or n < 1 or any(t not in rec.data for t in tbls):
            raise GCSFault(ERR_RANGE)
        if start > rec.count:
            raise GCSFault(ERR_NOT_ENOUGH_DATA)
        stop = min(rec.count, start - 1 + n)
        cols = np.stack([rec.data[t][start - 1:stop] for t in tbls], axis=1)
        names = {1: "Commanded Position of Axis", 2: "Real Position of Axis"}
        header = ["# VERSION = 1", "# TYPE = 1", "# SEPARATOR = 32", f"# DIM = {len(tbls)}",
                  f"# SAMPLE_TIME = {SERVO_TIME * rec.rate:.6e}", f"# NDATA = {stop - start + 1}"]
        header += [f"# NAME{j} = {names[rec.sources[t][1]]} {rec.sources[t][0]}" for j, t in enumerate(tbls)]
        return header + ["# END_HEADER"] + [" ".join(f"{v:.6f}" for v in row) for row in cols]

    # trigger outputs (simulators.pi_trigger)
    def _triples(self, args: list[str]) -> list[tuple[int, int, str]]:
        if not args or len(args) % 3:
            raise GCSFault(ERR_SYNTAX)
        return [(int(_number(args[i], int)), int(_number(args[i + 1], int)), args[i + 2])
                for i in range(0, len(args), 3)]

    def _trigger_call(self, fn, *args):
        try:
            return fn(*args)
        except Refused as refused:
            raise GCSFault(refused.code) from None

    def cmd_cto(self, args):
        self._trigger_call(self.triggers.configure, self._triples(args), self.cycle)

    def cmd_cto_q(self, args):
        if len(args) % 2:
            raise GCSFault(ERR_SYNTAX)
        pairs = [(int(_number(args[i], int)), int(_number(args[i + 1], int))) for i in range(0, len(args), 2)]
        return self._trigger_call(self.triggers.query, pairs)

    def cmd_tro(self, args):
        pairs = [(int(_number(line, int)), int(state)) for line, state in self._pairs(args, int)]
        self._trigger_call(self.triggers.enable, pairs, self.cycle)

    def cmd_tro_q(self, args):
        return self._trigger_call(self.triggers.enabled, [int(_number(a, int)) for a in args])

    def cmd_tws(self, args):
        triples = [(n, point, int(_number(switch, int))) for n, point, switch in self._triples(args)]
        self._trigger_call(self.triggers.set_levels, triples)

    def cmd_twc(self, args):
        if args:
            raise GCSFault(ERR_SYNTAX)
        self.triggers.clear_levels()


def _number(word: str, conv):
    """One numeric argument; INF and NAN are no numbers to the controller (error 25)."""
    try:
        value = conv(word)
    except ValueError:
        raise GCSFault(ERR_SYNTAX) from None
    if isinstance(value, float) and not math.isfinite(value):
        raise GCSFault(ERR_INVALID_REAL)
    return value


def _segment_size(shape: str, params: list[str]) -> int:
    """Points a WAV segment would have, checked against the table size before anything is built."""
    if shape == "PNT":
        if len(params) < 2:
            raise GCSFault(ERR_SYNTAX)
        n = int(_number(params[1], int))
    elif shape in ("LIN", "SIN_P") and len(params) == 6:
        n = int(_number(params[0], float))
    else:
        raise GCSFault(ERR_SYNTAX)
    if n < 1:
        raise GCSFault(ERR_RANGE)
    if n > WAVE_TABLE_POINTS:
        raise GCSFault(ERR_WAVE_TOO_LARGE)
    return n


def _segment(shape: str, params: list[str]) -> np.ndarray:
    """One WAV segment: PNT (literal points), LIN (ramp with speed-up/down), SIN_P (inverted cosine)."""
    if shape == "PNT":
        if len(params) < 2:
            raise GCSFault(ERR_SYNTAX)
        first, n = int(_number(params[0], int)), int(_number(params[1], int))
        values = [_number(v, float) for v in params[2:]]
        if first != 1 or n < 1:
            raise GCSFault(ERR_RANGE)
        if len(values) != n:
            raise GCSFault(ERR_SYNTAX)
        return np.array(values)
    if shape not in ("LIN", "SIN_P") or len(params) != 6:
        raise GCSFault(ERR_SYNTAX)
    seg, amp, off, wave, start, last = (_number(p, float) for p in params)
    seg, wave, start = int(seg), int(wave), int(start)
    if seg < 1 or not 1 <= wave <= seg or not 0 <= start < seg:
        raise GCSFault(ERR_RANGE)
    j = np.arange(seg, dtype=float)
    if shape == "LIN":
        ramp, smooth = float(wave), float(last)
        if start + wave > seg or not 0 <= 2 * smooth <= ramp:
            raise GCSFault(ERR_RANGE)
        x = np.clip(j - start, 0.0, ramp)
        if smooth == 0:
            f = x / ramp
        else:
            vmax = 1.0 / (ramp - smooth)
            f = np.where(x < smooth, vmax * x ** 2 / (2 * smooth),
                         np.where(x <= ramp - smooth, vmax * (x - smooth / 2),
                                  1.0 - vmax * (ramp - x) ** 2 / (2 * smooth)))
        return off + amp * f
    centre = last
    if not 0 < centre < wave:
        raise GCSFault(ERR_RANGE)
    i = (j - start) % seg
    rise = off + amp * (1 - np.cos(np.pi * i / centre)) / 2
    fall = off + amp * (1 + np.cos(np.pi * (i - centre) / (wave - centre))) / 2
    return np.where(i < centre, rise, np.where(i < wave, fall, off))


_COMMANDS = {
    "*IDN?": NanoCubeController.cmd_idn, "ERR?": NanoCubeController.cmd_err, "CSV?": NanoCubeController.cmd_csv,
    "SAI?": NanoCubeController.cmd_sai, "SVO": NanoCubeController.cmd_svo, "SVO?": NanoCubeController.cmd_svo_q,
    "VCO": NanoCubeController.cmd_vco, "VCO?": NanoCubeController.cmd_vco_q,
    "MOV": NanoCubeController.cmd_mov, "MOV?": NanoCubeController.cmd_mov_q, "MVR": NanoCubeController.cmd_mvr,
    "POS?": NanoCubeController.cmd_pos_q, "ONT?": NanoCubeController.cmd_ont_q,
    "VEL": NanoCubeController.cmd_vel, "VEL?": NanoCubeController.cmd_vel_q,
    "TMN?": NanoCubeController.cmd_tmn_q, "TMX?": NanoCubeController.cmd_tmx_q,
    "HLT": NanoCubeController.cmd_hlt, "STP": NanoCubeController.cmd_stp, "SPA?": NanoCubeController.cmd_spa_q,
    "WAV": NanoCubeController.cmd_wav, "WAV?": NanoCubeController.cmd_wav_q,
    "WSL": NanoCubeController.cmd_wsl, "WSL?": NanoCubeController.cmd_wsl_q,
    "WGC": NanoCubeController.cmd_wgc, "WGC?": NanoCubeController.cmd_wgc_q,
    "WTR": NanoCubeController.cmd_wtr, "WTR?": NanoCubeController.cmd_wtr_q,
    "WGO": NanoCubeController.cmd_wgo, "WGO?": NanoCubeController.cmd_wgo_q,
    "DRC": NanoCubeController.cmd_drc, "DRC?": NanoCubeController.cmd_drc_q,
    "DRT": NanoCubeController.cmd_drt, "DRT?": NanoCubeController.cmd_drt_q,
    "RTR": NanoCubeController.cmd_rtr, "RTR?": NanoCubeController.cmd_rtr_q,
    "DRL?": NanoCubeController.cmd_drl_q, "DRR?": NanoCubeController.cmd_drr_q, "HDR?": NanoCubeController.cmd_hdr_q,
    "CTO": NanoCubeController.cmd_cto, "CTO?": NanoCubeController.cmd_cto_q,
    "TRO": NanoCubeController.cmd_tro, "TRO?": NanoCubeController.cmd_tro_q,
    "TWS": NanoCubeController.cmd_tws, "TWC": NanoCubeController.cmd_twc,
}

_SINGLE_BYTE = frozenset(range(0x00, 0x20)) - {0x0A, 0x0D, 0x09}
_SPECIAL = re.compile(rb"[\x00-\x08\x0a-\x0c\x0e-\x1f]")  # LF and the single-byte commands
ERR_INTERNAL = 555  # PI's "unknown controller error": a simulator bug, never the client's fault


class Link:
    """One client's GCS session (a `pty_link.Session`): LF-terminated lines and single-byte commands.

    Input is scanned for LF and control bytes with one regex per run of text, so a stream costs
    time linear in its length; a line over MAX_LINE is dropped (error 3) without being stored.
    """

    def __init__(self, controller: NanoCubeController, fault: str | None,
                 log: Callable[[str], None] | None = None):
        self.controller = controller
        self.fault = fault
        self.buffer = bytearray()  # the line being received
        self.overflow = False
        self.inbox = bytearray()  # received, not executed yet
        self.outbox = bytearray()  # replies not written yet
        self._log = log or (lambda msg: print(f"pi_gcs_sim: {msg}", file=sys.stderr, flush=True))

    @property
    def pending(self) -> bool:
        return bool(self.inbox)

    def receive(self, data: bytes) -> None:
        self.inbox += data

    def pump(self) -> None:
        """Execute received input until it is used up or the unsent replies reach HIGH_WATER."""
        data, pos = self.inbox, 0
        while pos < len(data) and len(self.outbox) < HIGH_WATER:
            match = _SPECIAL.search(data, pos)
            end = match.start() if match else len(data)
            if end > pos and not self.overflow:
                if len(self.buffer) + end - pos > MAX_LINE:
                    self.overflow = True
                    self.buffer.clear()
                else:
                    self.buffer += data[pos:end]
            pos = end
            if match:
                pos += 1
                self._control(data[end])
        del data[:pos]

    def feed(self, data: bytes) -> bytes:
        """Bytes in, every reply out (in order), with no output limit: for tests and tools."""
        self.receive(data)
        out = bytearray()
        while self.inbox:
            self.pump()
            out += self.outbox
            self.outbox.clear()
        return bytes(out)

    def _control(self, byte: int) -> None:
        if byte != 0x0A:
            self._execute(f"#{byte}", lambda: self.controller.single_byte(byte))
        elif self.overflow:
            self.controller.error = ERR_TOO_LONG
            self.overflow = False
        else:
            line = self.buffer.decode("cp1252", errors="replace")
            self.buffer.clear()
            self._execute(line, lambda: self.controller.handle(line))

    def _execute(self, what: str, run: Callable[[], str | None]) -> None:
        """Run one command; a failure of the simulator itself is logged, latched and survived."""
        try:
            text = run()
        except Exception as exc:  # noqa: BLE001 - any bug must cost one command, not the controller
            self._log(f"internal error on {what[:60]!r}: {type(exc).__name__}: {exc}")
            self.controller.error = ERR_INTERNAL
            return
        self.outbox += self._reply(text)

    def _reply(self, text: str | None) -> bytes:
        if text is None or self.fault == "silent":
            return b""
        if self.fault == "garbage":
            return GARBAGE
        return text.encode("cp1252")


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="rig sim pi", description=__doc__.splitlines()[0])
    p.add_argument("--tcp", type=int, metavar="PORT", help="also serve GCS on 127.0.0.1:PORT (0 = any free port)")
    p.add_argument("--lag", type=float, default=1e-3, metavar="S", help="closed-loop time constant (default 1 ms)")
    p.add_argument("--start", type=float, default=0.0, metavar="UM", help="initial position of every axis in um")
    p.add_argument("--trigger-log", metavar="PATH",
                   help="write every trigger edge as a line 'LINE CONTROLLER_S MONOTONIC_S' (for tests and tools)")
    faults = p.add_mutually_exclusive_group()
    faults.add_argument("--garbage", action="store_const", const="garbage", dest="fault",
                        help="fault injection: answer every query with junk bytes")
    faults.add_argument("--silent", action="store_const", const="silent", dest="fault",
                        help="fault injection: read commands, never answer")
    args = p.parse_args(argv)
    if args.lag <= 0:
        p.error(f"--lag must be > 0 s, got {args.lag}")
    if not TRAVEL[0] <= args.start <= TRAVEL[1]:
        p.error(f"--start must be within {TRAVEL[0]}..{TRAVEL[1]} um, got {args.start}")
    if args.tcp is not None and not 0 <= args.tcp <= 65535:
        p.error(f"--tcp must be a port 0..65535, got {args.tcp}")
    return args


def main(argv: list[str] | None = None) -> int:
    """Serve the simulated controller until SIGTERM/SIGINT; returns the exit code."""
    args = _parse_args(argv)
    try:  # created, never truncated: an existing file is somebody's
        edges = open(args.trigger_log, "x", buffering=1) if args.trigger_log else None
    except OSError as exc:
        print(f"pi_gcs_sim: --trigger-log {args.trigger_log}: {exc.strerror}: give a new file", file=sys.stderr)
        return 2
    controller = NanoCubeController(lag=args.lag, start_position=args.start)
    if edges is not None:
        boot = controller.boot_time
        controller.triggers.on_edge = lambda line, cycle: edges.write(
            f"{line} {cycle * SERVO_TIME:.9f} {boot + cycle * SERVO_TIME:.9f}\n")
    master, slave, path = open_raw_pty()
    try:
        listener = socket.create_server(("127.0.0.1", args.tcp)) if args.tcp is not None else None
    except OSError as exc:
        print(f"pi_gcs_sim: cannot listen on 127.0.0.1:{args.tcp}: {exc.strerror}", file=sys.stderr)
        os.close(master)
        os.close(slave)
        return 1
    stop = StopSignals()  # before the pty line: whoever reads it may signal us right away
    server = StreamServer(lambda: Link(controller, args.fault), master, listener,
                          log=lambda msg: print(f"pi_gcs_sim: {msg}", file=sys.stderr, flush=True))
    print(f"pty: {path}", flush=True)
    if listener:
        print(f"tcp: 127.0.0.1:{listener.getsockname()[1]}", flush=True)
    try:
        server.serve(lambda: stop.running)
    finally:
        server.close()
        if listener:
            listener.close()
        os.close(master)
        os.close(slave)
        if edges is not None:
            edges.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
