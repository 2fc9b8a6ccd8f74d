"""rig's table program (drivers.ur.table) as the simulated controller runs it, on cycles the test ticks.

No sockets and no real time: the controller's cycle is called by the test, so these hold on any
machine load. What they pin down: the arm follows the table on the controller's own cycle
whatever the host does, a lease that runs out stops the arm, a host stop stops it within a cycle.
"""
from __future__ import annotations

import numpy as np
import pytest

from drivers.interfaces import StageError
from drivers.ur import table
from drivers.ur.rotations import matrix_to_rotvec
from drivers.ur.stage import (CORRECTION_LIMIT, POSITION_GAIN, STOP_DECELERATION, TRACKING_LIMIT,
                              YAW_CORRECTION_LIMIT, YAW_TRACKING_LIMIT)
from simulators.ur_sim import Controller, kinematics
from tests.helpers.ur_trajectories import Polyline, square

DT = 0.002
START = (0.45, 0.10, 0.40, 0.0)


def _program(trajectory, reference) -> str:
    rows = table.sample_table(trajectory, np.zeros(3))
    return table.program_text(rows, matrix_to_rotvec(reference), period=DT, gain=POSITION_GAIN,
                              correction=CORRECTION_LIMIT, yaw_correction=YAW_CORRECTION_LIMIT, accel=1.0,
                              max_speed=0.25, max_yaw_rate=1.0, stop_decel=STOP_DECELERATION,
                              follow_limit=TRACKING_LIMIT, yaw_follow_limit=YAW_TRACKING_LIMIT)


@pytest.fixture
def at_start():
    """A controller whose arm stands at START (yaw 0 = its current tool orientation), no program."""
    ctl = Controller("127.0.0.1", log=lambda msg: None)
    reference = ctl.arm.r.copy()
    ctl.arm.set_pose(np.array(START[:3]), reference)
    ctl.arm.q, _ = kinematics.track(ctl.arm.q, ctl.arm.p, ctl.arm.r)
    return ctl, reference


def _yaw(ctl, reference) -> float:
    rel = ctl.arm.r @ reference.T
    return float(np.arctan2(rel[1, 0], rel[0, 0]))


def _run(ctl, cycles: int, horizon_ahead: int | None = 250) -> list[int]:
    states = []
    for _ in range(cycles):
        counter = ctl.regs.out_int[table.COUNTER_REGISTER]
        if horizon_ahead is not None:
            ctl.regs.in_int[table.HORIZON_REGISTER] = counter + horizon_ahead
        ctl.tick()
        states.append(ctl.regs.out_int[table.STATE_REGISTER])
    return states


def test_the_program_plays_the_table_on_the_controllers_cycle(at_start):
    ctl, reference = at_start
    trajectory = square(START, side=0.01, speed=0.01, yaw_rate=0.2)
    ctl.start_program(table.PROGRAM, _program(trajectory, reference))
    assert ctl.runtime_state == ctl.PLAYING
    _run(ctl, 5)
    assert ctl.regs.out_int[table.STATE_REGISTER] == table.WAITING
    start = ctl.regs.out_int[table.COUNTER_REGISTER] + 10
    ctl.regs.in_int[table.START_REGISTER] = start
    ks, positions, yaws = [], [], []
    for _ in range(int(trajectory.duration / DT)):
        _run(ctl, 1)
        ks.append(ctl.regs.out_int[table.COUNTER_REGISTER])
        positions.append(ctl.arm.p.copy())
        yaws.append(_yaw(ctl, reference))
    ks = np.array(ks)
    moving = ks > start
    want = trajectory.position((ks[moving] - start) * DT)
    errors = np.linalg.norm(np.array(positions)[moving] - want[:, :3], axis=1)
    yaw_errors = np.abs(np.array(yaws)[moving] - want[:, 3])
    # the arm ramps through each corner's velocity step at 1 m/s^2 and the correction takes it back
    assert max(errors) < 2e-4 and np.sqrt(np.mean(np.square(errors))) < 5e-5
    assert max(yaw_errors) < 0.01
    states = _run(ctl, 200)
    assert table.DONE in states and ctl.runtime_state == ctl.STOPPED  # the program ended at the last row
    end = trajectory.position(trajectory.duration)[0]
    assert ctl.arm.p == pytest.approx(end[:3], abs=2e-4) and not ctl.arm.v.any()


def test_each_packet_reports_the_pose_measured_in_its_own_cycle(at_start):
    """The host maps the table's t = 0 to the packet whose counter is START, so the pose in the
    packet with counter k must be the table at (k - START) x DT: the pose the program measured in
    that cycle, before the speedl it then commanded moved the arm. A simulator that steps the arm
    before it reports stamps every pose one cycle early: at 10 mm/s the arm then reads 20 um ahead."""
    ctl, reference = at_start
    speed = 0.01
    line = Polyline([START[:3], (START[0] + 0.02, START[1], START[2])], speed=speed)
    ctl.start_program(table.PROGRAM, _program(line, reference))
    _run(ctl, 3)
    start = ctl.regs.out_int[table.COUNTER_REGISTER] + 10
    ctl.regs.in_int[table.START_REGISTER] = start
    pose, counter = ctl.output_getter("actual_TCP_pose"), ctl.output_getter(f"output_int_register_{table.COUNTER_REGISTER}")
    ks, xs = [], []
    for _ in range(int(line.duration / DT)):
        _run(ctl, 1)
        ks.append(counter())
        xs.append(pose()[0])
    t, x = (np.array(ks) - start) * DT, np.array(xs)
    at_rest = t <= 0  # the packet of cycle START still shows the arm where the program found it
    assert np.abs(x[at_rest] - START[0]).max() < 1e-9 and x[t == DT][0] > START[0]
    steady = (t >= 1.0) & (t <= line.duration - 0.1)  # the start's velocity step has decayed (1/GAIN = 0.2 s)
    error = x[steady] - line.position(t[steady])[:, 0]
    assert steady.sum() > 400 and np.abs(error).max() < 0.1 * speed * DT


def test_a_lease_that_runs_out_stops_the_arm(at_start):
    ctl, reference = at_start
    trajectory = square(START, side=0.01, speed=0.01, yaw_rate=0.2)
    ctl.start_program(table.PROGRAM, _program(trajectory, reference))
    ctl.regs.in_int[table.START_REGISTER] = 2
    _run(ctl, 500)  # 1 s in: moving at 1 cm/s
    assert np.linalg.norm(ctl.arm.v) == pytest.approx(0.01, rel=0.05)
    horizon = ctl.regs.out_int[table.COUNTER_REGISTER] + 100  # the host's last renewal, then silence
    ctl.regs.in_int[table.HORIZON_REGISTER] = horizon
    states = _run(ctl, 99, horizon_ahead=None)
    assert states[-1] == table.PLAYING and np.linalg.norm(ctl.arm.v) > 0.009  # on the table until the horizon
    states = _run(ctl, 3, horizon_ahead=None)
    assert states[-1] == table.STARVED
    _run(ctl, 12, horizon_ahead=None)  # stopl at 10 m/s^2 (rad/s^2): 0.2 rad/s is gone in 10 cycles
    assert not ctl.arm.v.any() and ctl.runtime_state == ctl.STOPPED


def test_a_negative_horizon_stops_the_arm_at_once(at_start):
    ctl, reference = at_start
    trajectory = square(START, side=0.01, speed=0.01, yaw_rate=0.2)
    ctl.start_program(table.PROGRAM, _program(trajectory, reference))
    ctl.regs.in_int[table.START_REGISTER] = 2
    _run(ctl, 500)
    ctl.regs.in_int[table.HORIZON_REGISTER] = -1
    ctl.tick()
    assert ctl.regs.out_int[table.STATE_REGISTER] == table.STOPPED
    for _ in range(12):
        ctl.tick()
    assert not ctl.arm.v.any() and ctl.runtime_state == ctl.STOPPED


def test_an_arm_held_back_is_stopped_by_the_program(at_start):
    ctl, reference = at_start
    trajectory = square(START, side=0.01, speed=0.01, yaw_rate=0.2)
    ctl.start_program(table.PROGRAM, _program(trajectory, reference))
    ctl.regs.in_int[table.START_REGISTER] = 2
    _run(ctl, 100)
    ctl.arm.set_pose(ctl.arm.p + [0.0, 0.0, 0.01], ctl.arm.r)  # 1 cm off the table: a collision, a hand
    states = _run(ctl, 2)
    assert states[-1] == table.BEHIND


def test_a_program_without_its_table_is_not_started(at_start):
    ctl, _ = at_start
    ctl.start_program(table.PROGRAM, "def rig_table():\n  DT = 0.002\nend\n")
    assert ctl.script is None and ctl.runtime_state == ctl.STOPPED


def test_a_trajectory_too_long_for_the_program_is_refused():
    long = square(START, side=0.2, speed=0.001, yaw_rate=0.0)
    with pytest.raises(StageError, match="mode=stream"):
        table.sample_table(long, np.zeros(3))
