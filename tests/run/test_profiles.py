"""Profiles are exact: closed-form positions integrate the velocities, limits are found, errors are clear."""
import math

import numpy as np
import pytest

from drivers.interfaces import LimitError, StageLimits
from rig.run.profiles import circle, circle_start, constant, dwell, ramp, sine, trapezoid
from rig.run.stage_limits import check_profile
from rig.core.units import um, um_s

NANOCUBE = StageLimits((0, 0, 0), (100e-6,) * 3, (1e-3,) * 3, (0.5,) * 3)


def _integrates(profile, n=200_001):
    """The closed-form displacement equals the integral of the closed-form velocity (m)."""
    t = np.linspace(0.0, profile.duration, n)
    v = profile.velocity(t)
    integral = np.concatenate([np.zeros((1, 4)), np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)])
    return np.max(np.abs(integral - profile.displacement(t)))


def test_constant_dwell_ramp_sequence_positions():
    v = um_s(6, 0, 0)
    p = ramp((0, 0, 0), v, accel=1e-3) + constant(v, 4.0) + ramp(v, (0, 0, 0), accel=1e-3) + dwell(2.0)
    assert p.duration == pytest.approx(6.012)
    end = p.displacement([p.duration])[0]
    # 4 s at 6 um/s plus two 6 ms ramps at half speed
    assert end[0] == pytest.approx(24e-6 + 2 * 0.5 * 6e-6 * 0.006, rel=1e-12)
    assert np.allclose(p.velocity([3.0])[0], [6e-6, 0, 0, 0])
    assert np.allclose(p.velocity([5.0])[0], 0)
    assert _integrates(p) < 1e-9
    assert p.velocity_jumps() == []


def test_circle_is_a_circle_about_its_centre():
    centre = um(50, 50, 50)
    c = circle(um(10), math.pi, revolutions=3, spin_up=0.5)
    start = circle_start(centre, um(10))
    t = np.linspace(0, c.duration, 5001)
    pos = c.from_start(start).position(t)
    r = np.hypot(pos[:, 0] - centre[0], pos[:, 1] - centre[1])
    assert np.allclose(r, 10e-6, atol=1e-15)
    assert _integrates(c) < 1e-9
    assert c.duration == pytest.approx(1.0 + 6.0)
    full = c.velocity([1.0])[0]
    assert np.hypot(full[0], full[1]) == pytest.approx(10e-6 * math.pi)
    # counter-clockwise: starting at +x of the centre, the stage first moves towards +y
    assert pos[50, 1] > centre[1]
    assert c.velocity_jumps() == []


def test_sine_starts_and_ends_at_rest():
    s = sine(um_s(5, 0, 0), 2.0, cycles=3).as_profile()
    assert s.velocity_jumps() == []
    assert _integrates(s) < 1e-9
    assert s.max_speed()[0] == pytest.approx(5e-6, rel=1e-6)
    assert s.max_acceleration()[0] == pytest.approx(5e-6 * 2 * math.pi * 2.0)


def test_trapezoid_and_repeat():
    t = trapezoid(um_s(0, 10, 0), 1.0, accel=1e-4)
    assert t.duration == pytest.approx(1.2)
    assert (t * 2).duration == pytest.approx(2.4)
    assert t.velocity_jumps() == []


def test_vectorised_over_t():
    p = constant(um_s(1, 2, 3), 2.0) + dwell(1.0)
    t = np.array([0.0, 0.5, 1.5, 2.5, 10.0])
    d = p.displacement(t)
    assert d.shape == (5, 4)
    assert np.allclose(d[-1], d[-2])  # held after the end
    assert np.allclose(p.velocity(t)[-1], 0)


@pytest.mark.parametrize("bad, needle", [
    (lambda: constant((1, 2, 3, 4, 5), 1.0), "1 to 4 components"),
    (lambda: constant((1, 0), -1.0), "positive number of seconds"),
    (lambda: ramp((0,), (1e-6,)), "exactly one of accel= or duration="),
    (lambda: circle(um(10), math.pi, revolutions=1, direction="left"), "direction"),
    (lambda: circle(-1.0, 1.0, revolutions=1), "positive"),
])
def test_bad_profiles_name_the_fault(bad, needle):
    with pytest.raises(ValueError, match=needle):
        bad()


def test_safety_travel_velocity_acceleration_jump():
    ok = ramp((0,), um_s(6), accel=1e-3) + constant(um_s(6), 1.0) + ramp(um_s(6), (0,), accel=1e-3)
    check_profile(ok, np.array([20e-6, 50e-6, 50e-6, 0]), NANOCUBE)
    with pytest.raises(LimitError, match=r"x reaches .* outside the stage travel 0.000..100.000 um"):
        check_profile(ok, np.array([95e-6, 50e-6, 50e-6, 0]), NANOCUBE)
    fast = ramp((0,), (2e-3,), accel=0.1) + ramp((2e-3,), (0,), accel=0.1)
    with pytest.raises(LimitError, match="velocity 2000.000 um/s exceeds the stage limit 1000.000 um/s"):
        check_profile(fast, np.array([0.0, 50e-6, 50e-6, 0]), NANOCUBE)
    with pytest.raises(LimitError, match="acceleration"):
        check_profile(ramp((0,), (1e-6,), accel=1.0) + ramp((1e-6,), (0,), accel=1.0),
                      np.array([50e-6, 50e-6, 50e-6, 0]), NANOCUBE)
    with pytest.raises(LimitError, match=r"velocity jumps by 6.000 um/s at t=0.000 s"):
        check_profile(constant(um_s(6), 1.0), np.array([20e-6, 50e-6, 50e-6, 0]), NANOCUBE)
    with pytest.raises(LimitError, match="no yaw axis"):
        check_profile(ramp((0, 0, 0, 0), (0, 0, 0, 0.1), duration=1.0) + ramp((0, 0, 0, 0.1), (0,), duration=1.0),
                      np.array([50e-6, 50e-6, 50e-6, 0]), NANOCUBE)
