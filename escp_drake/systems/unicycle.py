"""A unicycle (a car seen from above) on R^2 x S^1 inside R^4, with bounded speed and turn rate.

State x = (p_x, p_y, c, s), the heading on the unit circle as (cos th, sin th); controls
u = (v, w), the forward speed and the turn rate, in a box:

    p_x' = v c,   p_y' = v s,   c' = -w s,   s' = w c.

The heading's circle is kept by the flow (c c' + s s' = 0), so the midpoint rule keeps it
exactly once the discrete dynamics hold; E(x) = c^2 + s^2 - 1 only measures it. The car cannot
move sideways, which makes it the system where a poor guess (zero speed) linearises to an
infeasible LEOCP: the virtual controls of leocp.py are what carry it off such a guess.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ..model.control_set import ControlSet
from ..model.penalty import FunctionPenalty
from ..model.pointwise import PointwiseConstraint
from ..model.problem import Problem
from ..model.system import EmbeddedSystem


def _dynamics(x, u):
    out = np.empty(4, dtype=np.result_type(x, u))
    out[0] = u[0] * x[2]
    out[1] = u[0] * x[3]
    out[2] = -u[1] * x[3]
    out[3] = u[1] * x[2]
    return out


def _batch(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    v, w = U[:, 0], U[:, 1]
    return np.stack([v * X[:, 2], v * X[:, 3], -w * X[:, 3], w * X[:, 2]], axis=1)


def _batch_jacobian(X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    K = X.shape[0]
    v, w = U[:, 0], U[:, 1]
    A = np.zeros((K, 4, 4))
    A[:, 0, 2], A[:, 1, 3], A[:, 2, 3], A[:, 3, 2] = v, v, -w, w
    B = np.zeros((K, 4, 2))
    B[:, 0, 0], B[:, 1, 0], B[:, 2, 1], B[:, 3, 1] = X[:, 2], X[:, 3], -X[:, 3], X[:, 2]
    return A, B


def unicycle_system(max_speed: float = 1.0, max_turn_rate: float = 1.0) -> EmbeddedSystem:
    """The unicycle, |v| <= max_speed, |w| <= max_turn_rate."""
    for name, value in (("max_speed", max_speed), ("max_turn_rate", max_turn_rate)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return EmbeddedSystem(
        name="unicycle R^2 x S^1",
        state_dim=4,
        control_dim=2,
        dynamics=_dynamics,
        manifold_residual=lambda X: np.asarray(X)[..., 2:3] ** 2 + np.asarray(X)[..., 3:4] ** 2 - 1.0,
        control_set=ControlSet(dim=2, lower=[-max_speed, -max_turn_rate], upper=[max_speed, max_turn_rate]),
        batch_dynamics=_batch,
        batch_jacobian=_batch_jacobian,
        state_names=["x", "y", "cos heading", "sin heading"],
        control_names=["speed", "turn rate"],
        state_groups={"position": [0, 1], "heading": [2, 3]},
        unit_norm_groups=[[2, 3]],
    )


def pose(x: float, y: float, heading: float) -> np.ndarray:
    """The embedded state of a pose."""
    return np.array([x, y, np.cos(heading), np.sin(heading)])


def pose_goal(time: float, x: float, y: float, heading: float) -> PointwiseConstraint:
    """p = (x, y) and the heading's tangential row -sin(th_f) c + cos(th_f) s = 0 at ``time``: three
    rows of full rank on R^2 x S^1 (assumption A1), where fixing c and s would add a redundant one."""
    M = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, -np.sin(heading), np.cos(heading)]])
    return PointwiseConstraint(time=time, matrix=M, offset=M @ pose(x, y, heading), name="goal pose")


def disc_penalty(
    centres: Sequence[Sequence[float]], radii: Sequence[float], margin: float = 0.05, between_knots: int = 3
) -> FunctionPenalty:
    """Rows r_i + margin - |p - c_i| <= 0 for discs (centres (n, 2), radii (n,)), also between the knots."""
    C = np.asarray(centres, dtype=float).reshape(-1, 2)
    R = np.asarray(radii, dtype=float).reshape(-1)
    if R.shape != (C.shape[0],) or np.any(R <= 0):
        raise ValueError(f"discs: {C.shape[0]} centres need as many radii > 0, got {R!r}")

    def rows(x):
        d = np.array([x[0] - c[0] for c in C], dtype=object), np.array([x[1] - c[1] for c in C], dtype=object)
        return np.array([R[i] + margin - (d[0][i] ** 2 + d[1][i] ** 2) ** 0.5 for i in range(C.shape[0])])

    return FunctionPenalty(rows, C.shape[0], "discs", between_knots=between_knots, violation_slack=margin)


def straight_guess(start: np.ndarray, goal: np.ndarray, num_knots: int) -> tuple[np.ndarray, np.ndarray]:
    """The straight line between two poses, the heading's angle interpolated, zero controls."""
    s = np.linspace(0.0, 1.0, num_knots)[:, None]
    a0, a1 = np.arctan2(start[3], start[2]), np.arctan2(goal[3], goal[2])
    a1 = a0 + (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
    X = np.hstack([(1 - s) * start[:2] + s * goal[:2], np.cos((1 - s) * a0 + s * a1), np.sin((1 - s) * a0 + s * a1)])
    return X, np.zeros((num_knots - 1, 2))


def unicycle_problem(
    start: np.ndarray,
    goal: np.ndarray,
    discs: Optional[tuple] = None,
    horizon: float = 12.0,
    num_knots: int = 60,
    margin: float = 0.05,
    **problem_kwargs,
) -> Problem:
    """Pose to pose among discs ((centres, radii)), from the straight line with zero controls."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    penalties = [disc_penalty(*discs, margin=margin)] if discs is not None else []
    kwargs = {"initial_guess": straight_guess(start, goal, num_knots), **problem_kwargs}
    return Problem(
        unicycle_system(),
        horizon,
        num_knots,
        start,
        [pose_goal(horizon, goal[0], goal[1], float(np.arctan2(goal[3], goal[2])))],
        penalties=penalties,
        **kwargs,
    )
