"""Thesis section 5.1.3: a circle of radius 10 um at pi rad/s, counter-clockwise, 4 revolutions.

The camera looks at the circle's centre, so the rotation model (omega about the image-plane
origin) should see omega = +pi rad/s. A 0.5 s spin-up starts the motion from rest.
"""
import math

from rig.profiles import circle, circle_start, dwell
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um

CENTRE = um(50, 50, 50)
RADIUS = um(10)

PROTOCOL = Protocol(
    name="nanocube_circle",
    description="r = 10 um circle at pi rad/s counter-clockwise, 4 revolutions (thesis 5.1.3)",
    start=circle_start(CENTRE, RADIUS, phase=0.0),
    profile=circle(RADIUS, math.pi, revolutions=4, direction="ccw", spin_up=0.5) + dwell(0.5, name="hold end"),
    capture=Capture(width=320, height=240, fps=30.0, scene="tip", features={"tracker": "auto"},
                    scale=2.0e6, look_at=CENTRE[:2]),
    estimator=EstimatorSpec("smo", model="rotation", settings={"tau_p": 0.1}),
)
