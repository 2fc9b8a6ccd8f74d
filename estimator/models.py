"""Motion models as regressors: the image velocity field is linear in the parameters.

Image plane: x right, y UP, origin at the principal point (docs/architecture.md). Thesis eq. (4.11) holds as
written: dx/dt = -omega*y + b1, dy/dt = omega*x + b2, so omega > 0 is counter-clockwise on screen.
(The thesis's (4.12) and (4.21) carry sign errors; they are not followed.)

A model maps points (N, 2) to its regressor Phi (2N, k), rows x1, y1, x2, y2, ..., with
velocities = Phi @ theta. Every model is a velocity field: a point's two rows depend only on that
point's own position, as a polynomial of degree <= 2 (translation, rotation, rigid, affine, and
e.g. the 8-parameter planar-perspective flow). The model is stored as that polynomial's
coefficients (`basis`, (6, 2, k) over the monomials 1, x, y, x^2, xy, y^2) so the compiled
observer loop can evaluate any model, built-in or user-supplied, without calling Python.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ground.errors import BadInput

DEFAULT_COND_MAX = 1e3  # equilibrated condition number above which a solve is not trusted
_PROBES = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1], [1, 1]], dtype=float)
_CHECKS = np.array([[3.0, -2.0], [-7.5, 4.25], [0.5, 11.0], [120.0, -80.0], [-33.0, -61.0]])


@dataclass(frozen=True)
class MotionModel:
    """A named velocity field linear in `params`; needs at least `min_points` points."""

    name: str
    params: tuple[str, ...]
    min_points: int
    basis: np.ndarray = field(compare=False, repr=False)

    def regressor(self, points: np.ndarray) -> np.ndarray:
        """Phi (2N, k) at points (N, 2), rows ordered x1, y1, x2, y2, ..."""
        from estimator import kernels  # numba loads on first use: listing the models (--help) stays light

        flat = np.ascontiguousarray(points, dtype=float).reshape(-1)
        phi = np.empty((flat.size, len(self.params)))
        kernels.regressor_into(self.basis, flat, phi)
        return phi

    def velocities(self, points: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Image velocities (N, 2) of points (N, 2) under parameters theta (k,)."""
        return (self.regressor(points) @ np.asarray(theta, dtype=float)).reshape(-1, 2)


def _monomials(points: np.ndarray) -> np.ndarray:
    x, y = points[:, 0], points[:, 1]
    return np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)


def user_model(name: str, params: tuple[str, ...] | list[str], fn: Callable[[np.ndarray], np.ndarray],
               min_points: int | None = None) -> MotionModel:
    """A model from a user regressor fn(points (N, 2)) -> (2N, k).

    The polynomial coefficients are read off fn at six probe points (exact finite differences)
    and checked against fn elsewhere, so a regressor that is not a per-point polynomial of degree
    <= 2 is refused here rather than silently mis-estimated later. min_points defaults to
    ceil(k / 2), the fewest points giving as many equations as unknowns.
    """
    params = tuple(params)
    k = len(params)
    if k == 0 or len(set(params)) != k:
        raise ValueError(f"model '{name}': params must be distinct names, got {params}")

    def evaluate(points: np.ndarray) -> np.ndarray:
        phi = np.asarray(fn(points), dtype=float)
        if phi.shape != (2 * len(points), k):
            raise ValueError(f"model '{name}': regressor of {len(points)} points must have shape "
                             f"{(2 * len(points), k)}, got {phi.shape}")
        return phi.reshape(len(points), 2, k)

    f = evaluate(_PROBES)  # f[p] = sum_m mono_m(probe p) * c[m]; solved exactly below
    c0 = f[0]
    cx, cy = (f[1] - f[2]) / 2, (f[3] - f[4]) / 2
    cxx, cyy = (f[1] + f[2]) / 2 - c0, (f[3] + f[4]) / 2 - c0
    cxy = f[5] - c0 - cx - cy - cxx - cyy
    basis = np.stack([c0, cx, cy, cxx, cxy, cyy])
    basis.setflags(write=False)
    for checks in (_CHECKS, _CHECKS[:1]):
        got = evaluate(checks)
        want = np.einsum("nm,mrk->nrk", _monomials(checks), basis)
        if not np.allclose(got, want, rtol=1e-9, atol=1e-9 * max(1.0, float(np.max(np.abs(want))))):
            raise ValueError(f"model '{name}': each point's two regressor rows must be the same "
                             "polynomial of degree <= 2 in that point's own x, y")
    return MotionModel(name, params, math.ceil(k / 2) if min_points is None else int(min_points), basis)


def _rows(vx: list, vy: list, points: np.ndarray) -> np.ndarray:
    """Interleave a point-wise x row and y row (lists of columns) into a (2N, k) regressor."""
    n = len(points)
    cols = [np.broadcast_to(np.asarray(c, dtype=float), (n,)) for c in vx + vy]
    k = len(vx)
    return np.stack([np.stack(cols[:k], axis=1), np.stack(cols[k:], axis=1)], axis=1).reshape(2 * n, k)


def _translation(p: np.ndarray) -> np.ndarray:
    return _rows([1, 0], [0, 1], p)


def _rotation(p: np.ndarray) -> np.ndarray:
    return _rows([-p[:, 1]], [p[:, 0]], p)


def _rigid(p: np.ndarray) -> np.ndarray:
    return _rows([-p[:, 1], 1, 0], [p[:, 0], 0, 1], p)


def _affine(p: np.ndarray) -> np.ndarray:
    x, y = p[:, 0], p[:, 1]
    return _rows([x, y, 0, 0, 1, 0], [0, 0, x, y, 0, 1], p)


MODELS: dict[str, MotionModel] = {
    m.name: m for m in (
        user_model("translation", ("b1", "b2"), _translation, 1),
        user_model("rotation", ("omega",), _rotation, 1),  # about the origin, as the thesis experiment
        user_model("rigid", ("omega", "b1", "b2"), _rigid, 2),
        user_model("affine", ("a1", "a2", "a3", "a4", "b1", "b2"), _affine, 3),
    )
}


def model_help() -> str:
    """The --model help, from the table: each model with its parameters."""
    return ", ".join(f"{name} ({', '.join(m.params)})" for name, m in MODELS.items())


def get_model(model: str | MotionModel) -> MotionModel:
    """A built-in model by name (a MotionModel passes through)."""
    if isinstance(model, MotionModel):
        return model
    try:
        return MODELS[model]
    except (KeyError, TypeError):
        raise BadInput(f"unknown model '{model}' (known: {', '.join(MODELS)})") from None


def solve(model: MotionModel, points: np.ndarray, velocities: np.ndarray, *,
          cond_max: float = DEFAULT_COND_MAX,
          fallback: np.ndarray | None = None) -> tuple[np.ndarray, float, bool]:
    """Least-squares parameters from point velocities (N, 2): (theta, cond, ok); see solve_regressor."""
    return solve_regressor(model.regressor(points), velocities, cond_max=cond_max, fallback=fallback)


def solve_regressor(phi: np.ndarray, velocities: np.ndarray, *, cond_max: float = DEFAULT_COND_MAX,
                    fallback: np.ndarray | None = None) -> tuple[np.ndarray, float, bool]:
    """Least squares phi theta = velocities (flattened): (theta, cond, ok), theta always finite.

    cond is the regressor's equilibrated condition number (kernels.lstsq_into; inf when singular:
    coincident points for rigid, where det(Phi^T Phi) = 2((x1-x2)^2 + (y1-y2)^2), eq. 4.24, or
    x1 == x2 for the square 3-state system of eq. 4.22/4.23). When cond > cond_max, ok is False
    and theta is `fallback` (zeros if None). Taking a regressor, not a model, allows such subsets.
    """
    phi = np.ascontiguousarray(phi, dtype=float)
    u = np.ascontiguousarray(velocities, dtype=float).reshape(-1)
    if phi.ndim != 2 or phi.shape[0] != u.size:
        raise ValueError(f"regressor shape {phi.shape} does not match {u.size} velocity components")
    from estimator import kernels

    k = phi.shape[1]
    theta = np.zeros(k) if fallback is None else np.array(fallback, dtype=float)
    cond = kernels.lstsq_into(phi, u, float(cond_max), theta, np.empty((k, k)), np.empty((k, k)), np.empty(k))
    return theta, float(cond), bool(cond <= cond_max)
