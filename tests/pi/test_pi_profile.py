"""Pure parts of the PI driver: wave/recorder timing and trajectory checks (no controller)."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.interfaces import LimitError, StageLimits
from drivers.pi_gcs.profile import check_trajectory, rate_divider
from tests.helpers.pi_trajectories import Line

LIMITS = StageLimits((0.0,) * 3, (100e-6,) * 3, (1e-3,) * 3, (0.5,) * 3)


@pytest.mark.parametrize("duration, rate, max_points, divider, points", [
    (2.0, 100.0, 65536, 200, 201),    # 10 ms per point = 200 servo cycles of 50 us
    (0.0, 100.0, 65536, 200, 1),
    (1.0, 1e6, 65536, 1, 20001),      # never faster than one point per servo cycle
    (1000.0, 100.0, 65536, 306, 65361),  # too long for one table: coarser points
])
def test_rate_divider(duration, rate, max_points, divider, points):
    assert rate_divider(duration, 50e-6, rate, max_points) == (divider, points)
    assert points <= max_points and (points - 1) * divider * 50e-6 >= duration - 1e-12


class Broken(Line):
    def __init__(self, position):
        super().__init__([0, 0, 0], [0, 0, 0], 1.0)
        self._position = position

    def position(self, t):
        return self._position(np.asarray(t))


@pytest.mark.parametrize("trajectory, message", [
    (Broken(lambda t: np.zeros((t.size, 3))), "position returned shape \\(1001, 3\\), expected \\(1001, 4\\)"),
    (Broken(lambda t: np.full((t.size, 4), np.nan)), "non-finite"),
    (Line([1e-6, 1e-6, 1e-6], [0, 0, 0], float("inf")), "not a finite, non-negative time"),
])
def test_check_rejects_malformed_trajectories(trajectory, message):
    with pytest.raises(LimitError, match=message):
        check_trajectory(trajectory, LIMITS, "pi")


def test_check_accepts_a_trajectory_on_the_travel_boundary():
    check_trajectory(Line([0.0, 100e-6, 50e-6], [1e-3, -1e-3, 0], 0.1), LIMITS, "pi")
