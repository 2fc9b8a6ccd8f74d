"""Where a simulated camera sees the stage: the true pose of a simulated stage, else what the
(possibly simulated) controller reports, so hardware-in-the-loop runs image the real motion."""
from __future__ import annotations

from typing import Callable

import numpy as np

from drivers.interfaces import Stage


def pose_source_for(stage: Stage) -> Callable[[float], np.ndarray]:
    """pose(t) at exposure time t for the camera to image."""
    true_pose = getattr(stage, "true_pose", None)
    if true_pose is not None:
        return true_pose
    return ReportedPose(stage)


class ReportedPose:
    """The controller's latest reported pose, carried forward to the exposure time.

    A report is a few ms old when it arrives (RTDE streams every controller cycle; a POS? reply
    takes a round trip), and at the image speeds of the protocols a few ms is a visible velocity
    error. The velocity between the last two reports extrapolates it, for at most
    MAX_EXTRAPOLATION s. backward: also carry it back to a t before the report (a triggered
    exposure whose pose is asked for after the edge).

    A controller that plays the trajectory on its own clock (a PI wave: `stage.planned_pose`)
    says where the stage is meant to be at any t; the report's offset from that plan (the
    following error) is carried forward instead, for up to MAX_PREDICTION s. A busy host reads
    a wave's data recorder late, in bursts, and a velocity extrapolation capped at
    MAX_EXTRAPOLATION then imaged the stage where it had been, not where the controller had it.
    """

    MAX_EXTRAPOLATION = 0.05
    MAX_PREDICTION = 0.5  # s past the newest report a plan is followed; later, the stage is held there

    def __init__(self, stage: Stage, backward: bool = False):
        self.stage = stage
        self._earliest = -self.MAX_EXTRAPOLATION if backward else 0.0
        self._backward = backward
        self._previous = None
        self._latest = None

    def __call__(self, t: float) -> np.ndarray:
        sample = self.stage.actual()
        if self._latest is None or sample.t > self._latest.t:
            self._previous, self._latest = self._latest, sample
        latest = np.asarray(self._latest.pose, dtype=float)
        planned = self._planned(t)
        if planned is not None:
            return planned
        if self._previous is None:
            return latest
        span = self._latest.t - self._previous.t
        ahead = min(max(t - self._latest.t, self._earliest), self.MAX_EXTRAPOLATION)
        if not 0 < span <= 0.1:
            return latest
        velocity = (latest - np.asarray(self._previous.pose, dtype=float)) / span
        return latest + velocity * ahead

    def _planned(self, t: float) -> np.ndarray | None:
        """The plan at t plus the newest report's offset from the plan, or None without a plan."""
        plan = getattr(self.stage, "planned_pose", None)
        if plan is None:
            return None
        latest = self._latest
        reach = self.MAX_PREDICTION
        at = min(max(t, latest.t - (reach if self._backward else 0.0)), latest.t + reach)
        then, there = plan(latest.t), plan(at)
        if then is None or there is None:
            return None
        return np.asarray(latest.pose, dtype=float) + np.asarray(there, dtype=float) - np.asarray(then, dtype=float)
