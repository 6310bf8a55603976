"""The convex control set U: a box on the inputs and Euclidean balls over groups of inputs.

U = { u in R^m : lower <= u <= upper, ||u[g]||_2 <= r_g for every ball (g, r_g) }.

Boxes become bounding-box constraints of the convex subproblem; each ball becomes one
Lorentz cone per control interval, so a ball needs a conic solver (Clarabel).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class Ball:
    """||u[indices]||_2 <= radius."""

    indices: tuple[int, ...]
    radius: float


@dataclass
class ControlSet:
    """A convex, closed control set U inside R^m (assumption A1 of the paper wants it compact).

    Args:
        dim: m, the number of inputs.
        lower, upper: box bounds (length m); +-inf leaves an input unbounded.
        balls: Euclidean balls over groups of inputs.
    """

    dim: int
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    balls: list[Ball] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not isinstance(self.dim, (int, np.integer)) or self.dim < 1:
            raise ValueError(f"control_set.dim must be a positive integer, got {self.dim!r}")
        self.dim = int(self.dim)
        self.lower = self._bound("lower", self.lower, -np.inf)
        self.upper = self._bound("upper", self.upper, np.inf)
        bad = np.nonzero(self.lower > self.upper)[0]
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"control_set is empty: lower[{i}] = {self.lower[i]} > upper[{i}] = {self.upper[i]}"
            )
        balls = []
        for j, ball in enumerate(self.balls):
            if not isinstance(ball, Ball):
                ball = Ball(*ball)
            idx = tuple(int(i) for i in ball.indices)
            if len(idx) == 0:
                raise ValueError(f"control_set.balls[{j}].indices is empty")
            if len(set(idx)) != len(idx) or min(idx) < 0 or max(idx) >= self.dim:
                raise ValueError(
                    f"control_set.balls[{j}].indices = {idx} must be distinct inputs in [0, {self.dim})"
                )
            r = float(ball.radius)
            if not np.isfinite(r) or r <= 0.0:
                raise ValueError(f"control_set.balls[{j}].radius must be finite and > 0, got {ball.radius!r}")
            balls.append(Ball(idx, r))
        self.balls = balls

    def _bound(self, name: str, value, default: float) -> np.ndarray:
        if value is None:
            return np.full(self.dim, default)
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(self.dim, float(arr))
        if arr.shape != (self.dim,):
            raise ValueError(f"control_set.{name} must have shape ({self.dim},), got {arr.shape}")
        if np.isnan(arr).any():
            raise ValueError(f"control_set.{name} contains NaN: {arr}")
        return arr

    @classmethod
    def box(cls, lower: Sequence[float] | float, upper: Sequence[float] | float, dim: int | None = None) -> "ControlSet":
        """A box lower <= u <= upper (scalars broadcast when ``dim`` is given)."""
        if dim is None:
            dim = int(np.size(lower)) if np.ndim(lower) else int(np.size(upper))
        return cls(dim=dim, lower=lower, upper=upper)

    @classmethod
    def unbounded(cls, dim: int) -> "ControlSet":
        return cls(dim=dim)

    @property
    def needs_conic_solver(self) -> bool:
        return bool(self.balls)

    def violation(self, U: np.ndarray) -> float:
        """Largest violation of U over the rows of U (0 when every control is in the set)."""
        U = np.atleast_2d(U)
        v = max(0.0, float(np.max(U - self.upper[None, :], initial=0.0)), float(np.max(self.lower[None, :] - U, initial=0.0)))
        for ball in self.balls:
            v = max(v, float(np.max(np.linalg.norm(U[:, list(ball.indices)], axis=1) - ball.radius, initial=0.0)))
        return v


def add_control_set(prog, U: np.ndarray, control_set: "ControlSet") -> None:
    """Add u_k in U for every row u_k of the decision variables U: bounding boxes, and one
    Lorentz cone per interval and ball."""
    K1 = U.shape[0]
    lo, hi = np.tile(control_set.lower, K1), np.tile(control_set.upper, K1)
    if np.isfinite(lo).any() or np.isfinite(hi).any():
        prog.AddBoundingBoxConstraint(lo, hi, U.reshape(-1))
    for ball in control_set.balls:
        n = len(ball.indices)
        A = np.vstack([np.zeros((1, n)), np.eye(n)])
        b = np.concatenate([[ball.radius], np.zeros(n)])
        for k in range(K1):
            prog.AddLorentzConeConstraint(A, b, U[k, list(ball.indices)])
