"""Thesis section 5.1.2: the NanoCube moves along x at 6 um/s, stops, and comes back at 6 um/s.

The estimator should see b1 = +/-(6 um/s x scale) px/s, b2 ~ 0, and zero while dwelling.
Short 1 mm/s^2 ramps (6 ms) replace the thesis's velocity steps so the stage limits are respected.
"""
from rig.profiles import constant, dwell, ramp
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um, um_s

V = um_s(6, 0, 0)
ACCEL = 1e-3  # m/s^2

PROTOCOL = Protocol(
    name="nanocube_translation_x",
    description="6 um/s along +x for 4 s, dwell 2 s, 6 um/s along -x for 4 s (thesis 5.1.2)",
    start=um(20, 50, 50),
    profile=(
        dwell(1.0, name="hold")
        + ramp((0, 0, 0), V, accel=ACCEL, name="accelerate")
        + constant(V, 4.0, name="forward")
        + ramp(V, (0, 0, 0), accel=ACCEL, name="decelerate")
        + dwell(2.0, name="stop")
        + ramp((0, 0, 0), -V, accel=ACCEL, name="accelerate back")
        + constant(-V, 4.0, name="back")
        + ramp(-V, (0, 0, 0), accel=ACCEL, name="decelerate back")
        + dwell(1.0, name="hold end")
    ),
    capture=Capture(width=320, height=240, fps=30.0, scene="tip", features={"tracker": "auto"},
                    scale=2.0e6, look_at=um(32, 50)),
    estimator=EstimatorSpec("smo", model="translation", settings={"tau_p": 0.1}),
)
