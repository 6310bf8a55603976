"""The PMP pieces both shooters use: parameters, reports, contacts, the control law, the
state-costate flow, and the costates read from the LEOCP duals (the equations are in
escp_drake/finish/shooting.py's docstring).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..model.checks import integer_at_least
from .base import FinishParameters
from .complementarity import fischer_burmeister  # noqa: F401 (re-exported for the shooters)
from ..model.problem import Problem
from ..transcription.duals import Duals


@dataclass
class ShootingParameters(FinishParameters):
    """Settings of the shooting finisher.

    Args:
        method: "multiple" (default: every knot interval one arc, the knot states and costates
            unknowns; escp_drake/finish/multiple_shooting.py) or "single" (the costate at t = 0 and
            the multipliers only; one integration over [0, T]).
        control: "held" (default: one control u_k per knot interval, as the LEOCP, the result
            and the Simulator replay have it; the maximality condition is then that of the
            sampled-data problem, u_k = Proj_U(R^{-1} b_k / 2) with b_k the interval mean of
            dF/du' p - F0u, and u_k are unknowns; multiple shooting only) or "continuous"
            (u(t) = Proj_U(R^{-1} b(t) / 2) at every instant: the continuous-time PMP, whose
            optimum the tests compare with analytic ones; replayed with interval means it
            deviates from the Simulator by O(h^2)).
        substeps: RK4 steps per knot interval.
        max_newton: Gauss-Newton iterations per attempt.
        tolerance: convergence when every goal, waypoint and contact row is below
            ``tolerance`` and the transversality rows below ``tolerance * (1 + |p(T)|)``.
        trigger_step: try shooting after an accepted SCP iteration whose relative step is at
            most this (the duals have settled), at most ``max_attempts`` times per solve.
        max_attempts: shooting attempts per solve.
        goal_tolerance: acceptance: max |G^i(x(t_i))| of the integrated trajectory.
        contact_band: the knots whose largest penalised row is above -contact_band at the
            iterate (or whose hinge multiplier is positive) are contact candidates: their
            multiplier is an unknown under complementarity (Fischer-Burmeister rows).
        divergence_factor: an attempt stops when the residual grows past this factor of the
            first one (a diverging shooting falls back to SCP at once).
        contraction: an attempt also stops when a Gauss-Newton iteration does not shrink the
            residual's scaled norm by at least this factor (Newton near a solution contracts
            far faster; a slow one costs more than the SCP iterations it would save).
    """

    method: str = "multiple"
    control: str = "held"
    substeps: int = 1
    max_newton: int = 6
    tolerance: float = 1e-10
    trigger_step: float = 5e-3
    max_attempts: int = 3
    goal_tolerance: float = 1e-7
    contact_band: float = 5e-3
    divergence_factor: float = 1e2
    contraction: float = 0.5

    def __post_init__(self) -> None:
        if self.method not in ("multiple", "single"):
            raise ValueError(f"shooting.method must be 'multiple' or 'single', got {self.method!r}")
        if self.control not in ("held", "continuous"):
            raise ValueError(f"shooting.control must be 'held' or 'continuous', got {self.control!r}")
        if self.method == "single" and self.control == "held":
            raise ValueError(
                "shooting.control = 'held' needs shooting.method = 'multiple' (the held controls are unknowns)"
            )
        for name in ("substeps", "max_newton", "max_attempts"):
            integer_at_least(f"shooting.{name}", getattr(self, name), 1)
        for name in ("tolerance", "trigger_step", "goal_tolerance", "contact_band", "divergence_factor", "contraction"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"shooting.{name} must be a finite number > 0, got {v!r}")

    def create(self):
        from .shooting import ShootingFinish  # shooting.py builds on this module

        return ShootingFinish(self)


@dataclass
class Contact:
    """A knot where the iterate rides penalty ``penalty``'s largest row at g = 0, with multiplier ``nu``."""

    knot: int
    penalty: int
    nu: float


@dataclass
class ShootingReport:
    """What one shooting attempt did; ``success`` means its trajectory was accepted."""

    success: bool
    message: str
    newton_iterations: int
    residual: float
    costate0: np.ndarray  # converged (or last) p(0-)
    costate0_from_duals: np.ndarray  # the warm start
    jumps: list[np.ndarray] = field(default_factory=list)  # nu_i of the waypoints before the goal
    contacts: list[Contact] = field(default_factory=list)  # with the solved multipliers
    continuous_cost: float = np.nan  # integral of u'Ru + u.F0u + G_a (without G_b), Simpson on the stages
    goal_error: float = np.nan
    worst_violation: float = np.nan  # max over knots of g (minus a penalty's margin); <= 0: collision-free, in limits
    states: Optional[np.ndarray] = None  # (K, N) at the knots
    controls: Optional[np.ndarray] = None  # (K-1, m) Simpson means per interval
    costates: Optional[np.ndarray] = None  # (K, 2, N): p(t_k-) and p(t_k+)
    wall_time: float = 0.0
    counted = True  # every attempt integrates
    duals = None  # the result keeps the SCP iterate's duals

    @property
    def dual_agreement(self) -> float:
        """|p(0) from the duals - converged p(0)| / |converged p(0)|: how well the duals predicted it."""
        return float(
            np.linalg.norm(self.costate0_from_duals - self.costate0) / max(np.linalg.norm(self.costate0), 1e-300)
        )


def costate_from_duals(
    problem: Problem, duals: Duals, X: np.ndarray, omega: float, contact_band: float = 5e-3
) -> tuple[np.ndarray, list[np.ndarray], list[Contact]]:
    """The shooting's warm start (p(0-), [nu_i], contacts) from the LEOCP duals at the iterate X.

    p(0-) = -duals.initial. p(t_{k+1/2}) ~ -duals.dynamics[k], so the waypoint jump nu_i is the
    least-squares solution of dG^i/dx' nu_i = p(t_{k_i + 1/2}) - p(t_{k_i - 1/2}). Contact
    candidates are the knots whose largest row of a penalty is above -``contact_band`` or whose
    hinge multipliers ``duals.penalties`` (summed over that penalty's rows) are positive; that
    sum is the candidate's starting multiplier.
    """
    p = -np.asarray(duals.dynamics)
    jumps = []
    for c, k in zip(problem.constraints[:-1], problem.constraint_knots[:-1]):
        _, J = c.evaluate(X[k])
        jumps.append(np.linalg.lstsq(J.T, p[k] - p[k - 1], rcond=None)[0])
    contacts: list[Contact] = []
    off = 0
    lam = np.asarray(duals.penalties)
    w = problem.knot_weights
    for j, pen in enumerate(problem.penalties):
        G, _ = pen.evaluate(X)
        P = int(pen.num_rows)
        for k in range(problem.num_knots):
            nu = float(lam[k, off : off + P].sum()) if lam.size else 0.0
            cap = omega * w[k]
            if G[k].max() >= -contact_band or nu > 1e-9 * cap:
                contacts.append(Contact(k, j, nu))
        off += P
    return -np.asarray(duals.initial, dtype=float), jumps, contacts


def contact_terms(problem: Problem, contact_cols: dict, k: int, x: np.ndarray, z: np.ndarray):
    """The contacts' share of p's jump at knot k, their terms and every penalty's largest row.

    ``contact_cols`` maps (knot, penalty index) to the column of that contact's multiplier in
    z. Returns (sum_c nu_c grad g_c, [(column, g_c, grad g_c)] in penalty order, [max_j g_j per
    penalty]), g_c being the penalty's largest row at x.
    """
    jump = np.zeros(x.shape[0])
    terms, gmax = [], []
    for j, pen in enumerate(problem.penalties):
        G, J = pen.evaluate(x[None])
        i = int(np.argmax(G[0]))
        gmax.append(float(G[0, i]))
        col = contact_cols.get((k, j))
        if col is not None:
            terms.append((col, float(G[0, i]), J[0, i]))
            jump += z[col] * J[0, i]
    return jump, terms, gmax


class ControlLaw:
    """u*(x, p) = argmin_{u in U} u'Ru - u . b, the maximality condition, over a batch of states."""

    def __init__(self, problem: Problem):
        cs, R = problem.system.control_set, problem.cost_R
        m = problem.system.control_dim
        self.R_inv = np.linalg.inv(R)
        in_ball = np.zeros(m, dtype=bool)
        for ball in cs.balls:
            idx = list(ball.indices)
            block = R[np.ix_(idx, idx)]
            if (
                not np.allclose(block, block[0, 0] * np.eye(len(idx)))
                or np.abs(np.delete(R[idx], idx, axis=1)).max(initial=0) > 0
            ):
                raise ValueError(
                    f"shooting: cost.R must be a multiple of the identity on the ball inputs {idx} and "
                    f"uncoupled from the rest (the projection onto the ball is then radial); got R[{idx}] = {block}"
                )
            in_ball[idx] = True
        boxed = (np.isfinite(cs.lower) | np.isfinite(cs.upper)) & ~in_ball
        if boxed.any() and not np.allclose(R, np.diag(np.diag(R))):
            raise ValueError(
                f"shooting: a box control set needs a diagonal cost.R (clip = R-metric projection); got R = {R}"
            )
        self.cs, self.boxed = cs, boxed
        self.balls = [(np.array(b.indices), b.radius) for b in cs.balls]

    def __call__(self, b: np.ndarray) -> np.ndarray:
        u = 0.5 * b @ self.R_inv.T
        if self.boxed.any():
            u[:, self.boxed] = np.clip(u[:, self.boxed], self.cs.lower[self.boxed], self.cs.upper[self.boxed])
        for idx, r in self.balls:
            n = np.linalg.norm(u[:, idx], axis=1)
            u[:, idx] *= np.where(n > r, r / np.maximum(n, 1e-300), 1.0)[:, None]
        return u


class StateCostateFlow:
    """The right-hand side of the PMP state-costate system over a batch of (x, p)."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.sys = problem.system
        self.N, self.m = self.sys.state_dim, self.sys.control_dim
        self.control = ControlLaw(problem)
        self.cost = problem.cost

    def rhs(self, X: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x', p', u*, running cost l without G_b) per row."""
        m = self.m
        B = self.sys.input_matrices(X)
        f0u, f0u_jac = self.cost.control_linear_terms(X, m)
        U = self.control(np.einsum("knm,kn->km", B, P) - f0u)
        F, A, _ = self.sys.f_and_jacobians(X, U)
        dl = np.einsum("km,kmn->kn", U, f0u_jac)
        run = np.einsum("ki,ij,kj->k", U, self.problem.cost_R, U) + np.einsum("km,km->k", U, f0u)
        if self.cost.state_cost is not None:
            ga, ga_grad = self.cost.state_terms(X)
            dl, run = dl + ga_grad, run + ga
        return F, -np.einsum("kij,ki->kj", A, P) + dl, U, run

    def rhs_held(self, X: np.ndarray, P: np.ndarray, U: np.ndarray, with_jacobians: bool = False) -> tuple:
        """(x', p', b = dF/du' p - F0u, running cost) per row with the control U given (held);
        with ``with_jacobians`` also dF/dx and dF/du."""
        F, A, B = self.sys.f_and_jacobians(X, U)
        f0u, f0u_jac = self.cost.control_linear_terms(X, self.m)
        dl = np.einsum("km,kmn->kn", U, f0u_jac)
        run = np.einsum("ki,ij,kj->k", U, self.problem.cost_R, U) + np.einsum("km,km->k", U, f0u)
        if self.cost.state_cost is not None:
            ga, ga_grad = self.cost.state_terms(X)
            dl, run = dl + ga_grad, run + ga
        b = np.einsum("knm,kn->km", B, P) - f0u
        out = (F, -np.einsum("kij,ki->kj", A, P) + dl, b, run)
        return out + (A, B) if with_jacobians else out


def waypoint_error(waypoints: list, X: np.ndarray) -> float:
    """max |G^i(x(t_i))| over the (constraint, knot) pairs ``waypoints``, the goal included."""
    return max((float(np.abs(c.evaluate(X[k])[0]).max()) for c, k in waypoints), default=0.0)


class ShooterBase:
    """What every shooter (single, multiple) keeps: the problem, omega, its parameters, the
    state-costate flow, and the waypoints (pointwise constraints with their knots), the goal last.
    ``max_rounds``: contact-set corrections per shot."""

    max_rounds = 4

    def __init__(self, problem: Problem, omega: float, params: Optional[ShootingParameters] = None):
        self.problem, self.omega = problem, float(omega)
        self.params = params if params is not None else ShootingParameters()
        self.flow = StateCostateFlow(problem)
        self.N = problem.system.state_dim
        self.waypoints = list(zip(problem.constraints, problem.constraint_knots))
