"""Pointwise state constraints G^i(x(t_i)) = 0 (waypoints; the last one is the goal region).

The LEOCP imposes them linearised and hard (ref:AffineDynamics_k):
G^i(x_k(t_i)) + dG^i/dx (x_k(t_i)) (x(t_i) - x_k(t_i)) = 0.

Assumption (A1) asks for full-rank differentials. Fixing all 2n ambient coordinates of a
goal on T^n gives 2n rows of which only n are independent once the linearised dynamics
keep x_i dx_i + y_i dy_i = 0, and QP solvers then report infeasibility at tight tolerances.
The helpers below therefore write a goal point on the manifold with one row per degree of
freedom: one tangential row per circle, three rows for a unit quaternion.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .autodiff import jacobian_x


@dataclass
class PointwiseConstraint:
    """G(x(time)) = 0, given as a function G (float and AutoDiffXd), linearly as C x - d, or as a
    function with its own Jacobian.

    Args:
        time: t_i in (0, T]; it must be a knot time of the problem's grid.
        residual: G(x) -> (r,), for one state; its Jacobian comes from Drake autodiff.
        matrix, offset: the linear form G(x) = C x - d (exact linearisation, no autodiff).
        evaluator: x -> (G(x) (r,), dG/dx (r, N)) for one float state, for a G autodiff cannot go
            through (Drake's kinematics of a double plant: robots/task_space.py).
        name: a label used in messages and in the result's duals.
    """

    time: float
    residual: Optional[Callable[[np.ndarray], np.ndarray]] = None
    matrix: Optional[np.ndarray] = None
    offset: Optional[np.ndarray] = None
    name: str = "waypoint"
    evaluator: Optional[Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]] = None

    def __post_init__(self) -> None:
        if sum(f is not None for f in (self.residual, self.matrix, self.evaluator)) != 1:
            raise ValueError(f"constraint {self.name!r}: give exactly one of residual, matrix or evaluator")
        if self.matrix is not None:
            C = np.atleast_2d(np.asarray(self.matrix, dtype=float))
            d = np.zeros(C.shape[0]) if self.offset is None else np.asarray(self.offset, dtype=float).reshape(-1)
            if d.shape != (C.shape[0],):
                raise ValueError(f"constraint {self.name!r}: offset has shape {d.shape}, expected ({C.shape[0]},)")
            if not (np.isfinite(C).all() and np.isfinite(d).all()):
                raise ValueError(f"constraint {self.name!r}: matrix or offset contains NaN or inf")
            self.matrix, self.offset = C, d

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G(x) and dG/dx at one state."""
        if self.matrix is not None:
            return self.matrix @ x - self.offset, self.matrix
        if self.evaluator is not None:
            g, J = self.evaluator(np.asarray(x, dtype=float))
            return np.asarray(g, dtype=float).reshape(-1), np.atleast_2d(np.asarray(J, dtype=float))
        return jacobian_x(self.residual, x, f"constraint {self.name!r}")

    def value(self, x: np.ndarray) -> np.ndarray:
        if self.matrix is not None:
            return self.matrix @ x - self.offset
        if self.evaluator is not None:
            return self.evaluate(x)[0]
        return np.asarray(self.residual(np.asarray(x, dtype=float)), dtype=float).reshape(-1)

    def num_rows(self, x: np.ndarray) -> int:
        """Its number of rows, evaluated at the state ``x`` (a point on the manifold, e.g. the problem's
        x0: a residual built on the embedding, such as an angle, may be undefined at the origin)."""
        return self.matrix.shape[0] if self.matrix is not None else self.evaluate(np.asarray(x, dtype=float))[0].size


# -- rows of linear goal constraints --------------------------------------------------------
Rows = tuple[np.ndarray, np.ndarray]


def torus_rows(angles: np.ndarray, state_dim: int, offset: int = 0) -> Rows:
    """One tangential row per circle: -sin(q_g) x_i + cos(q_g) y_i = 0.

    On the circle this is sin(q_i - q_g): zero at the goal angle (and at its antipode,
    which a straight-line initialisation towards the goal never approaches).
    """
    angles = np.asarray(angles, dtype=float).reshape(-1)
    n = angles.size
    C = np.zeros((n, state_dim))
    for i, a in enumerate(angles):
        C[i, offset + 2 * i] = -np.sin(a)
        C[i, offset + 2 * i + 1] = np.cos(a)
    return C, np.zeros(n)


def quaternion_rows(q_goal: np.ndarray, state_dim: int, offset: int = 0) -> Rows:
    """Three rows: the vector part of conj(q_g) * q, zero exactly when q = +-q_g.

    Both signs are the same attitude, so the sign ambiguity needs no choice; the fourth
    direction (the norm) is kept by the dynamics and needs no row.
    """
    g = np.asarray(q_goal, dtype=float).reshape(4)
    g = g / np.linalg.norm(g)
    gw, gv = g[0], g[1:]
    skew = np.array([[0.0, -gv[2], gv[1]], [gv[2], 0.0, -gv[0]], [-gv[1], gv[0], 0.0]])
    C = np.zeros((3, state_dim))
    # vec(conj(g) * q) = gw qv - qw gv - gv x qv
    C[:, offset] = -gv
    C[:, offset + 1 : offset + 4] = gw * np.eye(3) - skew
    return C, np.zeros(3)


def euclidean_rows(values: np.ndarray, state_dim: int, offset: int = 0) -> Rows:
    """x[offset : offset + len(values)] = values."""
    values = np.asarray(values, dtype=float).reshape(-1)
    C = np.zeros((values.size, state_dim))
    C[:, offset : offset + values.size] = np.eye(values.size)
    return C, values


def linear_constraint(time: float, *rows: Rows, name: str = "goal") -> PointwiseConstraint:
    """Stack blocks of rows (from the helpers above) into one pointwise constraint."""
    if not rows:
        raise ValueError(f"constraint {name!r}: no rows given")
    C = np.vstack([r[0] for r in rows])
    d = np.concatenate([r[1] for r in rows])
    return PointwiseConstraint(time=time, matrix=C, offset=d, name=name)
