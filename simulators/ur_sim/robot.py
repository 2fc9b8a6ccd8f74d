"""The simulated arm: joint and TCP state, and the motions URScript commands start.

One `Arm.step(dt)` per controller cycle (2 ms). Cartesian motions (speedl, movel, servo to a pose,
stopl) move the TCP and the joints follow by inverse kinematics; joint motions (speedj, stopj)
move the joints and the TCP follows. Velocities in the base frame: linear m/s, angular rad/s as a
vector (so a rotation about base z is [0, 0, wz]); the TCP rotates about its own point, as UR's
speedl does.

Like speedl's optional aRot, angular acceleration uses the same number as the linear one (a in
m/s^2 is taken as rad/s^2 for rotation).
"""
from __future__ import annotations

import math

import numpy as np

from simulators.ur_sim import kinematics as kin

# IK residual (m + rad) above which a Cartesian target counts as unreachable -> protective stop
UNREACHABLE = 1e-4


def _approach(current: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """Move `current` toward `target` by at most `max_step` (Euclidean norm)."""
    diff = target - current
    n = float(np.linalg.norm(diff))
    if n <= max_step:
        return target.copy()
    return current + diff * (max_step / n)


def _approach_leading(current: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """Joint-space version: the leading joint changes by at most `max_step`, the others in step."""
    diff = target - current
    n = float(np.max(np.abs(diff)))
    if n <= max_step:
        return target.copy()
    return current + diff * (max_step / n)


class Motion:
    """What the arm is doing; `done` once it has finished (a stop that reached rest, a move's end)."""

    cartesian = True
    done = False

    def step(self, arm: "Arm", dt: float) -> None:
        raise NotImplementedError


class Idle(Motion):
    done = True

    def step(self, arm, dt):
        arm.v[:] = 0.0
        arm.w[:] = 0.0


class SpeedL(Motion):
    """speedl: ramp the TCP velocity to (v, w) at `accel`, then hold it until replaced."""

    def __init__(self, velocity, accel: float):
        self.set(velocity, accel)

    def set(self, velocity, accel: float) -> None:
        self.v_target = np.array(velocity[:3], dtype=float)
        self.w_target = np.array(velocity[3:6], dtype=float)
        self.accel = max(float(accel), 1e-9)

    def step(self, arm, dt):
        arm.v = _approach(arm.v, self.v_target, self.accel * dt)
        arm.w = _approach(arm.w, self.w_target, self.accel * dt)
        arm.integrate(dt)


class StopL(Motion):
    """stopl / speedStop after speedl: decelerate the TCP to rest at `decel`."""

    def __init__(self, decel: float):
        self.decel = max(float(decel), 1e-9)

    def step(self, arm, dt):
        zero = np.zeros(3)
        arm.v = _approach(arm.v, zero, self.decel * dt)
        arm.w = _approach(arm.w, zero, self.decel * dt)
        arm.integrate(dt)
        self.done = not (arm.v.any() or arm.w.any())


class SpeedJ(Motion):
    """speedj: ramp the joint velocities to qd at `accel` (leading joint), then hold."""

    cartesian = False

    def __init__(self, qd, accel: float):
        self.set(qd, accel)

    def set(self, qd, accel: float) -> None:
        self.qd_target = np.array(qd[:6], dtype=float)
        self.accel = max(float(accel), 1e-9)

    def step(self, arm, dt):
        arm.qd = _approach_leading(arm.qd, self.qd_target, self.accel * dt)
        arm.integrate_joints(dt)


class StopJ(Motion):
    """stopj / speedStop after speedj: decelerate the joints to rest."""

    cartesian = False

    def __init__(self, decel: float):
        self.decel = max(float(decel), 1e-9)

    def step(self, arm, dt):
        arm.qd = _approach_leading(arm.qd, np.zeros(6), self.decel * dt)
        arm.integrate_joints(dt)
        self.done = not arm.qd.any()


class MoveL(Motion):
    """movel: straight line to a pose with a trapezoidal speed profile (speed, accel).

    Position and orientation are interpolated with one path parameter; the path length is the
    larger of the distance (m) and the rotation angle (rad), so whichever is longer moves at `speed`.
    """

    def __init__(self, arm: "Arm", pose, speed: float, accel: float):
        self.p0 = arm.p.copy()
        self.r0 = arm.r.copy()
        self.dp = np.asarray(pose[:3], dtype=float) - self.p0
        self.drot = kin.matrix_to_rotvec(kin.rotvec_to_matrix(pose[3:6]) @ self.r0.T)
        length = max(float(np.linalg.norm(self.dp)), float(np.linalg.norm(self.drot)))
        self.length = length
        speed, accel = max(float(speed), 1e-9), max(float(accel), 1e-9)
        if length * accel < speed * speed:  # triangular: never reaches `speed`
            self.t_acc = math.sqrt(length / accel)
            self.v_peak = accel * self.t_acc
            self.duration = 2.0 * self.t_acc
        else:
            self.t_acc = speed / accel
            self.v_peak = speed
            self.duration = length / speed + self.t_acc
        self.accel = accel
        self.t = 0.0
        self.done = length == 0.0

    def _progress(self, t: float) -> tuple[float, float]:
        """Distance along the path and its rate at time t."""
        a, ta, vp, total = self.accel, self.t_acc, self.v_peak, self.duration
        if t <= 0:
            return 0.0, 0.0
        if t >= total:
            return self.length, 0.0
        if t < ta:
            return 0.5 * a * t * t, a * t
        if t <= total - ta:
            return 0.5 * a * ta * ta + vp * (t - ta), vp
        rest = total - t
        return self.length - 0.5 * a * rest * rest, a * rest

    def step(self, arm, dt):
        if self.done:
            arm.v[:] = 0.0
            arm.w[:] = 0.0
            return
        self.t += dt
        s, rate = self._progress(self.t)
        frac, frac_rate = s / self.length, rate / self.length
        arm.set_pose(self.p0 + self.dp * frac, kin.rotvec_to_matrix(self.drot * frac) @ self.r0)
        arm.v = self.dp * frac_rate
        arm.w = self.drot * frac_rate
        self.done = self.t >= self.duration


class ServoL(Motion):
    """servoL: follow the latest target pose as a first-order lag with time constant lookahead."""

    def __init__(self, pose, lookahead: float):
        self.set(pose, lookahead)

    def set(self, pose, lookahead: float) -> None:
        self.p_target = np.asarray(pose[:3], dtype=float)
        self.r_target = kin.rotvec_to_matrix(pose[3:6])
        self.lookahead = max(float(lookahead), 1e-3)

    def step(self, arm, dt):
        frac = min(1.0, dt / self.lookahead)
        dp = (self.p_target - arm.p) * frac
        drot = kin.matrix_to_rotvec(self.r_target @ arm.r.T) * frac
        arm.set_pose(arm.p + dp, kin.rotvec_to_matrix(drot) @ arm.r)
        arm.v = dp / dt
        arm.w = drot / dt


class Arm:
    """Joint angles, TCP pose and velocity; `fault` names why the arm could not move (IK failure)."""

    def __init__(self, q0=kin.HOME_Q):
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(6)
        self.p, self.r, _ = kin.forward(self.q)
        self.v = np.zeros(3)
        self.w = np.zeros(3)
        self.motion: Motion = Idle()
        self.fault: str | None = None
        self._pose_moved = False

    # -- state updates used by the motions -----------------------------------------------------
    def integrate(self, dt: float) -> None:
        """Advance the TCP by the current (v, w) for dt."""
        self.set_pose(self.p + self.v * dt, kin.rotvec_to_matrix(self.w * dt) @ self.r)

    def set_pose(self, p: np.ndarray, r: np.ndarray) -> None:
        self.p = p
        self.r = r
        self._pose_moved = True

    def integrate_joints(self, dt: float) -> None:
        self.q = self.q + self.qd * dt
        p, r, _ = kin.forward(self.q)
        self.v = (p - self.p) / dt
        self.w = kin.matrix_to_rotvec(r @ self.r.T) / dt
        self.p, self.r = p, r

    # -- the controller's interface ------------------------------------------------------------
    def start(self, motion: Motion) -> Motion:
        self.motion = motion
        return motion

    def stop(self, decel: float) -> Motion:
        """Begin decelerating whatever runs now (program stop, safety stop, stopl/stopj)."""
        motion = StopJ(decel) if not self.motion.cartesian else StopL(decel)
        return self.start(motion)

    def step(self, dt: float) -> None:
        if self.fault is not None:
            return
        self._pose_moved = False
        q_before = self.q
        self.motion.step(self, dt)
        if self.motion.cartesian and self._pose_moved:
            q, residual = kin.track(self.q, self.p, self.r)
            if residual > UNREACHABLE:
                # the real arm would stop at its joint/reach limit: hold the last reachable pose
                self.fault = f"TCP pose {self.pose()} is out of reach (IK residual {residual:.2g})"
                self.p, self.r, _ = kin.forward(self.q)
                self.v[:] = 0.0
                self.w[:] = 0.0
                self.qd[:] = 0.0
                self.motion = Idle()
                return
            self.q = q
            self.qd = (self.q - q_before) / dt
        if self.motion.done and not isinstance(self.motion, Idle):  # at rest: no integration or IK until told
            self.motion = Idle()
            self.qd[:] = 0.0

    def pose(self) -> list[float]:
        return [*self.p.tolist(), *kin.matrix_to_rotvec(self.r).tolist()]

    def speed(self) -> list[float]:
        return [*self.v.tolist(), *self.w.tolist()]
