"""A UR robot carries a plate with two marks around a 5 cm square at 1 cm/s while yawing.

Each side turns the plate at 0.2 rad/s (alternating sense), so the camera above sees true rigid
planar motion: the rigid model should find omega = +/-0.2 rad/s and b from the translation.
Run it against the simulated controller: `rig sim ur` in one terminal, then
`rig run protocols/ur_rigid_square.py --stage ur:127.0.0.1 --realtime`; add
`--camera sim?trigger=stage` for frames fired by the controller's digital output. It names its
tracker (marks): `auto` would look at the camera's first frames before anything moves, and a
camera fired by the stage has none until the stage runs.
"""
from rig.profiles import Profile, constant, dwell, ramp
from rig.protocol import Capture, EstimatorSpec, Protocol

SIDE = 0.05  # m
SPEED = 0.01  # m/s
YAW_RATE = 0.2  # rad/s
ACCEL_TIME = 0.25  # s to reach speed (0.04 m/s^2, 0.8 rad/s^2)
START = (0.40, -0.10, 0.30, 0.0)  # TCP pose in the robot base frame [m, m, m, rad]


def side(direction: tuple[float, float], yaw: float, name: str) -> Profile:
    v = (SPEED * direction[0], SPEED * direction[1], 0.0, yaw)
    cruise = SIDE / SPEED - ACCEL_TIME  # the two half-speed ramps make up the rest of the side
    return (ramp((0, 0, 0, 0), v, duration=ACCEL_TIME, name=f"{name}:accelerate")
            + constant(v, cruise, name=name)
            + ramp(v, (0, 0, 0, 0), duration=ACCEL_TIME, name=f"{name}:decelerate"))


PROTOCOL = Protocol(
    name="ur_rigid_square",
    description="5 cm square at 1 cm/s with +/-0.2 rad/s yaw per side, two marks, rigid model",
    start=START,
    profile=(dwell(0.5, name="hold") + side((1, 0), YAW_RATE, "+x") + side((0, 1), -YAW_RATE, "+y")
             + side((-1, 0), YAW_RATE, "-x") + side((0, -1), -YAW_RATE, "-y") + dwell(0.5, name="hold end")),
    capture=Capture(width=320, height=240, fps=30.0, markers=((-0.015, 0.0), (0.015, 0.0)),
                    scale=2000.0, look_at=(0.425, -0.075), marker_radius_px=5.0,
                    features={"tracker": "marks"}),
    estimator=EstimatorSpec("smo", model="rigid", settings={"tau_p": 0.1}),
)
