"""Velocity profiles known exactly in time: the *what* of an experiment's motion.

A profile is a sequence of segments, each defining the velocity [vx, vy, vz, yaw_rate] and the
displacement from the segment's own start, in closed form and vectorised over t. Profiles carry no
start position; `profile.from_start(pose)` binds one and gives a drivers.interfaces.Trajectory.
Combine with `a + b` (sequence) and `a * n` (repeat). SI units: m, m/s, rad, rad/s, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ground.errors import BadInput

Vec4 = tuple[float, float, float, float]

# bounds on what a profile may ask for, checked as it is built, before anything is sampled: a
# day of motion, and a number of segments whose per-segment work (offsets, checks) stays small
MAX_DURATION = 24 * 3600.0  # s
MAX_SEGMENTS = 10_000
MAX_SAMPLES = 200_001  # points of the dense sampling the limit check adds to each segment's extremes


def _vec4(v: Sequence[float] | float, name: str) -> np.ndarray:
    """Accept (vx, vy), (vx, vy, vz) or (vx, vy, vz, yaw_rate); pad with zeros."""
    arr = np.atleast_1d(np.asarray(v, dtype=float))
    if arr.ndim != 1 or not 1 <= arr.size <= 4:
        raise BadInput(f"{name} must have 1 to 4 components [x, y, z, yaw], got {v!r}")
    if not np.all(np.isfinite(arr)):
        raise BadInput(f"{name} must be finite, got {v!r}")
    return np.concatenate([arr, np.zeros(4 - arr.size)])


def _check_duration(duration: float, name: str) -> float:
    duration = float(duration)
    if not math.isfinite(duration) or duration <= 0:
        raise BadInput(f"{name}: duration must be a positive number of seconds, got {duration!r}")
    if duration > MAX_DURATION:
        raise BadInput(f"{name}: duration {duration:g} s is longer than the {MAX_DURATION:g} s a profile may last")
    return duration


def _finite(name: str, **values: float) -> None:
    """Refuse NaN or infinite scalar parameters, naming them."""
    for key, value in values.items():
        try:
            ok = math.isfinite(float(value))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise BadInput(f"{name}: {key} must be a finite number, got {value!r}")


def _crossings(c0: float, c1: float, c2: float, duration: float) -> list[float]:
    """Local times in (0, duration) where c0 + c1 tau + c2 tau^2 = 0."""
    if abs(c2) < 1e-300:
        roots = [] if c1 == 0 else [-c0 / c1]
    else:
        disc = c1 * c1 - 4 * c2 * c0
        if disc < 0:
            return []
        sq = math.sqrt(disc)
        roots = [(-c1 - sq) / (2 * c2), (-c1 + sq) / (2 * c2)]
    return [r for r in roots if 0 < r < duration]


def _angle_hits(a0: float, swept_rate: float, swept_acc: float, duration: float, step: float,
                offset: float) -> list[float]:
    """Local times at which the angle a0 + swept_rate tau + swept_acc tau^2 / 2 passes offset + k step,
    within its first turn after the start and its last turn before the end (after a whole turn the
    angles repeat: a turn holds every extreme a circle or sine reaches)."""
    end = a0 + swept_rate * duration + 0.5 * swept_acc * duration ** 2
    lo, hi = min(a0, end), max(a0, end)
    targets: list[float] = []
    for start in (lo, max(lo, hi - 2 * math.pi)):
        k = math.ceil((start - offset) / step)
        while offset + k * step <= min(hi, start + 2 * math.pi) and len(targets) < 64:
            targets.append(offset + k * step)
            k += 1
    out: list[float] = []
    for target in targets:
        out += _crossings(a0 - target, swept_rate, 0.5 * swept_acc, duration)
    return out


class Segment:
    """One piece of motion, local time tau in [0, duration]."""

    name: str
    duration: float

    def velocity(self, tau: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def displacement(self, tau: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def acceleration(self, tau: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def max_acceleration(self) -> np.ndarray:
        """Per-component peak |acceleration| (4,), exact where closed form allows."""
        tau = np.linspace(0.0, self.duration, 2001)
        return np.max(np.abs(self.acceleration(tau)), axis=0)

    def critical_times(self) -> list[float]:
        """Local times inside the segment where a component of position or velocity may peak
        (the ends always count), so a sparse sampling of a long segment still finds its extremes."""
        return []

    def __add__(self, other: "Segment | Profile") -> "Profile":
        return Profile([self]) + other

    def __mul__(self, n: int) -> "Profile":
        return Profile([self]) * n

    def as_profile(self) -> "Profile":
        return Profile([self])


@dataclass(frozen=True, eq=False)
class Ramp(Segment):
    """Velocity changing linearly from v_from to v_to (constant acceleration); v_from == v_to is constant."""

    v_from: np.ndarray
    v_to: np.ndarray
    duration: float
    name: str = "ramp"

    def velocity(self, tau):
        s = (tau / self.duration)[:, None]
        return self.v_from + (self.v_to - self.v_from) * s

    def displacement(self, tau):
        t = tau[:, None]
        a = (self.v_to - self.v_from) / self.duration
        return self.v_from * t + 0.5 * a * t * t

    def acceleration(self, tau):
        a = (self.v_to - self.v_from) / self.duration
        return np.broadcast_to(a, (tau.size, 4)).copy()

    def max_acceleration(self):
        return np.abs((self.v_to - self.v_from) / self.duration)

    def critical_times(self):  # the displacement turns where a velocity component crosses zero
        out: list[float] = []
        for a, b in zip(self.v_from, self.v_to):
            out += _crossings(float(a), float(b - a) / self.duration, 0.0, self.duration)
        return out


@dataclass(frozen=True, eq=False)
class Arc(Segment):
    """Motion along a circle in the x-y plane, the angular rate changing linearly from rate_from to
    rate_to (rad/s, >= 0) over the segment, so a circle can spin up from rest and back down.

    The segment starts at angle `phase` on a circle of `radius` (0 = the point +x of the centre);
    direction +1 is counter-clockwise seen from +z, -1 clockwise.
    """

    radius: float
    phase: float
    rate_from: float
    rate_to: float
    duration: float
    direction: int = 1
    name: str = "circle"

    def _angle(self, tau):
        """Angle on the circle, its rate and its acceleration at local time tau."""
        acc = (self.rate_to - self.rate_from) / self.duration
        swept = self.rate_from * tau + 0.5 * acc * tau**2
        rate = self.rate_from + acc * tau
        return self.phase + self.direction * swept, self.direction * rate, self.direction * acc

    @property
    def end_phase(self) -> float:
        return float(self._angle(np.array([self.duration]))[0][0])

    def displacement(self, tau):
        ang, _, _ = self._angle(tau)
        out = np.zeros((tau.size, 4))
        out[:, 0] = self.radius * (np.cos(ang) - math.cos(self.phase))
        out[:, 1] = self.radius * (np.sin(ang) - math.sin(self.phase))
        return out

    def velocity(self, tau):
        ang, rate, _ = self._angle(tau)
        out = np.zeros((tau.size, 4))
        out[:, 0] = -self.radius * rate * np.sin(ang)
        out[:, 1] = self.radius * rate * np.cos(ang)
        return out

    def acceleration(self, tau):
        ang, rate, acc = self._angle(tau)
        r = self.radius
        out = np.zeros((tau.size, 4))
        out[:, 0] = -r * acc * np.sin(ang) - r * rate**2 * np.cos(ang)
        out[:, 1] = r * acc * np.cos(ang) - r * rate**2 * np.sin(ang)
        return out

    def max_acceleration(self):
        # |a| = r * sqrt(acc^2 + rate^4) grows with the rate: largest at the faster end
        acc = (self.rate_to - self.rate_from) / self.duration
        peak = self.radius * math.hypot(acc, max(self.rate_from, self.rate_to) ** 2)
        return np.array([peak, peak, 0.0, 0.0])

    def critical_times(self):  # position and (at a steady rate) velocity peak at multiples of pi/2
        acc = (self.rate_to - self.rate_from) / self.duration
        d = self.direction
        return _angle_hits(self.phase, d * self.rate_from, d * acc, self.duration, math.pi / 2, 0.0)


@dataclass(frozen=True, eq=False)
class Sine(Segment):
    """Velocity v(t) = amplitude * sin(2 pi f t + phase); phase 0 starts and ends (whole periods) at rest."""

    amplitude: np.ndarray
    frequency: float
    duration: float
    phase: float = 0.0
    name: str = "sine"

    def velocity(self, tau):
        return self.amplitude * np.sin(2 * math.pi * self.frequency * tau + self.phase)[:, None]

    def displacement(self, tau):
        w = 2 * math.pi * self.frequency
        return self.amplitude * ((math.cos(self.phase) - np.cos(w * tau + self.phase)) / w)[:, None]

    def acceleration(self, tau):
        w = 2 * math.pi * self.frequency
        return self.amplitude * (w * np.cos(w * tau + self.phase))[:, None]

    def max_acceleration(self):
        return np.abs(self.amplitude) * 2 * math.pi * self.frequency

    def critical_times(self):  # displacement peaks at phase k pi, velocity at pi/2 + k pi
        w = 2 * math.pi * self.frequency
        return _angle_hits(self.phase, w, 0.0, self.duration, math.pi / 2, 0.0)


class Profile:
    """A sequence of segments; exact pose offset and velocity at any t, vectorised."""

    def __init__(self, segments: Sequence[Segment], _ends: np.ndarray | None = None,
                 _durations: np.ndarray | None = None):
        if not segments:
            raise BadInput("a profile needs at least one segment")
        if len(segments) > MAX_SEGMENTS:
            raise BadInput(f"a profile may have at most {MAX_SEGMENTS} segments, this one has {len(segments)}")
        self.segments: tuple[Segment, ...] = tuple(segments)
        # each segment's displacement over its whole length (given when joining checked profiles)
        self._ends = np.array([_checked_end(s) for s in self.segments]) if _ends is None else _ends
        durations = np.array([s.duration for s in self.segments]) if _durations is None else _durations
        self._durations = durations
        self._starts = np.concatenate([[0.0], np.cumsum(durations)])
        if self._starts[-1] > MAX_DURATION:
            raise BadInput(f"the profile lasts {self._starts[-1]:g} s, longer than the {MAX_DURATION:g} s a "
                             "profile may last")
        self._offsets = np.concatenate([np.zeros((1, 4)), np.cumsum(self._ends, axis=0)])

    @property
    def duration(self) -> float:
        return float(self._starts[-1])

    def __add__(self, other: "Profile | Segment") -> "Profile":
        other = other if isinstance(other, Profile) else Profile([other])
        if len(self.segments) + len(other.segments) > MAX_SEGMENTS:
            raise BadInput(f"a profile may have at most {MAX_SEGMENTS} segments")
        return Profile(self.segments + other.segments, np.concatenate([self._ends, other._ends]),
                       np.concatenate([self._durations, other._durations]))

    def __mul__(self, n: int) -> "Profile":
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise BadInput(f"a profile can be repeated a positive whole number of times, not {n!r}")
        if n * len(self.segments) > MAX_SEGMENTS or n * self.duration > MAX_DURATION:
            raise BadInput(f"repeating {n} times gives {n * len(self.segments)} segments over "
                             f"{n * self.duration:g} s; a profile may have at most {MAX_SEGMENTS} segments "
                             f"and last {MAX_DURATION:g} s")
        return Profile(self.segments * n, np.tile(self._ends, (n, 1)), np.tile(self._durations, n))

    def as_profile(self) -> "Profile":
        return self

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index and local time for each t; t is clamped to [0, duration]."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        idx = np.searchsorted(self._starts, t, side="right") - 1
        idx = np.clip(idx, 0, len(self.segments) - 1)
        return idx, t - self._starts[idx]

    def _evaluate(self, t, what: str) -> np.ndarray:
        idx, tau = self._locate(t)
        if idx[0] == idx[-1] and (idx.size <= 2 or np.all(idx == idx[0])):  # one segment: the common case
            seg = int(idx[0])
            out = getattr(self.segments[seg], what)(tau)
            return out + self._offsets[seg] if what == "displacement" else out
        # grouped by segment (one pass, not a mask per segment: long profiles have many)
        order = np.argsort(idx, kind="stable")
        grouped = idx[order]
        cuts = np.flatnonzero(np.diff(grouped)) + 1
        out = np.zeros((tau.size, 4))
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, idx.size]):
            rows, i = order[a:b], int(grouped[a])
            out[rows] = getattr(self.segments[i], what)(tau[rows])
            if what == "displacement":
                out[rows] += self._offsets[i]
        return out

    def displacement(self, t) -> np.ndarray:
        """Pose offset [x, y, z, yaw] from the start at each t, (N, 4); held after the end."""
        return self._evaluate(t, "displacement")

    def velocity(self, t) -> np.ndarray:
        """[vx, vy, vz, yaw_rate] at each t, (N, 4); zero after the end."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        v = self._evaluate(t, "velocity")
        v[(t < 0) | (t > self.duration)] = 0.0
        return v

    def acceleration(self, t) -> np.ndarray:
        return self._evaluate(t, "acceleration")

    def segment_name(self, t: float) -> str:
        idx, _ = self._locate(t)
        return self.segments[int(idx[0])].name

    def segment_bounds(self) -> list[tuple[str, float, float]]:
        """(name, start, end) of every segment, for events and for skipping transients in metrics."""
        return [(s.name, float(a), float(b)) for s, a, b in zip(self.segments, self._starts, self._starts[1:])]

    def velocity_jumps(self) -> list[tuple[float, np.ndarray]]:
        """(t, jump) where velocity is discontinuous, including the start from rest and the final stop."""
        jumps = []
        edges = [(0.0, np.zeros(4), self.segments[0].velocity(np.array([0.0]))[0])]
        for i, (a, b) in enumerate(zip(self.segments, self.segments[1:])):
            edges.append((float(self._starts[i + 1]), a.velocity(np.array([a.duration]))[0],
                          b.velocity(np.array([0.0]))[0]))
        last = self.segments[-1]
        edges.append((self.duration, last.velocity(np.array([last.duration]))[0], np.zeros(4)))
        for t, before, after in edges:
            jump = after - before
            if np.any(np.abs(jump) > 1e-12):
                jumps.append((t, jump))
        return jumps

    def max_speed(self) -> np.ndarray:
        """Per-component peak |velocity| (4,), from dense sampling plus segment ends."""
        t = self._dense_times()
        return np.max(np.abs(self.velocity(t)), axis=0)

    def max_acceleration(self) -> np.ndarray:
        """Per-component peak |acceleration| over the segments (4,); jumps are reported separately."""
        return np.max([s.max_acceleration() for s in self.segments], axis=0)

    def envelope(self, start: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) absolute pose reached from `start`, per component."""
        t = self._dense_times()
        pose = _vec4(start, "start") + self.displacement(t)
        return pose.min(axis=0), pose.max(axis=0)

    def _dense_times(self) -> np.ndarray:
        # 1 ms sampling: a circle's extreme is missed by at most r*(1-cos(omega*0.5 ms)), < 1e-5 r at pi
        # rad/s; a long profile is sampled more sparsely (MAX_SAMPLES), its segments' extremes added exactly
        n = min(max(2, int(math.ceil(self.duration / 1e-3)) + 1), MAX_SAMPLES)
        critical = [start + tau for seg, start in zip(self.segments, self._starts) for tau in seg.critical_times()]
        return np.unique(np.concatenate([np.linspace(0.0, self.duration, n), self._starts, critical]))

    def sample_times(self) -> np.ndarray:
        """Times (bounded in number) at which every extreme of position and velocity is sampled."""
        return self._dense_times()

    def from_start(self, start: Sequence[float]) -> "BoundTrajectory":
        return BoundTrajectory(self, _vec4(start, "start"))


def _checked_end(segment: Segment) -> np.ndarray:
    """A segment's displacement over its length, after checking it is a finite, bounded segment."""
    if not isinstance(segment, Segment):
        raise BadInput(f"a profile is made of segments, not {type(segment).__name__}")
    name = getattr(segment, "name", type(segment).__name__)
    _check_duration(segment.duration, name)
    ends = np.array([0.0, segment.duration])
    values = np.concatenate([segment.displacement(ends), segment.velocity(ends)])
    if not np.all(np.isfinite(values)):
        raise BadInput(f"{name}: position or velocity is not finite (a NaN or infinite parameter?)")
    return values[1]


@dataclass(frozen=True)
class BoundTrajectory:
    """A profile anchored at a start pose: satisfies drivers.interfaces.Trajectory."""

    profile: Profile
    start: np.ndarray

    @property
    def duration(self) -> float:
        return self.profile.duration

    def position(self, t) -> np.ndarray:
        return self.start + self.profile.displacement(t)

    def velocity(self, t) -> np.ndarray:
        return self.profile.velocity(t)

    def segment_name(self, t: float) -> str:
        return self.profile.segment_name(t)


# ---- constructors used by protocol scripts -------------------------------------------------

def constant(velocity: Sequence[float], duration: float, name: str = "constant") -> Ramp:
    """Move at a constant velocity [vx, vy, vz, yaw_rate] for `duration` s."""
    v = _vec4(velocity, "velocity")
    return Ramp(v, v, _check_duration(duration, name), name)


def dwell(duration: float, name: str = "dwell") -> Ramp:
    """Stand still for `duration` s."""
    return constant((0.0,), duration, name)


def ramp(v_from: Sequence[float], v_to: Sequence[float], *, accel: float | None = None,
         duration: float | None = None, name: str = "ramp") -> Ramp:
    """Change velocity linearly, given either the acceleration magnitude (m/s^2) or the duration."""
    a, b = _vec4(v_from, "v_from"), _vec4(v_to, "v_to")
    if (accel is None) == (duration is None):
        raise BadInput(f"{name}: give exactly one of accel= or duration=")
    if accel is not None:
        _finite(name, accel=accel)
        if not accel > 0:
            raise BadInput(f"{name}: accel must be positive, got {accel!r}")
        duration = float(np.max(np.abs(b - a))) / accel
        if duration == 0:
            raise BadInput(f"{name}: v_from equals v_to; use constant() or dwell()")
    return Ramp(a, b, _check_duration(duration, name), name)


def trapezoid(velocity: Sequence[float], duration: float, *, accel: float, name: str = "move") -> Profile:
    """Accelerate from rest to `velocity`, cruise, decelerate to rest; `duration` is the cruise time."""
    v = _vec4(velocity, "velocity")
    zero = np.zeros(4)
    return (ramp(zero, v, accel=accel, name=f"{name}:accelerate") + constant(v, duration, name)
            + ramp(v, zero, accel=accel, name=f"{name}:decelerate"))


def circle(radius: float, omega: float, *, revolutions: float | None = None, duration: float | None = None,
           phase: float = 0.0, direction: str | int = "ccw", spin_up: float = 0.0,
           spin_down: float | None = None, name: str = "circle") -> Profile:
    """A circle of `radius` m at `omega` rad/s for `revolutions` at full rate (or `duration` s).

    `spin_up` s of constant angular acceleration start it from rest and `spin_down` s (default:
    spin_up) bring it back to rest; they are separate segments (`name:spin-up`, `name:spin-down`)
    before and after the full-rate part, so reports can leave their transients out.
    """
    spin_down = spin_up if spin_down is None else spin_down
    _finite(name, radius=radius, omega=omega, phase=phase, spin_up=spin_up, spin_down=spin_down,
            **({} if revolutions is None else {"revolutions": revolutions}))
    if not radius > 0 or not omega > 0:
        raise BadInput(f"{name}: radius and omega must be positive, got radius={radius!r}, omega={omega!r}")
    d = {"ccw": 1, "cw": -1, 1: 1, -1: -1}.get(direction)
    if d is None:
        raise BadInput(f"{name}: direction must be 'ccw' or 'cw', got {direction!r}")
    if (revolutions is None) == (duration is None):
        raise BadInput(f"{name}: give exactly one of revolutions= or duration=")
    if spin_up < 0 or spin_down < 0:
        raise BadInput(f"{name}: spin_up and spin_down must be >= 0, got {spin_up!r}, {spin_down!r}")
    if revolutions is not None:
        duration = 2 * math.pi * revolutions / omega
    duration = _check_duration(duration, name)
    arcs: list[Segment] = []
    if spin_up > 0:
        arcs.append(Arc(float(radius), float(phase), 0.0, float(omega), float(spin_up), d, f"{name}:spin-up"))
        phase = arcs[-1].end_phase
    arcs.append(Arc(float(radius), float(phase), float(omega), float(omega), duration, d, name))
    if spin_down > 0:
        arcs.append(Arc(float(radius), arcs[-1].end_phase, float(omega), 0.0, float(spin_down), d,
                        f"{name}:spin-down"))
    return Profile(arcs)


def sine(amplitude: Sequence[float], frequency: float, *, cycles: float | None = None,
         duration: float | None = None, phase: float = 0.0, name: str = "sine") -> Sine:
    """Sinusoidal velocity of peak `amplitude` [m/s per axis] at `frequency` Hz."""
    _finite(name, frequency=frequency, phase=phase, **({} if cycles is None else {"cycles": cycles}))
    if not frequency > 0:
        raise BadInput(f"{name}: frequency must be positive, got {frequency!r}")
    if (cycles is None) == (duration is None):
        raise BadInput(f"{name}: give exactly one of cycles= or duration=")
    if cycles is not None:
        duration = cycles / frequency
    return Sine(_vec4(amplitude, "amplitude"), float(frequency), _check_duration(duration, name), float(phase), name)


def circle_start(centre: Sequence[float], radius: float, phase: float = 0.0) -> np.ndarray:
    """The start pose that puts a circle segment with this phase around `centre`."""
    c = _vec4(centre, "centre")
    return c + np.array([radius * math.cos(phase), radius * math.sin(phase), 0.0, 0.0])
