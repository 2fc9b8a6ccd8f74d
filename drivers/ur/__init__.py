"""UR driver: a Universal Robots arm over RTDE (`ur:HOST`).

stage: URStage, the drivers.interfaces.Stage implementation (connection lifecycle and the control
state machine); limits: what the arm can follow; preflight: the socket handshake before ur_rtde;
rotations: rotation-vector maths. The clock offset tracker is drivers.clock_offset.
"""
from drivers.ur.stage import URStage

__all__ = ["URStage"]
