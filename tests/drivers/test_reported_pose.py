"""Where a simulated camera images a real (or simulated) controller's stage from its reports."""
from __future__ import annotations

import numpy as np

from drivers.interfaces import StageSample
from drivers.sim.reported_pose import ReportedPose

SPEED = 50e-6  # m/s along x


class LateReports:
    """A stage moving at SPEED along x since t = 0 whose reports arrive `stale` s late, as a busy
    host's reads of a wave's data recorder do; with a plan, it says where the wave puts it."""

    def __init__(self, stale: float, planned: bool, following_error: float = 0.2e-6):
        self.now, self.stale, self.error = 0.0, stale, following_error
        if planned:
            self.planned_pose = lambda t: np.array([SPEED * t, 0.0, 0.0, 0.0])

    def actual(self) -> StageSample:
        t = self.now - self.stale
        return StageSample(t, (SPEED * t - self.error, 0.0, 0.0, 0.0))


def imaged(stage: LateReports, t: float, backward: bool = False) -> float:
    pose = ReportedPose(stage, backward)
    for step in (t - 0.02, t - 0.01, t):  # a few frames: two reports give a velocity
        stage.now = step
        x = pose(step)[0]
    return x


def test_late_reports_of_a_planned_wave_image_where_the_controller_has_the_stage():
    true_x = SPEED * 1.0 - 0.2e-6  # at t = 1 s, behind the plan by the following error
    planned = imaged(LateReports(stale=0.3, planned=True), 1.0)
    assert abs(planned - true_x) < 1e-9
    # without a plan the report can be carried only MAX_EXTRAPOLATION forward: 0.25 s short
    unplanned = imaged(LateReports(stale=0.3, planned=False), 1.0)
    assert abs(unplanned - true_x) > 0.2 * SPEED


def test_a_plan_is_followed_only_so_far_past_the_newest_report():
    stage = LateReports(stale=2.0, planned=True)
    x = imaged(stage, 3.0)
    newest = 1.0  # the report's time
    assert abs(x - (SPEED * (newest + ReportedPose.MAX_PREDICTION) - 0.2e-6)) < 1e-9


def test_a_triggered_exposure_before_the_report_is_carried_back_along_the_plan():
    stage = LateReports(stale=0.0, planned=True)
    stage.now = 1.0
    pose = ReportedPose(stage, backward=True)
    assert abs(pose(0.9)[0] - (SPEED * 0.9 - 0.2e-6)) < 1e-9
