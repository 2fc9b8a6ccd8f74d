"""URStage.check() and the constructor's argument checks: pure, no controller needed."""
from __future__ import annotations

import pytest

from drivers.clock import MonotonicClock
from drivers.interfaces import LimitError
from drivers.ur import URStage
from tests.helpers.ur_trajectories import Polyline, square

WORKSPACE = ((0.2, -0.2, 0.2), (0.7, 0.4, 0.6))
START = (0.45, 0.10, 0.40, 0.0)


@pytest.fixture
def stage() -> URStage:
    return URStage("127.0.0.1", MonotonicClock(), workspace=WORKSPACE, max_speed=0.1, max_accel=1.0,
                   max_yaw_rate=0.5)


def test_square_with_yaw_passes(stage):
    stage.check(square(START, side=0.05, speed=0.01, yaw_rate=0.2))


def test_leaving_the_workspace_is_refused(stage):
    with pytest.raises(LimitError, match=r"y = 0\.4002 m at t = 3\.002 s is above the workspace limit 0\.4000 m"):
        stage.check(Polyline([START[:3], (0.45, 0.41, 0.40)], speed=0.1))


def test_too_fast_is_refused(stage):
    with pytest.raises(LimitError, match=r"speed 0\.1500 m/s at t = 0\.000 s exceeds max_speed 0\.1 m/s"):
        stage.check(Polyline([START[:3], (0.55, 0.10, 0.40)], speed=0.15))


def test_yaw_rate_is_refused(stage):
    with pytest.raises(LimitError, match="yaw rate 0.6000 rad/s .* exceeds max_yaw_rate 0.5 rad/s"):
        stage.check(square(START, side=0.05, speed=0.01, yaw_rate=0.6))


def test_acceleration_is_refused_as_following_lag(stage):
    # from rest straight to 0.099 m/s: ramping at 1 m/s^2 lags 0.099^2 / 2 = 4.9 mm (4.8 in 2 ms steps)
    with pytest.raises(LimitError, match=r"more acceleration than max_accel 1 m/s\^2.*lag up to 4\.8\d mm"):
        stage.check(Polyline([START[:3], (0.55, 0.10, 0.40)], speed=0.099))


def test_yaw_rate_step_is_refused_but_a_ramp_passes(stage):
    with pytest.raises(LimitError, match="mrad"):
        stage.check(square(START, side=0.05, speed=0.01, yaw_rate=0.2, yaw_ramp=0.0))  # 20 mrad lag
    stage.check(square(START, side=0.05, speed=0.01, yaw_rate=0.2, yaw_ramp=0.25))


def test_small_velocity_steps_pass(stage):
    # 1 cm/s corners: the ramp at 1 m/s^2 lags 0.1 mm at most, within the 0.5 mm allowed
    stage.check(square(START, side=0.05, speed=0.01, yaw_rate=0.0, yaw_ramp=0.0))


def test_non_finite_trajectory_is_refused(stage):
    class Broken(Polyline):
        def position(self, t):
            out = super().position(t)
            out[-1, 0] = float("nan")
            return out

    with pytest.raises(LimitError, match="non-finite"):
        stage.check(Broken([START[:3], (0.46, 0.10, 0.40)], speed=0.01))


@pytest.mark.parametrize("kw, message", [
    ({"max_speed": 0.0}, "max_speed must be a positive number"),
    ({"frequency": float("nan")}, "frequency must be a positive number"),
    ({"workspace": ((0, 0, 0), (1, -1, 1))}, "workspace must be"),
    ({"base_pose": (0.1, 0.2, 0.3)}, "base_pose must be a UR pose"),
])
def test_bad_arguments(kw, message):
    with pytest.raises(ValueError, match=message):
        URStage("127.0.0.1", MonotonicClock(), **kw)


def test_limits_report_the_settings(stage):
    limits = stage.limits()
    assert (limits.travel_min, limits.travel_max) == WORKSPACE
    assert limits.max_velocity == (0.1, 0.1, 0.1) and limits.max_acceleration == (1.0, 1.0, 1.0)
    assert limits.max_yaw_rate == 0.5 and limits.max_yaw_acceleration == 1.0
