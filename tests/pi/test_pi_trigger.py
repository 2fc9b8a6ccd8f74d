"""Trigger outputs of the simulated E-727 (CTO, TRO, TWS, TWC) in-process on a hand-driven clock,
and the driver's pure trigger planning: every edge lands on the servo cycle it should; over
`rig sim pi`, the driver's lead-in edges fire before the trajectory on the controller's clock."""
from __future__ import annotations

import time

import numpy as np
import pytest

from drivers.pi_gcs.trigger import trigger_points, tws_commands, wave_trigger_plan
from tests.helpers.pi_trajectories import Line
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
    wtr, points, k = wave_trigger_plan(1.0, SERVO_TIME, 100.0, 30.0, 65536, lead_frames=6)
    assert (k, wtr) == (3, 222) and points == 18 + int(1.0 / (SERVO_TIME * 222) + 1 - 1e-9) + 1  # 6 frames ahead


@pytest.mark.parametrize("mode", ["stream", "wave"])
def test_lead_in_edges_fire_before_the_trajectory_on_the_controllers_clock(start_sim, stage_factory, clock,
                                                                            tmp_path, mode):
    """lead_frames edges at rest before t0, then the motion from edge lead_frames on (wave: at that
    very edge, the table led by points holding the start); the schedule is the controller's edges."""
    edges_file = tmp_path / "edges.txt"
    sim = start_sim("--trigger-log", str(edges_file))
    stage = stage_factory(sim.pty, mode=mode, rate_hz=100.0)
    schedule = stage.arm_trigger(30.0)
    schedule.lead_frames = 6
    line = Line([20e-6, 30e-6, 40e-6], [6e-6, 0, 0], 0.5)
    stage.move_to(line.position(np.zeros(1))[0])
    t0 = clock.now() + 0.4
    stage.start(line, t0)
    samples = []
    while clock.now() < t0 + 0.8:
        time.sleep(0.02)
        samples += stage.poll()
    stage.stop()
    edges = np.loadtxt(edges_file, ndmin=2)  # line, controller s, monotonic s (the host's clock)
    period = schedule.period
    assert period == pytest.approx(1 / 30.0, abs=1e-4) and schedule.describe()["lead_frames"] == 6
    np.testing.assert_allclose(np.diff(edges[:, 1]), period, atol=1e-9)  # the controller's own period
    host = np.array([schedule.edge(k)[0] for k in range(len(edges))])
    assert np.max(np.abs(host - edges[:, 2])) < 0.01  # edge k mapped to host time, a link latency off
    assert np.sum(edges[:, 2] < t0 - 0.01) == 6 and edges[6, 2] == pytest.approx(t0, abs=0.01)
    if mode == "wave":  # the recorder, on the generator's clock: at rest until edge 6, then the line
        assert stage.describe()["last_wave"]["lead_points"] == 18
        device_t = np.array([s.device_t for s in samples])
        x = np.array([s.pose[0] for s in samples])
        lead = 6 * period
        assert np.all(np.abs(x[device_t < lead] - 20e-6) < 1e-9) and np.sum(device_t < lead) >= 15
        moving = (device_t > lead + 0.05) & (device_t < lead + 0.5)
        expected = 20e-6 + 6e-6 * (device_t[moving] - lead - 1e-3)  # the simulator's 1 ms lag
        assert np.max(np.abs(x[moving] - expected)) < 0.05e-6
