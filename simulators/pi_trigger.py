"""The simulated E-727's digital trigger outputs OUT1..OUT3: CTO configuration, TRO enable, TWS levels
at wave points, and the rising edges they emit, in servo cycles.

Modes that emit edges here:
- 4, generator trigger (an E-727 mode): the line takes the TWS level of every point the wave
  generator of the line's axis (CTO parameter 2) outputs; a rising edge is a high point after a low
  one (the line is low before the generator starts).
- 1, time interval: a rising edge every TriggerStep s (CTO parameter 1, at least MIN_STEP, rounded
  to whole servo cycles), the first one the cycle after the line is enabled. The E-727's manual lists no such mode
  (it lists 0, 2, 3, 4); the simulator offers it so a streamed trajectory can fire a camera, and a
  real E-727 refuses it, which the driver reports before anything moves.
Modes 0 (position distance), 2 (on target) and 3 (min/max threshold) are accepted and stored; their
lines stay low. A line emits only while enabled (TRO line 1); power-on state: mode 0, disabled.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from ground.errors import RigError

N_LINES = 3
PARAM_STEP, PARAM_AXIS, PARAM_MODE = 1, 2, 3
MODE_TIME, MODE_GENERATOR = 1, 4
MODES = (0, 1, 2, 3, 4)
TWS_POINTS = 65536  # one level per wave table point
MIN_STEP = 1e-3  # s, shortest time-interval trigger step: bounds the edges an idle minute can owe (60,000)


class Refused(RigError):
    """A trigger command the controller refuses with GCS error `code`."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


class WaveSource(Protocol):
    """What a generator trigger needs of a running wave generator (simulators.pi_gcs_sim.Generator)."""

    start_cycle: int | None
    rate: int
    cycles: int
    table: int


@dataclass
class TriggerLine:
    mode: int = 0
    step_cycles: int = 0  # time interval in servo cycles (mode 1)
    axis: str = "1"
    enabled: bool = False
    started_at: int | None = None  # first edge's cycle while a time trigger runs


class TriggerOutputs:
    """State of the trigger lines and the edge computation; `on_edge(line, cycle)` sees every edge."""

    def __init__(self, servo_time: float, axes: tuple[str, ...], *,
                 on_edge: Callable[[int, int], None] | None = None):
        self.servo_time = servo_time
        self.axes = axes
        self.lines = {n: TriggerLine() for n in range(1, N_LINES + 1)}
        self.levels = {n: np.zeros(TWS_POINTS, bool) for n in range(1, N_LINES + 1)}
        self.on_edge = on_edge
        self.edges = 0

    # -- commands (arguments already split into words; cycle = the controller's current cycle) ---
    def configure(self, triples: list[tuple[int, int, str]], cycle: int) -> None:
        """CTO {line param value}: all checked before any is applied."""
        staged = {n: TriggerLine(**vars(line)) for n, line in self.lines.items()}
        for n, param, value in triples:
            line = staged[self._line(n)]
            if param == PARAM_MODE:
                mode = _integer(value)
                if mode not in MODES:
                    raise Refused(17)
                line.mode = mode
            elif param == PARAM_AXIS:
                if value not in self.axes:
                    raise Refused(15)
                line.axis = value
            elif param == PARAM_STEP:
                step = _real(value)
                if not step >= MIN_STEP:  # a camera is not fired faster; also refuses 0, negatives
                    raise Refused(17)
                line.step_cycles = max(1, round(step / self.servo_time))
            else:
                raise Refused(17)
        for n, line in staged.items():
            self._restart(line, cycle)
            self.lines[n] = line

    def query(self, pairs: list[tuple[int, int]]) -> list[str]:
        """CTO? [line param ...]: `line param=value` lines (all lines' step, axis, mode without args)."""
        pairs = pairs or [(n, p) for n in self.lines for p in (PARAM_STEP, PARAM_AXIS, PARAM_MODE)]
        out = []
        for n, param in pairs:
            line = self.lines[self._line(n)]
            if param == PARAM_STEP:
                value = f"{line.step_cycles * self.servo_time:.6e}"
            elif param == PARAM_AXIS:
                value = line.axis
            elif param == PARAM_MODE:
                value = str(line.mode)
            else:
                raise Refused(17)
            out.append(f"{n} {param}={value}")
        return out

    def enable(self, pairs: list[tuple[int, int]], cycle: int) -> None:
        """TRO {line state}."""
        for n, state in pairs:
            self._line(n)
            if state not in (0, 1):
                raise Refused(17)
        for n, state in pairs:
            line = self.lines[n]
            line.enabled = bool(state)
            self._restart(line, cycle)

    def enabled(self, lines: list[int]) -> list[str]:
        return [f"{n}={int(self.lines[self._line(n)].enabled)}" for n in (lines or list(self.lines))]

    def set_levels(self, triples: list[tuple[int, int, int]]) -> None:
        """TWS {line point switch}: switch 0 low, 1 high at wave table point `point` (1-based)."""
        for n, point, switch in triples:
            self._line(n)
            if not 1 <= point <= TWS_POINTS or switch not in (0, 1):
                raise Refused(17)
        for n, point, switch in triples:
            self.levels[n][point - 1] = bool(switch)

    def clear_levels(self) -> None:
        """TWC: every line low at every point."""
        for levels in self.levels.values():
            levels[:] = False

    def _line(self, n: int) -> int:
        if n not in self.lines:
            raise Refused(17)
        return n

    @staticmethod
    def _restart(line: TriggerLine, cycle: int) -> None:
        running = line.enabled and line.mode == MODE_TIME and line.step_cycles > 0
        if not running:
            line.started_at = None
        elif line.started_at is None:
            line.started_at = cycle + 1

    # -- edges ---------------------------------------------------------------------------------
    def advance(self, first: int, last: int, generators: dict[int, WaveSource], tables: dict[int, np.ndarray]) -> None:
        """Emit the edges of cycles first..last (inclusive), before the servo loop runs them (a
        generator that ends in this span still emits its last points)."""
        if last < first:
            return
        for n, line in self.lines.items():
            if not line.enabled:
                continue
            if line.mode == MODE_TIME and line.started_at is not None:
                cycles = self._time_edges(line, first, last)
            elif line.mode == MODE_GENERATOR:
                gen = generators.get(self.axes.index(line.axis) + 1)
                cycles = self._generator_edges(n, gen, tables, first, last)
            else:
                continue
            for cycle in cycles.tolist():
                self.edges += 1
                if self.on_edge is not None:
                    self.on_edge(n, cycle)

    @staticmethod
    def _time_edges(line: TriggerLine, first: int, last: int) -> np.ndarray:
        s, step = line.started_at, line.step_cycles
        j0 = max(0, -(-(first - s) // step))
        j1 = (last - s) // step
        return s + step * np.arange(j0, j1 + 1) if j1 >= j0 else np.zeros(0, np.int64)

    def _generator_edges(self, n: int, gen: WaveSource | None, tables: dict[int, np.ndarray],
                         first: int, last: int) -> np.ndarray:
        if gen is None or gen.start_cycle is None or gen.table not in tables:
            return np.zeros(0, np.int64)
        size = tables[gen.table].size
        total = size * gen.cycles if gen.cycles > 0 else math.inf
        s, rate = gen.start_cycle, gen.rate
        p0 = max(0, -(-(first - s) // rate))
        p1 = min((last - s) // rate, total - 1)
        if p1 < p0:
            return np.zeros(0, np.int64)
        points = np.arange(p0, int(p1) + 1)
        levels = self.levels[n]
        high = levels[points % size]
        before = np.where(points > 0, levels[(points - 1) % size], False)
        return s + rate * points[high & ~before]


def _integer(word: str) -> int:
    try:
        return int(word)
    except ValueError:
        raise Refused(1) from None


def _real(word: str) -> float:
    try:
        value = float(word)
    except ValueError:
        raise Refused(1) from None
    if not math.isfinite(value):
        raise Refused(25)
    return value
