"""The convex control set U: a box on the inputs and Euclidean balls over groups of inputs.

U = { u in R^m : lower <= u <= upper, ||u[g]||_2 <= r_g for every ball (g, r_g) }.

Boxes become one bounding-box constraint of the convex subproblem (``ControlBox``, whose
bounds the LEOCP leaves out while they cannot bind); each ball becomes one Lorentz cone per
control interval (``ControlBalls``, added to the LEOCP only once they can bind), so a ball needs
a conic solver (Clarabel).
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
            raise ValueError(f"control_set is empty: lower[{i}] = {self.lower[i]} > upper[{i}] = {self.upper[i]}")
        balls = []
        for j, ball in enumerate(self.balls):
            if not isinstance(ball, Ball):
                ball = Ball(*ball)
            idx = tuple(int(i) for i in ball.indices)
            if len(idx) == 0:
                raise ValueError(f"control_set.balls[{j}].indices is empty")
            if len(set(idx)) != len(idx) or min(idx) < 0 or max(idx) >= self.dim:
                raise ValueError(f"control_set.balls[{j}].indices = {idx} must be distinct inputs in [0, {self.dim})")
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
    def box(
        cls, lower: Sequence[float] | float, upper: Sequence[float] | float, dim: int | None = None
    ) -> "ControlSet":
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

    def project(self, U: np.ndarray) -> np.ndarray:
        """Each row of U clipped into the box, then each ball's inputs scaled onto the ball where
        they leave it (into U itself when 0 lies in the box, as for every built-in set)."""
        out = np.clip(np.atleast_2d(np.asarray(U, dtype=float)), self.lower, self.upper)
        for ball in self.balls:
            idx = list(ball.indices)
            norm = np.linalg.norm(out[:, idx], axis=1)
            scale = np.where(norm > ball.radius, ball.radius / np.maximum(norm, 1e-300), 1.0)
            out[:, idx] *= scale[:, None]
        return out

    def violation(self, U: np.ndarray) -> float:
        """Largest violation of U over the rows of U (0 when every control is in the set)."""
        U = np.atleast_2d(U)
        v = max(
            0.0,
            float(np.max(U - self.upper[None, :], initial=0.0)),
            float(np.max(self.lower[None, :] - U, initial=0.0)),
        )
        for ball in self.balls:
            v = max(v, float(np.max(np.linalg.norm(U[:, list(ball.indices)], axis=1) - ball.radius, initial=0.0)))
        return v


class ControlBox:
    """The box lower <= u_k <= upper of U in a program, as one bounding-box binding whose
    entries can be left out (written as -inf / +inf) while they cannot bind.

    Left-out entries cost the solver nothing. A program solved without
    some bounds has the full program's solution whenever that solution keeps every left-out
    bound strictly (``refill`` checks, and the caller solves again if not): the full program's
    feasible set is smaller and contains it.
    """

    def __init__(self, prog, U: np.ndarray, control_set: "ControlSet", band: float = 0.25, tolerance: float = 1e-9):
        K1 = U.shape[0]
        self.lower = np.tile(control_set.lower, (K1, 1))
        self.upper = np.tile(control_set.upper, (K1, 1))
        span = control_set.upper - control_set.lower
        finite = np.concatenate(
            [
                np.abs(control_set.lower[np.isfinite(control_set.lower)]),
                np.abs(control_set.upper[np.isfinite(control_set.upper)]),
                [1.0],
            ]
        )
        # "near a bound": within band of the box's width (of max(1, the largest finite bound) for a
        # one-sided input)
        self.band = band * np.where(np.isfinite(span), span, finite.max())[None, :]
        self.tolerance = tolerance
        self.binding = prog.AddBoundingBoxConstraint(self.lower.reshape(-1), self.upper.reshape(-1), U.reshape(-1))
        self.in_lower, self.in_upper = np.isfinite(self.lower), np.isfinite(self.upper)

    @property
    def left_out(self) -> int:
        """How many finite bounds are not in the program."""
        return int((np.isfinite(self.lower) & ~self.in_lower).sum() + (np.isfinite(self.upper) & ~self.in_upper).sum())

    def select(self, *controls: np.ndarray) -> None:
        """Keep in only the bounds that one of ``controls`` (the reference, the last solution)
        comes within the band of."""
        near_lo, near_hi = np.zeros(self.lower.shape, dtype=bool), np.zeros(self.upper.shape, dtype=bool)
        for U in controls:
            if U is not None:
                near_lo |= U - self.lower <= self.band
                near_hi |= self.upper - U <= self.band
        self.in_lower, self.in_upper = np.isfinite(self.lower) & near_lo, np.isfinite(self.upper) & near_hi
        self._write()

    def everything(self) -> None:
        self.in_lower, self.in_upper = np.isfinite(self.lower), np.isfinite(self.upper)
        self._write()

    def refill(self, U: np.ndarray, everything: bool = False) -> bool:
        """After a solve at U: put back the left-out bounds that U does not keep strictly (every
        bound when ``everything``). True when the program changed and must be solved again."""
        scale = self.tolerance * np.maximum(1.0, np.abs(U))
        add_lo = np.isfinite(self.lower) & ~self.in_lower & (U <= self.lower + scale)
        add_hi = np.isfinite(self.upper) & ~self.in_upper & (U >= self.upper - scale)
        if not (add_lo.any() or add_hi.any()):
            return False
        if everything:
            self.everything()
        else:
            self.in_lower, self.in_upper = self.in_lower | add_lo, self.in_upper | add_hi
            self._write()
        return True

    def _write(self) -> None:
        self.binding.evaluator().set_bounds(
            np.where(self.in_lower, self.lower, -np.inf).reshape(-1),
            np.where(self.in_upper, self.upper, np.inf).reshape(-1),
        )


class ControlBalls:
    """The balls ||u_k[g]|| <= r_g of U in a program, one Lorentz cone per interval and ball, each
    added only once it can bind.

    A cone is added when a control it bounds (the reference's, the last solution's, or a
    solution that does not keep it strictly) comes within ``band`` of its radius, and stays from
    then on: a cone that cannot bind changes no solution, and removing it would cost as much as
    adding it.
    The solution of a program without some cones is that of the full program whenever it keeps
    every left-out ball strictly (``refill`` checks, and the caller solves again if not).
    """

    def __init__(self, prog, U: np.ndarray, control_set: "ControlSet", band: float = 0.25, tolerance: float = 1e-9):
        self.prog, self.U = prog, U
        self.balls = list(control_set.balls)
        self.band, self.tolerance = band, tolerance
        self.bindings: dict = {}  # (k, ball index) -> binding

    @property
    def left_out(self) -> int:
        return self.U.shape[0] * len(self.balls) - len(self.bindings)

    def _norms(self, U: np.ndarray) -> np.ndarray:
        """(K-1, balls): ||u_k[g]|| / r_g."""
        return np.stack([np.linalg.norm(U[:, list(b.indices)], axis=1) / b.radius for b in self.balls], axis=1)

    def _add(self, mask: np.ndarray) -> bool:
        added = False
        # ball by ball, interval by interval: the order the cones had when every one was added at
        # once, which the baselines' own programs keep (the solver's rounding depends on it)
        for j, k in zip(*np.nonzero(mask.T)):
            key = (int(k), int(j))
            if key not in self.bindings:
                ball = self.balls[j]
                n = len(ball.indices)
                A = np.vstack([np.zeros((1, n)), np.eye(n)])
                b = np.concatenate([[ball.radius], np.zeros(n)])
                self.bindings[key] = self.prog.AddLorentzConeConstraint(A, b, self.U[key[0], list(ball.indices)])
                added = True
        return added

    def select(self, *controls: np.ndarray) -> None:
        """Add the cones that one of ``controls`` comes within the band of."""
        for U in controls:
            if U is not None:
                self._add(self._norms(U) >= 1.0 - self.band)

    def everything(self) -> None:
        self._add(np.ones((self.U.shape[0], len(self.balls)), dtype=bool))

    def refill(self, U: np.ndarray, everything: bool = False) -> bool:
        """After a solve at U: add the left-out cones that U does not keep strictly (every cone
        when ``everything``). True when the program changed and must be solved again."""
        outside = self._norms(U) >= 1.0 - self.tolerance
        if everything and outside.any():
            before = len(self.bindings)
            self.everything()
            return len(self.bindings) > before
        return self._add(outside)


def add_control_set(prog, U: np.ndarray, control_set: "ControlSet") -> "ControlBox | None":
    """Add u_k in U for every row u_k of the decision variables U: one bounding box (returned,
    with every bound in; None when U has no finite bound), and one Lorentz cone per interval and
    ball (see :func:`add_screened_control_set` for a program that leaves out what cannot bind)."""
    box, balls = add_screened_control_set(prog, U, control_set)
    if balls is not None:
        balls.everything()
    return box


def add_screened_control_set(
    prog, U: np.ndarray, control_set: "ControlSet"
) -> "tuple[ControlBox | None, ControlBalls | None]":
    """u_k in U as (ControlBox with every bound in, ControlBalls with no cone yet): the caller
    selects and refills them around each solve (the LEOCP, leocp.py). None for an absent part."""
    box = None
    if np.isfinite(control_set.lower).any() or np.isfinite(control_set.upper).any():
        box = ControlBox(prog, U, control_set)
    return box, (ControlBalls(prog, U, control_set) if control_set.balls else None)
