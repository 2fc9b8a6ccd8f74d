"""What a tracker says about each frame, and the error for a model a track cannot support.

The state makes failure visible: the points alone (NaN rows) cannot say whether a tracker has not
found its target yet, lost it, found fewer marks than asked for, or rejected outliers.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from estimator import flags
from ground.errors import BadInput

LOCKED = "locked"  # every point tracked, as in the frame before
REACQUIRED = "reacquired"  # every point tracked again after a loss (a new lock: points may jump)
LOST = "lost"  # no point this frame (not found yet, or lost)
TOO_FEW_POINTS = flags.TOO_FEW_POINTS  # some points, or fewer candidates than the tracker needs
STATUSES = (LOCKED, REACQUIRED, LOST, TOO_FEW_POINTS)

# estimator flags for the frames whose points are not a clean continuation
TRACKING_LOST, TRACKING_REACQUIRED = flags.TRACKING_LOST, flags.TRACKING_REACQUIRED
CHOICE_CONTESTED = flags.CHOICE_CONTESTED
_FLAGS = {LOCKED: (), REACQUIRED: (TRACKING_REACQUIRED,), LOST: (TRACKING_LOST,),
          TOO_FEW_POINTS: (TRACKING_LOST, flags.TOO_FEW_POINTS)}


class UnsupportedModel(BadInput):
    """A motion model the track cannot support (too few points, or a tracker that cannot see it)."""


@dataclass(frozen=True)
class TrackState:
    """One frame's tracking outcome; `as_dict()` is what goes into the log's /features record.

    points: rows of the output that are finite; wanted: rows the tracker outputs; found: candidates
    seen this frame (marks: dark blobs, texture: features that survived the forward-backward
    check, tip: 1 when the apex matched); inliers / outliers: features kept / rejected by the
    robust fit (texture) or the forward-backward check; score: the tracker's match quality
    (tip: normalised cross-correlation; texture: inlier fraction; NaN when none); contested:
    `auto`'s runner-up, tracked beside its choice, puts the target more than CONTEST_PX from where
    the choice does (estimator.trackers.auto): the evidence that the choice may be the wrong layer.
    """

    tracker: str
    status: str
    points: int
    wanted: int
    found: int = 0
    inliers: int = 0
    outliers: int = 0
    score: float = float("nan")
    reason: str = ""
    contested: bool = False

    def as_dict(self) -> dict:
        d = asdict(self)
        d["score"] = None if d["score"] != d["score"] else round(float(d["score"]), 6)
        return d

    @property
    def flags(self) -> tuple[str, ...]:
        """Flags for the estimate of this frame (empty when locked)."""
        return _FLAGS[self.status] + ((CHOICE_CONTESTED,) if self.contested else ())


class StatusKeeper:
    """Turns per-frame results into statuses, remembering whether a lock was had and lost."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._locked_before = False  # some frame had every point
        self._complete_last = False  # the previous frame had every point

    def next(self, tracker: str, points: int, wanted: int, *, too_few: bool = False, found: int = 0,
             inliers: int = 0, outliers: int = 0, score: float = float("nan"), reason: str = "") -> TrackState:
        """The state of a frame with `points` of `wanted` rows tracked; too_few: the tracker found
        fewer candidates than it needs (reported as such rather than as plainly lost)."""
        if points >= wanted > 0:
            status = REACQUIRED if self._locked_before and not self._complete_last else LOCKED
            self._locked_before = self._complete_last = True
        else:
            status = TOO_FEW_POINTS if (points > 0 or too_few) else LOST
            self._complete_last = False
        return TrackState(tracker, status, int(points), int(wanted), int(found), int(inliers), int(outliers),
                          float(score), reason)
