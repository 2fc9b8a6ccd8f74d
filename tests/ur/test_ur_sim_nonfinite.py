"""The simulated UR controller refuses non-finite values as a real one does: a command whose
parameters hold NaN or inf stops the program (protective stop) and the arm keeps a finite pose."""
from __future__ import annotations

import math

import pytest

from simulators.ur_sim.robot import Arm
from simulators.ur_sim.script import ControlScript, Registers


@pytest.mark.parametrize("cmd, index", [(10, 0), (10, 6), (9, 2), (24, 5), (3, 7), (15, 0), (33, 0)])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_parameter_is_a_protective_stop_and_the_pose_stays_finite(cmd, index, bad):
    arm, regs, stops = Arm(), Registers(), []
    script = ControlScript(arm, regs, 0, 0, stops.append, lambda msg: None)
    before = arm.pose()
    regs.in_double[:10] = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.1]
    regs.in_double[index] = bad
    regs.in_int[0] = cmd
    script.cycle()
    for _ in range(50):
        arm.step(0.002)
    assert stops and f"input_double_register_{index} is not a finite number" in stops[0]
    assert all(math.isfinite(v) for v in arm.pose() + arm.speed())
    assert arm.pose() == before  # nothing moved


def test_finite_speedl_moves():
    arm, regs, stops = Arm(), Registers(), []
    script = ControlScript(arm, regs, 0, 0, stops.append, lambda msg: None)
    before = arm.pose()
    regs.in_double[:7] = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]
    regs.in_int[0] = 10
    script.cycle()
    for _ in range(50):
        arm.step(0.002)
    assert not stops and arm.pose()[0] > before[0]
