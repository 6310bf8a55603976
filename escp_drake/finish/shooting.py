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
from re-integrations. The default, :class:`escp_drake.finish.multiple_shooting.MultipleShooter`,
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
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .base import Finish, Iterate
from .complementarity import fischer_burmeister
from .multiple_shooting import MultipleShooter
from .pmp import (  # noqa: F401 (ShootingParameters, ShootingReport and the PMP pieces are imported from here too)
    Contact,
    ControlLaw,
    ShootingParameters,
    ShootingReport,
    StateCostateFlow,
    contact_terms,
    costate_from_duals,
    ShooterBase,
    waypoint_error,
)
from ..model.problem import Problem
from ..transcription.duals import Duals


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


class Shooter(ShooterBase):
    """Single shooting on the PMP of ``problem`` with penalty weight ``omega``, from an active set.

    The hinge is never differentiated through its kink: knots in ``contacts`` impose
    g_c(x(t_k)) = 0 with their multiplier as an unknown, every other knot is free (no penalty
    jump). After Gauss-Newton converges, a free knot that crossed into g > 0 becomes a contact
    and a contact whose multiplier went negative becomes free, and Gauss-Newton resumes
    (at most ``max_rounds`` times); a multiplier above omega w_k means the penalised problem
    wants to penetrate, and the attempt fails.
    """

    def __init__(
        self,
        problem: Problem,
        omega: float,
        params: Optional[ShootingParameters] = None,
        contacts: Optional[list[Contact]] = None,
    ):
        super().__init__(problem, omega, params)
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
    # p(t_k+) ~ -duals.dynamics[k], the costate at the interval's midpoint; p(0+) from the initial row
    P = -np.vstack([np.asarray(duals.dynamics), np.asarray(duals.dynamics)[-1:]])
    P[0] = p0
    shooter = MultipleShooter(problem, omega, params, contacts)
    return shooter.solve(shooter.pack(X, P, jumps, U=U))


class ShootingFinish(Finish):
    """The shooting finish in one solve: after an accepted iteration whose relative step is at most
    ``trigger_step`` and whose iterate keeps every penalised row (so that its duals have settled),
    up to ``max_attempts`` attempts."""

    name = "shooting"

    def __init__(self, params: ShootingParameters):
        self.params = params
        self.attempts = 0

    def ready(self, iterate: Iterate) -> bool:
        sp = self.params
        return (
            iterate.step <= sp.trigger_step
            and not iterate.rows_violated
            and iterate.hard_dynamics
            and self.attempts < sp.max_attempts
        )

    def attempt(self, iterate: Iterate) -> ShootingReport:
        self.attempts += 1
        return shoot(iterate.problem, iterate.duals(), iterate.states, iterate.omega, self.params, iterate.controls)
