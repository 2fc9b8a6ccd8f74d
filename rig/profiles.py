"""Velocity profiles, under the name protocol scripts import (the code: rig.run.profiles)."""
from rig.run.profiles import (Arc, BoundTrajectory, Profile, Ramp, Segment, Sine, circle, circle_start, constant,
                              dwell, ramp, sine, trapezoid)

__all__ = ["Arc", "BoundTrajectory", "Profile", "Ramp", "Segment", "Sine", "circle", "circle_start", "constant",
           "dwell", "ramp", "sine", "trapezoid"]
