"""A time-varying velocity: the NanoCube swings along y with a 0.5 Hz sinusoidal velocity of
8 um/s peak, for 4 periods; the translation model should follow b2(t) with the observer's lag."""
from rig.profiles import dwell, sine
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um, um_s

PROTOCOL = Protocol(
    name="nanocube_sine_y",
    description="sinusoidal velocity along y, 8 um/s peak at 0.5 Hz, 4 periods",
    start=um(50, 45, 50),
    profile=dwell(1.0, name="hold") + sine(um_s(0, 8, 0), 0.5, cycles=4, name="sine") + dwell(1.0, name="hold end"),
    capture=Capture(width=320, height=240, fps=30.0, scale=2.0e6, look_at=um(50, 50)),
    estimator=EstimatorSpec("smo", model="translation", settings={"tau_p": 0.02}),
)
