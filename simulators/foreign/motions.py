"""Truth motions of the foreign corpus: an image-plane velocity field over time, its exact warps.

The field is v = [[a1 a2] [a3 a4]] p + b on the image plane (y up, origin at the principal point),
a function of time. Warps from t = 0 are integrated with the matrix exponential over short steps
(exact for piecewise-constant fields, whose changes fall on step edges, and for pure
translations, whose steps commute; the midpoint rule elsewhere, error ~ (step)^2). A jump is an
instantaneous plane translation: no velocity, so the truth has none, and scoring leaves the
half second after it out as after any change.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

PARAMS = ("a1", "a2", "a3", "a4", "b1", "b2")  # the full field; models read theirs off it (omega_of)
SUBSTEPS = 8  # integration steps per frame


@dataclass(frozen=True)
class Motion:
    """field(t) -> (a1, a2, a3, a4, b1, b2) at time t (s); jumps: (t, dx, dy) plane translations;
    changes: times where the field changes abruptly (scoring leaves TRANSIENT s after each out)."""

    name: str
    field: Callable[[float], np.ndarray]
    changes: tuple[float, ...]
    jumps: tuple[tuple[float, float, float], ...] = ()


def expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small 3x3 matrix: Taylor series after scaling, then squaring
    (to double precision; scipy's Pade costs ~100x more per call at this size)."""
    squarings = max(0, int(np.ceil(np.log2(max(np.abs(m).sum(axis=1).max(), 1e-300) / 0.25))))
    a = m / 2**squarings
    out, term = np.eye(3), np.eye(3)
    for k in range(1, 12):
        term = term @ a / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def _generator(f: np.ndarray) -> np.ndarray:
    g = np.zeros((3, 3))
    g[0, 0], g[0, 1], g[1, 0], g[1, 1], g[0, 2], g[1, 2] = f
    return g


def warps(motion: Motion, t: np.ndarray) -> list[np.ndarray]:
    """3x3 plane warps from time 0 to each time of t (sorted, t[0] >= 0)."""
    out, a, now = [], np.eye(3), 0.0
    jumps = sorted(motion.jumps)
    dt = (float(np.median(np.diff(t))) if len(t) > 1 else 1.0) / SUBSTEPS
    for ti in t:
        while now < ti - 1e-12:
            step = min(dt, ti - now)
            edges = [c for c in motion.changes if now < c < now + step]  # land on a change exactly
            step = min(edges) - now if edges else step
            a = expm(_generator(motion.field(now + step / 2)) * step) @ a
            now += step
            for tj, dx, dy in [j for j in jumps if j[0] <= now + 1e-12]:
                a = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]]) @ a
                jumps.remove((tj, dx, dy))
        out.append(a.copy())
    return out


def truth(model_params: tuple[str, ...], motion: Motion, t: np.ndarray) -> np.ndarray:
    """(N, k) true parameters of a model at the times t: its components of the field (omega: the
    rotation part (a3 - a2) / 2)."""
    rows = []
    for ti in t:
        f = dict(zip(PARAMS, motion.field(float(ti))))
        f["omega"] = (f["a3"] - f["a2"]) / 2
        rows.append([f[p] for p in model_params])
    return np.array(rows)


# ---- the motions, at 640 px wide (translations scale with the width) --------------------------

REST = 0.5  # s at rest at the start
ON, BACK = 2.5, 2.0  # s of +theta, then -theta, for the piecewise motions


def piecewise(name: str, a: tuple[float, float, float, float], b: tuple[float, float]) -> Motion:
    """At rest, then +field for ON s, then -field for BACK s (the rig tests' profile)."""
    full = np.array([*a, *b], dtype=float)

    def f(t: float) -> np.ndarray:
        if t < REST:
            return np.zeros(6)
        return full if t < REST + ON else -full
    return Motion(name, f, (REST, REST + ON))


def translation(b1: float, b2: float) -> Motion:
    return piecewise("translation", (0, 0, 0, 0), (b1, b2))


def rotation_about(omega: float, centre: tuple[float, float]) -> Motion:
    """Rotation at omega about a plane point off the origin: v = W (p - c), so b = -W c."""
    cx, cy = centre
    return piecewise("rotation off-centre", (0, -omega, omega, 0), (omega * cy, -omega * cx))


def affine(a: tuple[float, float, float, float], b: tuple[float, float]) -> Motion:
    return piecewise("affine", a, b)


def circle(radius_px: float, omega: float) -> Motion:
    """The thesis's circle: the stage goes round a circle of radius_px at omega (rad/s), which
    the image sees as a translation of constant speed turning at omega (not a rotation)."""
    def f(t: float) -> np.ndarray:
        if t < REST:
            return np.zeros(6)
        ph = omega * (t - REST)
        return np.array([0, 0, 0, 0, -radius_px * omega * math.sin(ph), radius_px * omega * math.cos(ph)])
    return Motion(f"circle {omega / math.pi:.2g} pi rad/s", f, (REST,))


def sine_velocity(amplitude: float, hz: float) -> Motion:
    """b1 = amplitude sin(2 pi hz (t - REST)): the thesis's time-varying case, smooth at its start."""
    def f(t: float) -> np.ndarray:
        v = amplitude * math.sin(2 * math.pi * hz * (t - REST)) if t >= REST else 0.0
        return np.array([0, 0, 0, 0, v, 0.3 * v])
    return Motion("sinusoidal velocity", f, (REST,))


def with_jump(base: Motion, at: float, dx: float, dy: float) -> Motion:
    """base with an instantaneous plane translation at `at` s."""
    return Motion(base.name + " + jump", base.field, tuple(sorted((*base.changes, at))), ((at, dx, dy),))


def scaled(motion: Motion, factor: float) -> Motion:
    """The same motion with its translations scaled (a smaller or larger frame)."""
    def f(t: float) -> np.ndarray:
        v = np.array(motion.field(t), dtype=float)
        v[4:] *= factor
        return v
    return Motion(motion.name, f, motion.changes, tuple((t, dx * factor, dy * factor) for t, dx, dy in motion.jumps))
