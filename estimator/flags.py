"""The flag names an estimate can carry, spelled once: the estimator's own and the tracker's (a
frame whose points are not a clean continuation). The log holds them as text; the verdict counts them."""

WARMING_UP = "warming_up"  # not yet informed by enough data (first frame, reaching, filters settling)
ILL_CONDITIONED = "ill_conditioned"  # point geometry makes the solve unreliable: value held
SLIDING_LOST = "sliding_lost"  # observer error far beyond its sliding band: gain too low, value suspect
NO_FEATURES = "no_features"  # no points (None, empty or NaN rows) this frame: value held
TOO_FEW_POINTS = "too_few_points"  # fewer points than the model (or the tracker) needs: value held
ESTIMATOR_FLAGS = (WARMING_UP, ILL_CONDITIONED, SLIDING_LOST, NO_FEATURES, TOO_FEW_POINTS)

TRACKING_LOST = "tracking_lost"  # the tracker has no lock this frame
TRACKING_REACQUIRED = "tracking_reacquired"  # every point tracked again after a loss (points may jump)
CHOICE_CONTESTED = "choice_contested"  # auto's runner-up tracker explained the frame better than its choice
TRACKER_FLAGS = (TRACKING_LOST, TRACKING_REACQUIRED, TOO_FEW_POINTS, CHOICE_CONTESTED)
