"""Trackers for real scenes: frames -> fixed-identity image-plane points plus a per-frame state.

`marks` (dark or bright discs), `tip` (the apex of a dark elongated object cut by the image
border), `texture` (corner features carrying virtual points by a robust warp) and `auto` (picks
one from the first frames). Build them by name with estimator.trackers.registry.make_tracker.
"""
