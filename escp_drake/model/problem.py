"""The trajectory optimisation problem (EOCP of the paper): horizon, knots, start, waypoints, cost.

Every field is checked when the problem is made, so bad input fails with a ``ValueError``
naming the field and the value before any work starts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from .cost import Cost
from .instance import InstanceDescription
from .schemes import SCHEMES as DISCRETIZATIONS, check_substeps
from .penalty import StateConstraintPenalty
from .pointwise import PointwiseConstraint
from .system import EmbeddedSystem


def _finite_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape {shape}: {exc}") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} contains a non-finite value {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}")
    return arr


@dataclass
class Problem:
    """A fixed-horizon trajectory optimisation problem on an embedded manifold.

    Args:
        system: the embedded system.
        horizon: T > 0 (seconds).
        num_knots: K >= 2 knots on a uniform grid t_k = k T / (K - 1); one control per interval.
        x0: the initial state; it must lie on the manifold (|E(x0)| <= manifold_tolerance).
        constraints: pointwise constraints G^i(x(t_i)) = 0 at increasing knot times in (0, T];
            the last one is the goal region.
        cost: the running cost (identity R by default).
        penalties: penalised state constraints (the G_b term).
        discretization: "midpoint" (default: x_{k+1} = x_k + h F((x_k + x_{k+1})/2, u_k), which
            keeps every quadratic invariant of the flow, so the discrete iterate stays on
            circles, spheres and unit quaternions exactly once the dynamics hold) or
            "trapezoidal" (the paper's rule, x_{k+1} = x_k + h/2 (F(x_k, u_k) + F(x_{k+1}, u_k)),
            whose quaternion norm drifts by about h^2 |w|^2 / 16 between knots), or "gauss2"
            (two-stage Gauss-Legendre collocation, condensed: fourth order, and it keeps the
            quadratic invariants exactly like the midpoint rule; see discretization.py).
        substeps: "gauss2" only: s Gauss steps of h / s carry the state across each interval with
            its control held (transcription/discretization.py), for a plan that must replay on an
            unstable plant; the knots, controls and program size stay. 1 (default): one step.
        initial_guess: (X (K, N), U (K-1, m)); by default the interpolated guess on the manifold
            (:func:`escp_drake.model.guesses.interpolated_guess`).
        manifold_tolerance: how far from the manifold x0 and the initial guess's states may be.
        instance: what a robot's problem builder drew (start, goal, seed, scene); never read by
            the solver.
        goal_tolerance: the task's own tolerance on the goal rows in the Simulator's validation:
            the replay passes only if it ends with max |G| at most this (and at most the
            discretisation's bound, sim/validation.py). None: the discretisation's bound alone. Never
            read by the solver; a task states it where that bound says nothing about reaching
            the goal (an unstable swing-up replayed open loop).
    """

    system: EmbeddedSystem
    horizon: float
    num_knots: int
    x0: np.ndarray
    constraints: Sequence[PointwiseConstraint]
    cost: Cost = field(default_factory=Cost)
    penalties: Sequence[StateConstraintPenalty] = ()
    discretization: str = "midpoint"
    initial_guess: Optional[tuple[np.ndarray, np.ndarray]] = None
    manifold_tolerance: float = 1e-9
    instance: Optional[InstanceDescription] = None
    goal_tolerance: Optional[float] = None
    substeps: int = 1
    # the interpolated guess, made at the first default_guess() (not an argument)
    _interpolated: Optional[tuple[np.ndarray, np.ndarray]] = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        sys = self.system
        if not isinstance(sys, EmbeddedSystem):
            raise ValueError(f"problem.system must be an EmbeddedSystem, got {type(sys).__name__}")
        N, m = sys.state_dim, sys.control_dim
        try:
            T = float(self.horizon)
        except (TypeError, ValueError):
            raise ValueError(f"problem.horizon must be a number, got {self.horizon!r}") from None
        if not np.isfinite(T) or T <= 0.0:
            raise ValueError(f"problem.horizon must be finite and > 0, got {self.horizon!r}")
        self.horizon = T
        if isinstance(self.num_knots, bool) or not isinstance(self.num_knots, (int, np.integer)):
            raise ValueError(f"problem.num_knots must be an integer, got {self.num_knots!r}")
        if self.num_knots < 2:
            raise ValueError(f"problem.num_knots must be at least 2, got {self.num_knots}")
        self.num_knots = int(self.num_knots)
        if self.discretization not in DISCRETIZATIONS:
            raise ValueError(f"problem.discretization must be one of {DISCRETIZATIONS}, got {self.discretization!r}")
        self.substeps = check_substeps(self.discretization, self.substeps)
        tol = float(self.manifold_tolerance)
        if not np.isfinite(tol) or tol < 0:
            raise ValueError(f"problem.manifold_tolerance must be finite and >= 0, got {self.manifold_tolerance!r}")
        self.x0 = _finite_array("problem.x0", self.x0, (N,))
        e0 = sys.manifold_error(self.x0)
        if not np.isfinite(e0) or e0 > tol:
            raise ValueError(
                f"problem.x0 is off the manifold: max|E(x0)| = {e0:.3e} > manifold_tolerance = {tol:.1e} "
                f"(x0 = {self.x0})"
            )
        self._check_dynamics()
        self.cost_R = self.cost.resolved_R(m)
        self._check_constraints()
        for j, pen in enumerate(self.penalties):
            if not isinstance(pen, StateConstraintPenalty):
                raise ValueError(f"problem.penalties[{j}] has no num_rows/evaluate: {pen!r}")
            if int(pen.num_rows) < 1:
                raise ValueError(f"problem.penalties[{j}].num_rows must be >= 1, got {pen.num_rows}")
        if self.initial_guess is not None:
            self.initial_guess = self._check_guess(self.initial_guess, tol)
        if self.instance is not None and not isinstance(self.instance, InstanceDescription):
            raise ValueError(
                f"problem.instance must be an InstanceDescription or None, got {type(self.instance).__name__}"
            )
        if self.goal_tolerance is not None:
            try:
                g = float(self.goal_tolerance)
            except (TypeError, ValueError):
                why = f"problem.goal_tolerance must be a number or None, got {self.goal_tolerance!r}"
                raise ValueError(why) from None
            if not np.isfinite(g) or g <= 0.0:
                raise ValueError(f"problem.goal_tolerance must be finite and > 0, got {self.goal_tolerance!r}")
            self.goal_tolerance = g

    def _check_dynamics(self) -> None:
        """F and its Jacobians at x0 (with the control in U nearest 0) have the system's shapes: a
        dynamics of the wrong length would otherwise be broadcast and solved."""
        sys = self.system
        N, m = sys.state_dim, sys.control_dim
        u0 = np.clip(np.zeros(m), sys.control_set.lower, sys.control_set.upper)
        try:
            F = np.asarray(sys.dynamics(self.x0, u0), dtype=float)
        except Exception as exc:  # a user's function: whatever it raises is named here
            raise ValueError(f"system.dynamics(x0, u) raised {type(exc).__name__}: {exc}") from None
        if F.shape != (N,):
            raise ValueError(f"system.dynamics(x0, u) returned shape {F.shape}, expected ({N},) (state_dim = {N})")
        Fb, A, B = sys.f_and_jacobians(self.x0[None, :], u0[None, :])
        for name, arr, shape in (("F", Fb, (1, N)), ("dF/dx", A, (1, N, N)), ("dF/du", B, (1, N, m))):
            if np.shape(arr) != shape:
                raise ValueError(f"system {name} at x0 has shape {np.shape(arr)}, expected {shape}")

    def _check_constraints(self) -> None:
        if len(self.constraints) == 0:
            raise ValueError("problem.constraints is empty: give at least the goal constraint")
        K, T = self.num_knots, self.horizon
        h = T / (K - 1)
        prev = 0.0
        self.constraint_knots: list[int] = []
        for i, c in enumerate(self.constraints):
            if not isinstance(c, PointwiseConstraint):
                raise ValueError(f"problem.constraints[{i}] must be a PointwiseConstraint, got {type(c).__name__}")
            t = float(c.time)
            if not np.isfinite(t) or t <= 0.0 or t > T * (1 + 1e-12):
                raise ValueError(f"problem.constraints[{i}].time = {c.time!r} is outside (0, T] = (0, {T}]")
            if t <= prev:
                raise ValueError(
                    f"problem.constraints[{i}].time = {t} is not after the previous time {prev}: times must increase"
                )
            k = int(round(t / h))
            if abs(k * h - t) > 1e-9 * max(T, 1.0):
                raise ValueError(
                    f"problem.constraints[{i}].time = {t} is not a knot time (spacing T/(K-1) = {h:.6g}); "
                    f"nearest knot times are {max(k - 1, 0) * h:.6g} and {k * h:.6g}"
                )
            if c.matrix is not None and c.matrix.shape[1] != self.system.state_dim:
                raise ValueError(
                    f"problem.constraints[{i}].matrix has {c.matrix.shape[1]} columns, "
                    f"expected state_dim = {self.system.state_dim}"
                )
            g, J = c.evaluate(self.x0)
            if J.shape != (g.size, self.system.state_dim) or g.size == 0:
                raise ValueError(f"problem.constraints[{i}] returned a Jacobian of shape {J.shape} for {g.size} rows")
            if not (np.isfinite(g).all() and np.isfinite(J).all()):
                raise ValueError(
                    f"problem.constraints[{i}] ({c.name!r}) is not finite at x0: G = {g.tolist()} (a NaN or inf in "
                    f"the goal it was made from?)"
                )
            self.constraint_knots.append(k)
            prev = t

    def _check_guess(self, guess, tol: float) -> tuple[np.ndarray, np.ndarray]:
        try:
            X, U = guess
        except (TypeError, ValueError):
            raise ValueError("problem.initial_guess must be a pair (X, U)") from None
        K, N, m = self.num_knots, self.system.state_dim, self.system.control_dim
        X = _finite_array("problem.initial_guess[0] (states)", X, (K, N))
        U = _finite_array("problem.initial_guess[1] (controls)", U, (K - 1, m))
        E = np.abs(np.asarray(self.system.manifold_residual(X), dtype=float)).reshape(K, -1)
        if E.size:
            off = np.flatnonzero(E.max(axis=1) > tol)
            if off.size:
                k = int(off[0])
                raise ValueError(
                    f"problem.initial_guess[0] (states): knot {k} is off the manifold, max|E(x_{k})| = "
                    f"{E[k].max():.3e} > manifold_tolerance = {tol:.1e} ({off.size} knots off it; "
                    f"escp_drake.model.guesses.project_to_manifold moves them onto it)"
                )
        return X, U

    def retimed(self, horizon: float, **changes) -> "Problem":
        """The same problem over ``horizon`` on the same knots, its constraints at the old horizon
        (the goal) moved to the new one, and any other field in ``changes`` (one replace, one check);
        ValueError if a constraint elsewhere would have to move."""
        horizon = float(horizon)
        if horizon != self.horizon:
            if any(abs(c.time - self.horizon) > 1e-12 * self.horizon for c in self.constraints):
                raise ValueError("problem.retimed: only constraints at the horizon (the goal) can move with it")
            changes.update(
                horizon=horizon, constraints=[dataclasses.replace(c, time=horizon) for c in self.constraints]
            )
        return dataclasses.replace(self, **changes)

    # -- the grid ---------------------------------------------------------------------------
    @property
    def times(self) -> np.ndarray:
        return np.linspace(0.0, self.horizon, self.num_knots)

    @property
    def steps(self) -> np.ndarray:
        """Interval lengths h_k, (K-1,)."""
        return np.diff(self.times)

    @property
    def knot_weights(self) -> np.ndarray:
        """Trapezoidal quadrature weights of state terms on the knots, (K,)."""
        h = self.steps
        w = np.zeros(self.num_knots)
        w[:-1] += 0.5 * h
        w[1:] += 0.5 * h
        return w

    def default_guess(self) -> tuple[np.ndarray, np.ndarray]:
        """``initial_guess``, or else the interpolated guess of escp_drake/model/guesses.py: through x0 and a
        point of each pointwise constraint on the manifold, with fitted controls (made once)."""
        if self.initial_guess is not None:
            return self.initial_guess[0].copy(), self.initial_guess[1].copy()
        if self._interpolated is None:
            from .guesses import interpolated_guess

            self._interpolated = interpolated_guess(self)
        return self._interpolated[0].copy(), self._interpolated[1].copy()
