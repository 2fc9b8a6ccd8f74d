"""A translation along x at a chosen speed, out and back: the protocol to vary in a campaign.

`rig run protocols/nanocube_translation_speed.py --vary speed_um_s=2,4,6 --repeat 2 --out-dir DIR`
runs it at each speed; PARAMS are the defaults, protocol() builds the run from them (rig.run.params).
"""
from rig.profiles import constant, dwell, ramp
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um, um_s

PARAMS = {"speed_um_s": 6.0, "leg_s": 2.0}
ACCEL = 1e-3  # m/s^2


def protocol(speed_um_s: float, leg_s: float) -> Protocol:
    v = um_s(speed_um_s, 0, 0)
    return Protocol(
        name="nanocube_translation_speed",
        description=f"{speed_um_s:g} um/s along +x for {leg_s:g} s, dwell, back",
        start=um(20, 50, 50),
        profile=(
            dwell(0.5, name="hold")
            + ramp((0, 0, 0), v, accel=ACCEL, name="accelerate")
            + constant(v, leg_s, name="forward")
            + ramp(v, (0, 0, 0), accel=ACCEL, name="decelerate")
            + dwell(1.0, name="stop")
            + ramp((0, 0, 0), -v, accel=ACCEL, name="accelerate back")
            + constant(-v, leg_s, name="back")
            + ramp(-v, (0, 0, 0), accel=ACCEL, name="decelerate back")
            + dwell(0.5, name="hold end")
        ),
        capture=Capture(width=320, height=240, fps=30.0, scale=2.0e6, look_at=um(32, 50)),
        estimator=EstimatorSpec("smo", model="translation", settings={"tau_p": 0.1}),
    )


PROTOCOL = protocol(**PARAMS)
