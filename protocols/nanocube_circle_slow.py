"""Thesis Fig. 5.10: the r = 10 um circle at pi/5 rad/s counter-clockwise, one revolution."""
import math

from rig.profiles import circle, circle_start, dwell
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um

CENTRE = um(50, 50, 50)
RADIUS = um(10)

PROTOCOL = Protocol(
    name="nanocube_circle_slow",
    description="r = 10 um circle at pi/5 rad/s counter-clockwise, one revolution (thesis Fig. 5.10)",
    start=circle_start(CENTRE, RADIUS, phase=0.0),
    profile=circle(RADIUS, math.pi / 5, revolutions=1, direction="ccw", spin_up=0.5) + dwell(0.5, name="hold end"),
    capture=Capture(width=320, height=240, fps=30.0, scene="tip", features={"tracker": "auto"},
                    scale=2.0e6, look_at=CENTRE[:2]),
    estimator=EstimatorSpec("smo", model="rotation", settings={"tau_p": 0.1}),
)
