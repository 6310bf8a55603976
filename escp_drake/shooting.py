"""Convergence acceleration by an indirect shooting method warm-started from the LEOCP duals (Section IV).

**The PMP of the embedded problem** (normal case, p^0 = -1). With the running cost
l(x, u) = u'Ru + u . F0u(x) + G_a(x), the penalty as the LEOCP has it (a point cost at each
knot, omega sum_k w_k sum_j max(0, g_j(x(t_k)))) and the control-affine dynamics
F(x, u) = F_0(x) + sum_j u_j F_j(x), the Hamiltonian is H = p . F(x, u) - l(x, u) and

    x' =  F(x, u)
    p' = -dH/dx = -(dF/dx)' p + dl/dx                                    (adjoint equation)
    u  =  argmax_{u in U} H = argmin_{u in U} u'Ru - u . b,   b_j = p . F_j(x) - F0u_j(x)
                                                                        (maximality)

so u = Proj_U(R^{-1} b / 2) in the R-metric: a clip for a box with diagonal R, a radial
projection per ball when R is a multiple of the identity on the ball's inputs (with held
controls, b is the interval mean of b(t): the sampled-data maximality condition).

**Jumps at the knots.** p(t_i+) = p(t_i-) + dG^i/dx' nu_i at a waypoint time t_i. The hinge's
derivative jumps between 0 and omega w_k at its kink, where converged SCP iterates ride the
obstacles' margins, so the hinge is never differentiated there: the knots near a penalised
row (within ``contact_band``, or with a positive hinge multiplier in the duals) are *contact
candidates* with p(t_k+) = p(t_k-) + nu_c grad g_c(x(t_k)), g_c the penalty's largest row,
and the complementarity nu_c >= 0 >= g_c, nu_c g_c = 0 as a Fischer-Burmeister equation;
every other knot is free (no penalty jump), and a free knot that ends up with g > 0 becomes
a candidate in a further round. An accepted solution has 0 <= nu_c <= omega w_k at every
contact, which makes it an extremal of the penalised problem itself. At T the
transversality condition asks p(T+) to lie in the row space of dG^l/dx(x(T)).

**Two shooters.** :class:`Shooter` (``method="single"``): unknowns p(0-), the waypoints' and
the contacts' multipliers; one RK4 integration over [0, T] with a continuous control; damped
Gauss-Newton with least-squares steps on (G^i, contact rows, (I - J^+ J) p(T+)), the
Jacobian from the variational equations integrated alongside (directional differences of
the right-hand side along the sensitivity columns, one batched evaluation per stage), not
from re-integrations. The default, :class:`escp_drake.multiple_shooting.MultipleShooter`,
makes every knot interval an arc (see there). In both, the Hessians of G^i are dropped from
the Jacobian (zero for linear rows) and the contacts' signed-distance Hessians taken by
differences of the gradients; the residual itself is exact.

**From the duals** (``costate_from_duals``): Drake's dual of the row x_0 = x0 is dJ*/dx0 and
the PMP costate is p = -grad V, so p(0-) = -duals.initial; the dynamics dual of interval k
is -p(t_{k+1/2}) in the limit (checked against the analytic costates in the tests), which
gives each waypoint's nu_i by least squares on p's jump across t_i and, for the multiple
shooter, every knot's costate; a contact's nu_c is the hinge rows' multiplier
``duals.penalties``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .checks import integer_at_least
from .problem import Problem
from .result import Duals


@dataclass
class ShootingParameters:
    """Settings of the shooting finisher.

    Args:
        method: "multiple" (default: every knot interval one arc, the knot states and costates
            unknowns; escp_drake/multiple_shooting.py) or "single" (the costate at t = 0 and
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


def fischer_burmeister(nu: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """phi(nu, -g) = nu - g - sqrt(nu^2 + g^2) and its partial derivatives in nu and g.

    phi = 0 exactly when nu >= 0, g <= 0 and nu g = 0 (a contact's complementarity). At the
    kink nu = g = 0 the derivatives are those of the direction (1, -1), a generalised gradient.
    """
    nu, g = np.asarray(nu, dtype=float), np.asarray(g, dtype=float)
    r = np.hypot(nu, g)
    safe = np.where(r > 0, r, 1.0)
    d_nu = np.where(r > 0, 1.0 - nu / safe, 1.0 - 1.0 / np.sqrt(2.0))
    d_g = np.where(r > 0, -1.0 - g / safe, -1.0 + 1.0 / np.sqrt(2.0))
    return nu - g - r, d_nu, d_g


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


def _common_setup(shooter, problem: Problem, omega: float, params: Optional[ShootingParameters]) -> None:
    """What every shooter keeps: the problem, omega, its parameters, the flow, the waypoints."""
    shooter.problem, shooter.omega = problem, float(omega)
    shooter.params = params if params is not None else ShootingParameters()
    shooter.flow = StateCostateFlow(problem)
    shooter.N = problem.system.state_dim
    shooter.waypoints = list(zip(problem.constraints, problem.constraint_knots))


@dataclass
class _Trajectory:
    X: np.ndarray  # (K, N)
    P: np.ndarray  # (K, 2, N): before / after the jumps at each knot
    U_mean: np.ndarray  # (K-1, m)
    cost: float
    gmax: np.ndarray  # (K, number of penalties): the largest row of each penalty at each knot
    residual: np.ndarray
    num_equality_rows: int  # residual rows that are goal, waypoint or contact values
    jacobian: Optional[np.ndarray]


class Shooter:
    """Single shooting on the PMP of ``problem`` with penalty weight ``omega``, from an active set.

    The hinge is never differentiated through its kink: knots in ``contacts`` impose
    g_c(x(t_k)) = 0 with their multiplier as an unknown, every other knot is free (no penalty
    jump). After Gauss-Newton converges, a free knot that crossed into g > 0 becomes a contact
    and a contact whose multiplier went negative becomes free, and Gauss-Newton resumes
    (at most ``max_rounds`` times); a multiplier above omega w_k means the penalised problem
    wants to penetrate, and the attempt fails.
    """

    max_rounds = 4

    def __init__(
        self,
        problem: Problem,
        omega: float,
        params: Optional[ShootingParameters] = None,
        contacts: Optional[list[Contact]] = None,
    ):
        _common_setup(self, problem, omega, params)
        self._waypoint_at = {k: i for i, (_, k) in enumerate(self.waypoints)}
        self.nu_sizes = [c.evaluate(problem.x0)[0].size for c, _ in self.waypoints[:-1]]
        offs = np.cumsum([self.N] + self.nu_sizes)
        self._nu_slices = [slice(offs[i], offs[i + 1]) for i in range(len(self.nu_sizes))]
        self._set_contacts(list(contacts or []))

    def _set_contacts(self, contacts: list[Contact]) -> None:
        self.contacts = sorted(contacts, key=lambda c: (c.knot, c.penalty))
        base = self.N + sum(self.nu_sizes)
        self.n = base + len(self.contacts)
        self._contact_cols = {(c.knot, c.penalty): base + i for i, c in enumerate(self.contacts)}

    def unknowns(self, p0: np.ndarray, jumps: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(
            [np.asarray(p0, dtype=float)]
            + [np.asarray(j, dtype=float) for j in jumps]
            + [np.array([c.nu for c in self.contacts])]
        )

    def _knot_jumps(
        self, k: int, x: np.ndarray, p: np.ndarray, z: np.ndarray, S: Optional[np.ndarray], res: list, jac: list
    ) -> tuple[np.ndarray, list]:
        """p(t_k+) from p(t_k-): contact and waypoint jumps; appends residual (and Jacobian) rows."""
        N = self.N
        gmax: list = []
        if self.problem.penalties:
            jump, terms, gmax = contact_terms(self.problem, self._contact_cols, k, x, z)
            p = p + jump
            if terms:
                cols = [col for col, _, _ in terms]
                # complementarity nu >= 0, -g >= 0, nu g = 0 as the Fischer-Burmeister equation
                # nu - g - sqrt(nu^2 + g^2) = 0: Newton then finds which candidates touch
                phi, d_nu, d_g = fischer_burmeister(z[cols], np.array([g for _, g, _ in terms]))
                res.append(phi)
                if S is not None:
                    Sx = S[:N].copy()
                    # d jump / dx along the sensitivity columns by differences of the gradients:
                    # the signed-distance Hessian (a contact's curvature times nu) is not negligible
                    eps = 1e-7 * (1.0 + np.abs(x).max()) / np.maximum(np.abs(Sx).max(axis=0), 1e-300)
                    for c in range(Sx.shape[1]):
                        S[N:, c] += (
                            contact_terms(self.problem, self._contact_cols, k, x + eps[c] * Sx[:, c], z)[0] - jump
                        ) / eps[c]
                    for (col, _, grad), dn, dg in zip(terms, d_nu, d_g):
                        row = dg * (grad[None] @ Sx)
                        row[0, col] += dn
                        jac.append(row)
                        S[N:, col] += grad
        i = self._waypoint_at.get(k)
        if i is not None:
            c, _ = self.waypoints[i]
            g, J = c.evaluate(x)
            res.append(g)
            if S is not None:
                jac.append(J @ S[:N])
            if i < len(self.waypoints) - 1:
                p = p + J.T @ z[self._nu_slices[i]]
                if S is not None:
                    S[N:, self._nu_slices[i]] += J.T
        return p, gmax

    def integrate(self, z: np.ndarray, with_jacobian: bool) -> _Trajectory:
        """Integrate the state-costate system from z; the residual S(z) and (optionally) dS/dz."""
        prob, N, n = self.problem, self.N, self.n
        K, steps, sub = prob.num_knots, prob.steps, self.params.substeps
        x, p = prob.x0.copy(), z[:N].copy()
        S = None
        if with_jacobian:  # sensitivity d(x, p)/dz
            S = np.zeros((2 * N, n))
            S[N:, :N] = np.eye(N)
        Xk, Pk = np.empty((K, N)), np.empty((K, 2, N))
        Um = np.zeros((K - 1, prob.system.control_dim))
        gmax = np.full((K, len(prob.penalties)), -np.inf)
        cost = 0.0
        res: list = []
        jac: list = []
        flow = self.flow

        def stage(zs: np.ndarray, Ss: Optional[np.ndarray]):
            if Ss is None:
                F, Pd, U, run = flow.rhs(zs[None, :N], zs[None, N:])
                return np.concatenate([F[0], Pd[0]]), None, U[0], run[0]
            eps = 1e-7 * (1.0 + np.abs(zs).max()) / np.maximum(np.abs(Ss).max(axis=0), 1e-300)
            Z = np.vstack([zs, zs[None] + (Ss * eps).T])
            F, Pd, U, run = flow.rhs(Z[:, :N], Z[:, N:])
            D = np.concatenate([F, Pd], axis=1)
            return D[0], ((D[1:] - D[0]) / eps[:, None]).T, U[0], run[0]

        for k in range(K):
            Xk[k], Pk[k, 0] = x, p
            p, gk = self._knot_jumps(k, x, p, z, S, res, jac)
            if gk:
                gmax[k] = gk
            Pk[k, 1] = p
            if k == K - 1:
                break
            h = steps[k] / sub
            for _ in range(sub):
                zc = np.concatenate([x, p])
                d1, s1, u1, c1 = stage(zc, S)
                d2, s2, u2, c2 = stage(zc + 0.5 * h * d1, None if S is None else S + 0.5 * h * s1)
                d3, s3, u3, c3 = stage(zc + 0.5 * h * d2, None if S is None else S + 0.5 * h * s2)
                d4, s4, u4, c4 = stage(zc + h * d3, None if S is None else S + h * s3)
                zc = zc + h / 6.0 * (d1 + 2 * d2 + 2 * d3 + d4)
                if S is not None:
                    S = S + h / 6.0 * (s1 + 2 * s2 + 2 * s3 + s4)
                x, p = zc[:N], zc[N:]
                Um[k] += (u1 + 2 * u2 + 2 * u3 + u4) / (6.0 * sub)  # Simpson mean of u over the step
                cost += h / 6.0 * (c1 + 2 * c2 + 2 * c3 + c4)
        # transversality: p(T+) in the row space of J
        _, J = self.waypoints[-1][0].evaluate(x)
        proj = np.eye(N) - np.linalg.pinv(J) @ J
        neq = int(sum(r.size for r in res))
        res.append(proj @ p)
        if S is not None:
            jac.append(proj @ S[N:])
        return _Trajectory(Xk, Pk, Um, cost, gmax, np.concatenate(res), neq, np.vstack(jac) if S is not None else None)

    @staticmethod
    def _scaled_norm(traj: _Trajectory) -> float:
        r, ne = traj.residual, traj.num_equality_rows
        pT = float(np.abs(traj.P[-1, 1]).max())
        return float(max(np.abs(r[:ne]).max(initial=0.0), np.abs(r[ne:]).max(initial=0.0) / (1.0 + pT)))

    def _newton(self, z: np.ndarray) -> tuple[np.ndarray, _Trajectory, int, Optional[str]]:
        """Damped Gauss-Newton on S(z) = 0 for the current active set."""
        params = self.params
        traj = self.integrate(z, with_jacobian=True)
        norm0 = norm = self._scaled_norm(traj)
        if not np.isfinite(norm):
            return z, traj, 0, "the warm start integrates to non-finite values"
        it = 0
        while norm > params.tolerance and it < params.max_newton:
            it += 1
            step = -np.linalg.lstsq(traj.jacobian, traj.residual, rcond=None)[0]
            if not np.isfinite(step).all():
                return z, traj, it, f"Gauss-Newton step is not finite at iteration {it}"
            # halve until the residual's 2-norm decreases; the full step is integrated with its
            # Jacobian since it is usually taken, and then reused
            r2 = float(traj.residual @ traj.residual)
            lam, trial = 1.0, None
            while lam >= 1.0 / 8:
                cand = self.integrate(z + lam * step, with_jacobian=lam == 1.0)
                if np.isfinite(cand.residual).all() and float(cand.residual @ cand.residual) < r2:
                    trial = cand
                    break
                lam *= 0.5
            if trial is None:
                return z, traj, it, f"no decrease along the Gauss-Newton step at iteration {it}"
            z = z + lam * step
            traj = trial if trial.jacobian is not None else self.integrate(z, with_jacobian=True)
            norm_prev, norm = norm, self._scaled_norm(traj)
            if not np.isfinite(norm) or norm > params.divergence_factor * max(norm0, params.tolerance):
                return z, traj, it, f"diverged: residual {norm:.2e} from {norm0:.2e}"
            if norm > params.tolerance and norm > params.contraction * norm_prev:
                return z, traj, it, f"not contracting: residual {norm:.2e} after {norm_prev:.2e} at iteration {it}"
        if norm > params.tolerance:
            return z, traj, it, f"residual {norm:.2e} > {params.tolerance:.1e} after {it} Gauss-Newton iterations"
        return z, traj, it, None

    def solve(self, z: np.ndarray) -> ShootingReport:
        """Gauss-Newton from z with active-set updates; accepted only when the acceptance tests pass."""
        start = time.perf_counter()
        params = self.params
        z = np.asarray(z, dtype=float).copy()
        z_start = z.copy()
        w = self.problem.knot_weights
        iterations, fail = 0, None
        for _ in range(self.max_rounds):
            z, traj, it, fail = self._newton(z)
            iterations += it
            if fail is not None:
                break
            entered = [
                Contact(int(k), int(j), 0.0)
                for k, j in zip(*np.nonzero(traj.gmax > 1e-9))
                if (int(k), int(j)) not in self._contact_cols
            ]
            if not entered:
                break
            nus = [Contact(c.knot, c.penalty, float(z[self._contact_cols[(c.knot, c.penalty)]])) for c in self.contacts]
            head = z[: self.N + sum(self.nu_sizes)]
            self._set_contacts(nus + entered)
            z = np.concatenate([head, np.array([c.nu for c in self.contacts])])
        else:
            fail = f"new penetrating knots after {self.max_rounds} rounds"
        if fail is None:
            over = [
                c.knot
                for c in self.contacts
                if z[self._contact_cols[(c.knot, c.penalty)]] > self.omega * w[c.knot] * (1 + 1e-9)
            ]
            if over:
                fail = f"contact multiplier at knot {over[0]} above omega w_k: the penalised problem penetrates there"
        goal_err = waypoint_error(self.waypoints, traj.X)
        worst = self._worst_violation(traj)
        norm = self._scaled_norm(traj)
        if fail is None and goal_err > params.goal_tolerance:
            fail = f"goal error {goal_err:.2e} > {params.goal_tolerance:.1e}"
        if fail is None and worst > 0:
            fail = f"in collision or outside a penalised limit at a knot (by {worst:.3e})"
        touching = sum(1 for c in self.contacts if z[self._contact_cols[(c.knot, c.penalty)]] > 0)
        message = fail or f"converged in {iterations} Gauss-Newton iterations, residual {norm:.1e}, {touching} contacts"
        return self._report(fail is None, message, iterations, norm, z, z_start, traj, goal_err, worst, start)

    def _worst_violation(self, traj: _Trajectory) -> float:
        margins = np.array([float(getattr(pen, "margin", 0.0)) for pen in self.problem.penalties])
        return float((traj.gmax - margins[None]).max(initial=-np.inf)) if margins.size else -np.inf

    def _report(self, ok, message, it, norm, z, z_start, traj, goal_err, worst, start) -> ShootingReport:
        contacts = [
            Contact(c.knot, c.penalty, float(z[self._contact_cols[(c.knot, c.penalty)]])) for c in self.contacts
        ]
        return ShootingReport(
            success=ok,
            message=message,
            newton_iterations=it,
            residual=float(norm),
            costate0=z[: self.N].copy(),
            costate0_from_duals=z_start[: self.N].copy(),
            jumps=[z[s].copy() for s in self._nu_slices],
            contacts=contacts,
            continuous_cost=float(traj.cost),
            goal_error=goal_err,
            worst_violation=worst,
            states=traj.X,
            controls=traj.U_mean,
            costates=traj.P,
            wall_time=time.perf_counter() - start,
        )


def shoot(
    problem: Problem,
    duals: Duals,
    X: np.ndarray,
    omega: float,
    params: Optional[ShootingParameters] = None,
    U: Optional[np.ndarray] = None,
) -> ShootingReport:
    """One shooting attempt warm-started from the duals of the LEOCP solved at iterate (X, U)."""
    params = params if params is not None else ShootingParameters()
    p0, jumps, contacts = costate_from_duals(problem, duals, X, omega, params.contact_band)
    if params.method == "single":
        shooter = Shooter(problem, omega, params, contacts)
        return shooter.solve(shooter.unknowns(p0, jumps))
    from .multiple_shooting import MultipleShooter

    # p(t_k+) ~ -duals.dynamics[k], the costate at the interval's midpoint; p(0+) from the initial row
    P = -np.vstack([np.asarray(duals.dynamics), np.asarray(duals.dynamics)[-1:]])
    P[0] = p0
    shooter = MultipleShooter(problem, omega, params, contacts)
    return shooter.solve(shooter.pack(X, P, jumps, U=U))
