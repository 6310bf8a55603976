"""The discrete problem: one place that evaluates a problem's functions at a trajectory (X, U).

On the problem's grid (knots t_0..t_{K-1}, steps h_k, knot weights w_k) a trajectory is the
states X (K, N) and the controls U (K-1, m), u_k held over [t_k, t_{k+1}). Every solver of the
package reads the same functions of it:

- the dynamics residuals r_k(x_k, x_{k+1}, u_k) of the discretisation (transcription/discretization.py)
  and their Jacobians (ref:AffineDynamics_k);
- the pointwise constraints G^i(x(t_i)) at their knots;
- the penalised rows g_j(x_k) of the penalties at the knots, and (between_knots.py) at the
  sub-knot states x_{k,s} of each interval;
- the cost without the penalties, sum_k h_k (u_k' R u_k + u_k . F0u(x_k)) + sum_k w_k G_a(x_k),
  and the penalty integral sum_k w_k sum_j h(g_j(x_k)) + sum_k h_k sum_q h(g_q(x_{k,s})), h = max(0, .).

The SCP engine, the KKT Newton finish and the TrajOpt peer all evaluate them here, so a change
of one (a new row kind, another cost term) reaches every solver at once.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Optional

import numpy as np

from ..model.cost import control_energy
from ..model.penalty import as_penalty, hinge_total
from ..model.problem import Problem
from . import discretization
from .between_knots import IntervalRows
from .discretization import Linearization


@dataclass
class Linearized:
    """Everything the LEOCP needs from the nonlinear problem at one reference (X, U)."""

    X: np.ndarray
    U: np.ndarray
    dynamics: Linearization
    constraint_values: list[np.ndarray]  # G^i at their knots
    constraint_jacobians: list[np.ndarray]
    penalty_values: np.ndarray  # (K, P)
    penalty_jacobians: np.ndarray  # (K, P, N)
    state_cost_grad: np.ndarray  # (K, N)
    f0u: np.ndarray  # (K, m)
    f0u_jac: np.ndarray  # (K, m, N)
    interval_values: Optional[np.ndarray] = None  # (K-1, Q): the rows between the knots (between_knots.py)
    interval_jacobians: Optional[np.ndarray] = None  # (K-1, Q, 2N), over (x_k, x_{k+1})

    def finite(self) -> bool:
        """Every value and Jacobian is finite (a candidate that is not is rejected outright)."""
        d = self.dynamics
        arrays = [
            d.residual,
            d.jac_x0,
            d.jac_x1,
            d.jac_u,
            self.penalty_values,
            self.penalty_jacobians,
            self.state_cost_grad,
            self.f0u,
            self.f0u_jac,
            *self.constraint_values,
            *self.constraint_jacobians,
        ]
        if self.interval_values is not None:
            arrays += [self.interval_values, self.interval_jacobians]
        return all(np.isfinite(a).all() for a in arrays)

    def gradient_norm(self) -> float:
        """The largest gradient norm of a penalised row here, at the knots or between them (0 if none)."""
        norms = [0.0]
        for J in (self.penalty_jacobians, self.interval_jacobians):
            if J is not None and J.size:
                norms.append(float(np.max(np.linalg.norm(J, axis=2))))
        return max(norms)


def checked_rows(j: int, pen, rows, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A penalty's (values (K, P), Jacobians (K, P, N)) at the K knots X, or a ValueError naming the
    penalty (``pen``, as the problem has it) and what it returned: a wrong shape fails here, not in
    an einsum deep in the LEOCP."""
    K, N = X.shape
    P = int(pen.num_rows)
    try:
        g, J = rows
        g, J = np.asarray(g, dtype=float), np.asarray(J, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"problem.penalties[{j}] ({type(pen).__name__}).evaluate must return (values, jacobians), got {rows!r:.80}"
        ) from None
    if g.shape != (K, P) or J.shape != (K, P, N):
        raise ValueError(
            f"problem.penalties[{j}] ({type(pen).__name__}, num_rows = {P}) returned values of shape {g.shape} and "
            f"Jacobians of shape {J.shape} at {K} knots; expected ({K}, {P}) and ({K}, {P}, {N})"
        )
    return g, J


class DiscreteProblem:
    """A :class:`Problem` on its grid, evaluated at trajectories (this module's docstring).

    ``intervals`` are the rows between the knots of the problem's penalties (one
    :class:`IntervalRows`, which the LEOCP's builder shares); ``retimed`` keeps them for a problem
    that differs only in its horizon, start or guess.
    """

    def __init__(self, problem: Problem, intervals: Optional[IntervalRows] = None):
        self.problem = problem
        self.intervals = (
            intervals if intervals is not None else IntervalRows(problem.penalties, problem.system.state_dim)
        )

    def retimed(self, problem: Problem) -> "DiscreteProblem":
        """The same rows for ``problem``, a retiming of this one (same system, knots and penalties)."""
        return DiscreteProblem(problem, self.intervals)

    @property
    def num_interval_rows(self) -> int:
        """Q, the rows per interval between the knots (0 when no penalty declares any)."""
        return self.intervals.num_rows

    # -- the dynamics and the pointwise constraints ---------------------------------------------
    def residual(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """r (K-1, N); raises ``discretization.StageEquationsDiverged`` where it cannot be evaluated."""
        p = self.problem
        return discretization.residual(p.system, p.discretization, X, U, p.steps, p.substeps)

    def dynamics_error(self, X: np.ndarray, U: np.ndarray) -> float:
        """max |r_k| (inf where the stage equations diverge)."""
        try:
            return float(np.max(np.abs(self.residual(X, U)), initial=0.0))
        except discretization.StageEquationsDiverged:
            return np.inf

    def linearize_dynamics(self, X: np.ndarray, U: np.ndarray) -> Linearization:
        p = self.problem
        return discretization.linearize(p.system, p.discretization, X, U, p.steps, p.substeps)

    def dynamics_hessian(self, X: np.ndarray, U: np.ndarray, y: np.ndarray, eps: float = 1e-6) -> np.ndarray:
        """d^2 (y_k' r_k) / d(x_k, x_{k+1}, u_k)^2 of every interval (K-1, 2N + m, 2N + m)
        (``discretization.dynamics_hessian``)."""
        p = self.problem
        return discretization.dynamics_hessian(p.system, p.discretization, X, U, p.steps, y, eps, p.substeps)

    def constraint_rows(self, X: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """G^i(x(t_i)) and their Jacobians, one per pointwise constraint."""
        p = self.problem
        rows = [c.evaluate(X[k]) for c, k in zip(p.constraints, p.constraint_knots)]
        return [g for g, _ in rows], [J for _, J in rows]

    def constraint_values(self, X: np.ndarray) -> list[np.ndarray]:
        """G^i(x(t_i)) without their Jacobians."""
        p = self.problem
        return [c.value(X[k]) for c, k in zip(p.constraints, p.constraint_knots)]

    # -- the penalised rows -------------------------------------------------------------------
    def penalty_rows(self, X: np.ndarray, within: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
        """Every penalty's rows at the knots, side by side: values (K, P), Jacobians (K, P, N).
        ``within`` (per knot) lets a penalty leave out the rows deeper than that below their kink."""
        p = self.problem
        if not p.penalties:
            return np.zeros((X.shape[0], 0)), np.zeros((X.shape[0], 0, p.system.state_dim))
        parts = [
            checked_rows(j, given, pen.evaluate_within(X, within) if within is not None else pen.evaluate(X), X)
            for j, (given, pen) in enumerate(zip(p.penalties, map(as_penalty, p.penalties)))
        ]
        return np.concatenate([q[0] for q in parts], axis=1), np.concatenate([q[1] for q in parts], axis=1)

    def penalty_values(self, X: np.ndarray) -> np.ndarray:
        """The penalties' values at the knots, (K, P)."""
        p = self.problem
        if not p.penalties:
            return np.zeros((X.shape[0], 0))
        return np.concatenate([as_penalty(pen).evaluate(X)[0] for pen in p.penalties], axis=1)

    # -- cost and penalty -----------------------------------------------------------------
    def cost(self, X: np.ndarray, U: np.ndarray) -> float:
        """sum_k h_k (u_k' R u_k + u_k . F0u(x_k)) + sum_k w_k G_a(x_k): the cost without G_b."""
        p = self.problem
        h = p.steps
        cost = control_energy(h, U, p.cost_R)
        if p.cost.control_linear is not None:
            f0u, _ = p.cost.control_linear_terms(X[:-1], p.system.control_dim)
            cost += float(np.einsum("k,km,km->", h, U, f0u))
        if p.cost.state_cost is not None:
            ga, _ = p.cost.state_terms(X)
            cost += float(p.knot_weights @ ga)
        return cost

    def penalty_total(self, knot_values: np.ndarray, interval_values: Optional[np.ndarray] = None) -> float:
        """The integral of G_b: the knots' hinges weighted w_k, the rows between them h_k."""
        total = hinge_total(knot_values, self.problem.knot_weights)
        if interval_values is not None:
            total += hinge_total(interval_values, self.problem.steps)
        return total

    def penalty_integral(self, X: np.ndarray) -> float:
        """The integral of G_b at X, its rows between the knots included, without any gradient."""
        if not self.problem.penalties:
            return 0.0
        between = self.intervals.evaluate(X, with_gradient=False)[0] if self.intervals.num_rows else None
        return self.penalty_total(self.penalty_values(X), between)

    def hinge_sum(self, X: np.ndarray) -> float:
        """sum over the knots' rows of h(g) = max(0, g), unweighted (TrajOpt's l1 merit)."""
        return sum(float(np.maximum(as_penalty(q).evaluate(X)[0], 0.0).sum()) for q in self.problem.penalties)

    # -- everything at once -----------------------------------------------------------------
    def linearize(
        self, X: np.ndarray, U: np.ndarray, within: Optional[np.ndarray] = None
    ) -> tuple[Linearized, float, float]:
        """The linearisation at (X, U), with the seconds of its dynamics and of its rows and cost."""
        p = self.problem
        t0 = time.perf_counter()
        dyn = self.linearize_dynamics(X, U)
        t1 = time.perf_counter()
        gvals, gjacs = self.constraint_rows(X)
        pv, pj = self.penalty_rows(X, within)
        iv = ij = None
        if self.intervals.num_rows:
            iv, ij = self.intervals.evaluate(X, within)
        _, ga_grad = p.cost.state_terms(X)
        f0u, f0u_jac = p.cost.control_linear_terms(X, p.system.control_dim)
        t2 = time.perf_counter()
        return Linearized(X, U, dyn, gvals, gjacs, pv, pj, ga_grad, f0u, f0u_jac, iv, ij), t1 - t0, t2 - t1

    def linearized_penalty_total(self, lin: Linearized) -> float:
        """The integral of G_b at the reference of ``lin``."""
        return self.penalty_total(lin.penalty_values, lin.interval_values)
