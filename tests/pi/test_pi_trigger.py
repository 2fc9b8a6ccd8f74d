"""Trigger outputs of the simulated E-727 (CTO, TRO, TWS, TWC) in-process on a hand-driven clock,
and the driver's pure trigger planning: every edge lands on the servo cycle it should."""
from __future__ import annotations

import pytest

from drivers.pi_gcs.trigger import trigger_points, tws_commands, wave_trigger_plan
from simulators.pi_gcs_sim import SERVO_TIME, NanoCubeController


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def ctl():
    clock = Clock()
    controller = NanoCubeController(clock=clock)
    edges: list[tuple[int, int]] = []
    controller.triggers.on_edge = lambda line, cycle: edges.append((line, cycle))
    controller.clock, controller.edges = clock, edges
    controller.handle("SVO 1 1 2 1 3 1")
    return controller


def run_until(ctl, t: float) -> None:
    ctl.clock.t = t
    ctl.advance()


def test_time_trigger_fires_every_step_from_the_cycle_after_enabling(ctl):
    ctl.handle("CTO 1 3 1 1 1 0.0333333")  # 666.67 cycles -> 667
    assert ctl.handle("CTO? 1 1 1 3") == "1 1=3.335000e-02 \n1 3=1\n"
    run_until(ctl, 0.01)
    assert ctl.edges == []  # configured, not enabled
    ctl.handle("TRO 1 1")
    enabled_at = ctl.cycle
    run_until(ctl, 0.5)
    cycles = [c for _, c in ctl.edges]
    assert cycles == [enabled_at + 1 + 667 * j for j in range(len(cycles))]
    assert len(cycles) == int((0.5 / SERVO_TIME - enabled_at - 1) // 667) + 1
    ctl.handle("TRO 1 0")
    n = len(ctl.edges)
    run_until(ctl, 1.0)
    assert len(ctl.edges) == n and ctl.handle("ERR?") == "0\n"


def test_generator_trigger_follows_the_tws_levels_of_the_wave_points(ctl):
    ctl.handle("WAV 1 X LIN 100 10 0 100 0 0")
    ctl.handle("WSL 1 1")
    ctl.handle("WTR 1 5 1")
    ctl.handle("TWC")
    ctl.handle("TWS " + " ".join(f"1 {p} 1" for p in trigger_points(100, 3)))
    ctl.handle("CTO 1 2 1 1 3 4")
    ctl.handle("TRO 1 1")
    ctl.handle("WGO 1 1")
    start = ctl.cycle + 1
    run_until(ctl, 0.1)  # 2000 cycles: the 100-point wave (500 cycles) has ended
    assert ctl.handle("ERR?") == "0\n"
    assert [c for _, c in ctl.edges] == [start + 5 * p for p in range(0, 100, 3)]


def test_refusals_latch_the_e727_error_codes(ctl):
    for command, code in (("CTO 4 3 1", 17), ("CTO 1 3 9", 17), ("CTO 1 2 7", 15), ("CTO 1 1 -1", 17),
                          ("CTO 1 3", 1), ("TRO 1 2", 17), ("TWS 1 0 1", 17), ("TWS 1 1 5", 17), ("TWC 1", 1)):
        ctl.handle(command)
        assert ctl.handle("ERR?") == f"{code}\n", command
    assert ctl.handle("CTO? 1 3") == "1 3=0\n"  # nothing applied from a refused command


def test_wave_trigger_plan_puts_whole_points_in_each_frame():
    wtr, points, k = wave_trigger_plan(13.0, SERVO_TIME, 100.0, 30.0, 65536)
    assert (k, wtr) == (3, 222)  # 666 cycles = 33.3 ms per frame, 3 points of 11.1 ms
    assert points == int(13.0 / (SERVO_TIME * wtr) + 1 - 1e-9) + 1
    wtr, _, k = wave_trigger_plan(13.0, SERVO_TIME, 100.0, 300.0, 65536)
    assert k == 2 and wtr == 33  # faster frames than wave points: two points a frame
    commands = tws_commands(trigger_points(25, 2))
    assert commands[0] == "TWS " + " ".join(f"1 {p} 1" for p in range(1, 20, 2))
    assert len(commands) == 2 and all(len(c.split()) <= 31 for c in commands)
