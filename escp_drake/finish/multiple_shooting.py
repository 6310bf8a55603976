"""Multiple shooting on the PMP of the embedded problem: every knot interval is one shooting arc.

The same equations as :mod:`escp_drake.finish.shooting` (state-costate flow, maximality, jumps at
knots, contacts under complementarity, transversality), with the state x_k and the costate
p_k = p(t_k+) at every knot as unknowns and the arcs joined by continuity:

    x_{k+1} = Phi_x(x_k, p_k),
    p_{k+1} = Phi_p(x_k, p_k) + (jumps at t_{k+1}: contacts nu_c grad g_c, waypoints dG^i/dx' nu_i),

where Phi is one RK4 step (or ``substeps`` steps) of the state-costate flow over the
interval. All K-1 arcs and their sensitivity matrices are integrated at once, vectorised over
the intervals, so a Gauss-Newton iteration costs a handful of batched right-hand-side
evaluations; the arcs being short, the sensitivities stay O(1) (single shooting over the
spacecraft's 50 s reached 1e5), and the warm start is the whole SCP iterate with the
costates read from the dynamics duals: p(t_k+) ~ -duals.dynamics[k].

With the goal's multiplier as an unknown (p(T+) = dG/dx' nu_goal) the system is square; the
Newton step is a sparse LU solve of the block-banded Jacobian. Where that is singular (the
directions the embedding leaves free, p + a grad c for a first integral c of the flow, when
the goal does not pin them) the step solves the Levenberg-Marquardt normal equations
(J'J + mu I) dz = -J'r instead, mu = 1e-12 of J'J's largest diagonal.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..model.problem import Problem
from .complementarity import fischer_burmeister
from .pmp import (
    Contact,
    ShootingParameters,
    ShootingReport,
    contact_terms,
    ShooterBase,
    waypoint_error,
)


class MultipleShooter(ShooterBase):
    """Multiple shooting from (X, P, nu) with the contact candidates ``contacts``."""

    def __init__(
        self,
        problem: Problem,
        omega: float,
        params: Optional[ShootingParameters] = None,
        contacts: Optional[list[Contact]] = None,
    ):
        super().__init__(problem, omega, params)
        self.K, self.m = problem.num_knots, problem.system.control_dim
        self.held = self.params.control == "held"
        self.law = self.flow.control
        # the multipliers of the waypoints before the goal, then the goal's (transversality)
        self.nu_sizes = [c.evaluate(problem.x0)[0].size for c, _ in self.waypoints]
        self._set_contacts([c for c in (contacts or []) if c.knot > 0])  # x_0 is fixed: no contact there

    # -- layout of the unknowns: x_1..x_{K-1}, p_0..p_{K-1}, waypoint nus, contact nus ---------
    def _set_contacts(self, contacts: list[Contact]) -> None:
        self.contacts = sorted(contacts, key=lambda c: (c.knot, c.penalty))
        N, K = self.N, self.K
        self._p_off = N * (K - 1)
        self._u_off = self._p_off + N * K
        self._nu_off = self._u_off + (self.m * (K - 1) if self.held else 0)
        offs = np.cumsum([self._nu_off] + self.nu_sizes)
        self._nu_slices = [slice(int(offs[i]), int(offs[i + 1])) for i in range(len(self.nu_sizes))]
        self._goal_nu = self._nu_slices[-1]
        self._c_off = int(offs[-1])
        self.n = self._c_off + len(self.contacts)
        self._contact_cols = {(c.knot, c.penalty): self._c_off + i for i, c in enumerate(self.contacts)}

    def pack(
        self,
        X: np.ndarray,
        P: np.ndarray,
        jumps: list[np.ndarray],
        goal_nu: Optional[np.ndarray] = None,
        U: Optional[np.ndarray] = None,
    ) -> np.ndarray:
        if goal_nu is None:  # least squares on p(T+) = dG/dx' nu
            goal_nu = np.linalg.lstsq(self.waypoints[-1][0].evaluate(X[-1])[1].T, P[-1], rcond=None)[0]
        parts = [X[1:].reshape(-1), P.reshape(-1)]
        if self.held:
            if U is None:
                raise ValueError("shooting.control = 'held' needs the iterate's controls U as the warm start")
            parts.append(np.asarray(U, dtype=float).reshape(-1))
        return np.concatenate(
            parts + [np.asarray(j, dtype=float) for j in jumps] + [goal_nu, np.array([c.nu for c in self.contacts])]
        )

    def _unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
        N, K = self.N, self.K
        X = np.vstack([self.problem.x0, z[: self._p_off].reshape(K - 1, N)])
        P = z[self._p_off : self._u_off].reshape(K, N)
        U = z[self._u_off : self._nu_off].reshape(K - 1, self.m) if self.held else None
        return X, P, U

    def _ix(self, k: int) -> slice:  # columns of x_k, k >= 1
        return slice(self.N * (k - 1), self.N * k)

    def _ip(self, k: int) -> slice:
        return slice(self._p_off + self.N * k, self._p_off + self.N * (k + 1))

    # -- the arcs -------------------------------------------------------------------------------
    def _arcs(self, X: np.ndarray, P: np.ndarray, U: Optional[np.ndarray], with_stm: bool):
        """RK4 over every interval at once from (x_k, p_k[, u_k]).

        The arc state is (x, p) for a continuous control, (x, p, u, q) for a held one, with
        u' = 0 and q' = dF/du' p - F0u (so q(t_{k+1}) / h_k is the interval mean b_k of the
        maximality condition). Returns the arc ends, the controls (held, or Simpson means),
        q's ends, the cost, and the sensitivities of the arc ends to (x_k, p_k[, u_k]).
        """
        N, M, m = self.N, self.K - 1, self.m
        h = self.problem.steps / self.params.substeps
        if self.held:
            Z = np.concatenate([X[:-1], P[:-1], U, np.zeros((M, m))], axis=1)
            C = 2 * N + m
        else:
            Z = np.concatenate([X[:-1], P[:-1]], axis=1)
            C = 2 * N
        D = Z.shape[1]
        S = None
        if with_stm:
            S = np.zeros((M, D, C))
            S[:, np.arange(C), np.arange(C)] = 1.0
        Um = np.zeros((M, m))
        cost = np.zeros(M)
        flow, held = self.flow, self.held

        def f(B):
            if held:
                F, Pd, b, run = flow.rhs_held(B[:, :N], B[:, N : 2 * N], B[:, 2 * N : 2 * N + m])
                return np.concatenate([F, Pd, np.zeros_like(b), b], axis=1), B[:, 2 * N : 2 * N + m], run
            F, Pd, Uc, run = flow.rhs(B[:, :N], B[:, N:])
            return np.concatenate([F, Pd], axis=1), Uc, run

        def stage_held(Zs, Ss):
            # The Jacobian of the arc's right-hand side, then dS = J S: the state rows are
            # exact (A, B), the costate enters linearly (-A'), and only the x- and u-derivatives
            # of p' and b need differences: N + m perturbed rows per arc instead of 2N + m.
            x, p, u = Zs[:, :N], Zs[:, N : 2 * N], Zs[:, 2 * N : 2 * N + m]
            F, Pd, b, run, A, B = flow.rhs_held(x, p, u, with_jacobians=True)
            ex = 1e-7 * (1.0 + np.abs(x).max(axis=1))
            eu = 1e-7 * (1.0 + np.abs(u).max(axis=1))
            Xp = np.concatenate(
                [x[:, None, :] + ex[:, None, None] * np.eye(N), np.repeat(x[:, None, :], m, axis=1)], axis=1
            )
            Up = np.concatenate(
                [np.repeat(u[:, None, :], N, axis=1), u[:, None, :] + eu[:, None, None] * np.eye(m)], axis=1
            )
            Pp = np.repeat(p[:, None, :], N + m, axis=1)
            _, Pd2, b2, _ = flow.rhs_held(Xp.reshape(-1, N), Pp.reshape(-1, N), Up.reshape(-1, m))
            step = np.concatenate([np.repeat(ex[:, None], N, axis=1), np.repeat(eu[:, None], m, axis=1)], axis=1)
            dPd = ((Pd2.reshape(M, N + m, N) - Pd[:, None, :]) / step[:, :, None]).transpose(0, 2, 1)  # (M, N, N + m)
            db = ((b2.reshape(M, N + m, m) - b[:, None, :]) / step[:, :, None]).transpose(0, 2, 1)  # (M, m, N + m)
            J = np.zeros((M, D, D))
            J[:, :N, :N], J[:, :N, 2 * N : 2 * N + m] = A, B
            J[:, N : 2 * N, :N], J[:, N : 2 * N, 2 * N : 2 * N + m] = dPd[:, :, :N], dPd[:, :, N:]
            J[:, N : 2 * N, N : 2 * N] = -A.transpose(0, 2, 1)
            J[:, 2 * N + m :, :N], J[:, 2 * N + m :, 2 * N : 2 * N + m] = db[:, :, :N], db[:, :, N:]
            J[:, 2 * N + m :, N : 2 * N] = B.transpose(0, 2, 1)
            return np.concatenate([F, Pd, np.zeros_like(b), b], axis=1), J @ Ss, u, run

        def stage(Zs, Ss):
            if Ss is None:
                Dz, Uc, run = f(Zs)
                return Dz, None, Uc, run
            if held:
                return stage_held(Zs, Ss)
            # directional differences of the right-hand side along the sensitivity columns
            eps = 1e-7 * (1.0 + np.abs(Zs).max(axis=1))[:, None] / np.maximum(np.abs(Ss).max(axis=1), 1e-300)
            Zp = Zs[:, None, :] + (Ss * eps[:, None, :]).transpose(0, 2, 1)
            Dz, Uc, run = f(np.concatenate([Zs, Zp.reshape(-1, D)]))
            D0, Dp = Dz[:M], Dz[M:].reshape(M, C, D)
            dS = ((Dp - D0[:, None, :]) / eps[:, :, None]).transpose(0, 2, 1)
            return D0, dS, Uc[:M], run[:M]

        hh = h[:, None]
        for _ in range(self.params.substeps):
            d1, s1, u1, c1 = stage(Z, S)
            d2, s2, u2, c2 = stage(Z + 0.5 * hh * d1, None if S is None else S + 0.5 * hh[:, :, None] * s1)
            d3, s3, u3, c3 = stage(Z + 0.5 * hh * d2, None if S is None else S + 0.5 * hh[:, :, None] * s2)
            d4, s4, u4, c4 = stage(Z + hh * d3, None if S is None else S + hh[:, :, None] * s3)
            Z = Z + hh / 6.0 * (d1 + 2 * d2 + 2 * d3 + d4)
            if S is not None:
                S = S + hh[:, :, None] / 6.0 * (s1 + 2 * s2 + 2 * s3 + s4)
            Um += (u1 + 2 * u2 + 2 * u3 + u4) / (6.0 * self.params.substeps)
            cost += h / 6.0 * (c1 + 2 * c2 + 2 * c3 + c4)
        Q = Z[:, 2 * N + m :] if held else None
        return Z[:, :N], Z[:, N : 2 * N], Um, Q, float(cost.sum()), S

    def _control_rows(self, U: np.ndarray, Q: np.ndarray, S: Optional[np.ndarray]):
        """Sampled-data maximality u_k - Proj_U(R^{-1} b_k / 2), b_k = q_k / h_k, and its Jacobian
        over (x_k, p_k, u_k)."""
        N, m = self.N, self.m
        h = self.problem.steps[:, None]
        b = Q / h
        proj = self.law(b.copy())  # the control law takes b: it applies R^{-1} / 2 and projects
        r = U - proj
        if S is None:
            return r, None
        # derivative of the law by differences (a clip or a radial scaling: piecewise smooth)
        dP = np.empty((U.shape[0], m, m))
        d = 1e-7 * (1.0 + np.abs(b).max())
        for i in range(m):
            e = np.zeros(m)
            e[i] = d
            dP[:, :, i] = (self.law(b + e) - proj) / d
        db = S[:, 2 * N + m :, :] / h[:, :, None]  # d b_k / d(x_k, p_k, u_k)
        J = -np.einsum("kij,kjc->kic", dP, db)
        J[:, :, 2 * N : 2 * N + m] += np.eye(m)
        return r, J

    def evaluate(self, z: np.ndarray, with_jacobian: bool):
        """Residual r(z), its sparse Jacobian, and the trajectory pieces."""
        N, K = self.N, self.K
        X, P, U = self._unpack(z)
        X1, P1, Um, Q, cost, S = self._arcs(X, P, U, with_jacobian)
        if self.held:
            ru, Ju = self._control_rows(U, Q, S)
        rows_r: list[np.ndarray] = []
        trip: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (row indices, col indices, values)
        row = 0
        gmax = np.full((K, len(self.problem.penalties)), -np.inf)
        wp_at = {k: i for i, (_, k) in enumerate(self.waypoints)}
        Pminus = np.vstack([P[:1], P1])  # p(t_k-)

        def add(r0: int, cols: slice | np.ndarray, block: np.ndarray) -> None:
            block = np.atleast_2d(block)
            cidx = np.arange(cols.start, cols.stop) if isinstance(cols, slice) else np.asarray(cols)
            rr, cc = np.meshgrid(np.arange(r0, r0 + block.shape[0]), cidx, indexing="ij")
            trip.append((rr.ravel(), cc.ravel(), block.ravel()))

        eyeN = np.eye(N)
        block_rows = np.empty(K - 1, dtype=np.int64)  # first row of interval k's 2N continuity rows
        for k in range(K - 1):
            k1 = k + 1
            block_rows[k] = row
            # state continuity (then the costate's, then the held control's maximality)
            rows_r.append(X1[k] - X[k1])
            row += N
            # costate continuity with the jumps at t_{k+1}
            c_jump, terms, gk = (
                contact_terms(self.problem, self._contact_cols, k1, X[k1], z)
                if self.problem.penalties
                else (np.zeros(N), [], [])
            )
            jump = c_jump
            if gk:
                gmax[k1] = gk
            i = wp_at.get(k1)
            wp_J = None
            if i is not None:
                g_wp, wp_J = self.waypoints[i][0].evaluate(X[k1])
                if i < len(self.waypoints) - 1:
                    jump = jump + wp_J.T @ z[self._nu_slices[i]]
            rows_r.append(P1[k] + jump - P[k1])
            if with_jacobian:
                if terms:
                    # d jump / d x_{k+1}: the signed-distance Hessian times nu, by gradient differences
                    x = X[k1]
                    eps = 1e-7 * (1.0 + np.abs(x).max())
                    H = np.empty((N, N))
                    for c in range(N):
                        xp = x.copy()
                        xp[c] += eps
                        H[:, c] = (contact_terms(self.problem, self._contact_cols, k1, xp, z)[0] - c_jump) / eps
                    add(row, self._ix(k1), H)
                    for col, _, grad in terms:
                        add(row, np.array([col]), grad[:, None])
                if wp_J is not None and i < len(self.waypoints) - 1:
                    add(row, self._nu_slices[i], wp_J.T)
            row += N
            if self.held:
                rows_r.append(ru[k])
                row += self.m
            # complementarity rows of the contacts at t_{k+1}
            for col, g, grad in terms:
                phi, d_nu, d_g = fischer_burmeister(z[col], g)
                rows_r.append(np.atleast_1d(phi))
                if with_jacobian:
                    add(row, self._ix(k1), d_g * grad[None])
                    add(row, np.array([col]), np.array([[d_nu]]))
                row += 1
            # waypoint and goal rows
            if wp_J is not None:
                rows_r.append(g_wp)
                if with_jacobian:
                    add(row, self._ix(k1), wp_J)
                row += g_wp.size
        n_eq = row
        # transversality: p(T+) = dG/dx' nu_goal (the Hessian of G is dropped: zero for linear G)
        _, J = self.waypoints[-1][0].evaluate(X[-1])
        rows_r.append(P[-1] - J.T @ z[self._goal_nu])
        if with_jacobian:
            add(row, self._ip(K - 1), eyeN)
            add(row, self._goal_nu, -J.T)
        row += N
        r = np.concatenate(rows_r)
        jac = None
        if with_jacobian:
            # the continuity blocks, all intervals at once: [STM | -I] over (x_k, p_k, x_{k+1}, p_{k+1})
            m = self.m
            k = np.arange(K - 1)
            aN = np.arange(N)
            nr = 2 * N + (m if self.held else 0)  # rows per interval block; as many columns (x_k, p_k, u_k)
            rows2 = block_rows[:, None] + np.arange(nr)[None, :]
            cols = [
                N * (k - 1)[:, None] + aN[None, :],
                self._p_off + N * k[:, None] + aN[None, :],
            ]  # x_k invalid for k = 0
            if self.held:
                cols.append(self._u_off + m * k[:, None] + np.arange(m)[None, :])
            cols = np.concatenate(cols, axis=1)
            blocks = np.concatenate([S[:, : 2 * N, :], Ju], axis=1) if self.held else S
            RR = np.broadcast_to(rows2[:, :, None], blocks.shape)
            CC = np.broadcast_to(cols[:, None, :], blocks.shape)
            keep = np.broadcast_to(
                (k[:, None, None] > 0) | (np.arange(nr)[None, None, :] >= N), RR.shape
            )  # x_0 is fixed
            trip.append((RR[keep], CC[keep], blocks[keep]))
            nxt = np.concatenate(
                [N * k[:, None] + aN[None, :], self._p_off + N * (k + 1)[:, None] + aN[None, :]], axis=1
            )
            trip.append((rows2[:, : 2 * N].ravel(), nxt.ravel(), -np.ones((K - 1) * 2 * N)))
            ri = np.concatenate([t[0] for t in trip])
            ci = np.concatenate([t[1] for t in trip])
            vi = np.concatenate([t[2] for t in trip])
            jac = sp.csc_matrix((vi, (ri, ci)), shape=(row, self.n))
        return r, jac, dict(X=X, P=P, Pminus=Pminus, U=U if self.held else Um, cost=cost, gmax=gmax, n_eq=n_eq)

    def _norm(self, r: np.ndarray, info: dict) -> float:
        ne = info["n_eq"]
        pT = float(np.abs(info["P"][-1]).max())
        return float(max(np.abs(r[:ne]).max(initial=0.0), np.abs(r[ne:]).max(initial=0.0) / (1.0 + pT)))

    def _step(self, jac, r: np.ndarray) -> Optional[np.ndarray]:
        """Newton step of the square system by sparse LU; Levenberg-Marquardt where it is singular."""
        if jac.shape[0] == jac.shape[1]:
            try:
                with np.errstate(all="ignore"):
                    step = -spla.splu(jac).solve(r)
                if np.isfinite(step).all() and np.abs(jac @ step + r).max() <= 1e-6 * max(1.0, np.abs(r).max()):
                    return step
            except RuntimeError:
                pass
        JtJ = (jac.T @ jac).tocsc()
        mu = 1e-12 * float(JtJ.diagonal().max())
        try:
            step = -spla.splu(JtJ + mu * sp.identity(self.n, format="csc")).solve(jac.T @ r)
        except RuntimeError:
            return None
        return step if np.isfinite(step).all() else None

    def _newton(self, z: np.ndarray):
        params = self.params
        r, jac, info = self.evaluate(z, True)
        norm0 = norm = self._norm(r, info)
        if not np.isfinite(norm):
            return z, r, info, 0, "the warm start integrates to non-finite values"
        it = 0
        while norm > params.tolerance and it < params.max_newton:
            it += 1
            step = self._step(jac, r)
            if step is None:
                return z, r, info, it, f"Gauss-Newton system is singular at iteration {it}"
            r2 = float(r @ r)
            lam, accepted = 1.0, None
            while lam >= 1.0 / 8:
                cand = self.evaluate(z + lam * step, lam == 1.0)
                if np.isfinite(cand[0]).all() and float(cand[0] @ cand[0]) < r2:
                    accepted = cand
                    break
                lam *= 0.5
            if accepted is None:
                return z, r, info, it, f"no decrease along the Gauss-Newton step at iteration {it}"
            z = z + lam * step
            r, jac, info = accepted if accepted[1] is not None else self.evaluate(z, True)
            norm_prev, norm = norm, self._norm(r, info)
            if not np.isfinite(norm) or norm > params.divergence_factor * max(norm0, params.tolerance):
                return z, r, info, it, f"diverged: residual {norm:.2e} from {norm0:.2e}"
            if norm > params.tolerance and norm > params.contraction * norm_prev:
                return z, r, info, it, f"not contracting: residual {norm:.2e} after {norm_prev:.2e} at iteration {it}"
        if norm > params.tolerance:
            return z, r, info, it, f"residual {norm:.2e} > {params.tolerance:.1e} after {it} Gauss-Newton iterations"
        return z, r, info, it, None

    def solve(self, z: np.ndarray) -> ShootingReport:
        """Gauss-Newton with contact-set updates, then the acceptance tests (as :class:`Shooter`)."""
        start = time.perf_counter()
        params = self.params
        z = np.asarray(z, dtype=float).copy()
        p0_start = z[self._p_off : self._p_off + self.N].copy()
        w = self.problem.knot_weights
        iterations, fail = 0, None
        for _ in range(self.max_rounds):
            z, r, info, it, fail = self._newton(z)
            iterations += it
            if fail is not None:
                break
            known = {(c.knot, c.penalty) for c in self.contacts}
            entered = [
                Contact(int(k), int(j), 0.0)
                for k, j in zip(*np.nonzero(info["gmax"] > 1e-9))
                if (int(k), int(j)) not in known and k > 0
            ]
            if not entered:
                break
            X, P, U = self._unpack(z)
            jumps = [z[s] for s in self._nu_slices[:-1]]
            goal_nu = z[self._goal_nu]
            kept = [Contact(c.knot, c.penalty, float(z[self._c_off + i])) for i, c in enumerate(self.contacts)]
            self._set_contacts(kept + entered)
            z = self.pack(X, P, jumps, goal_nu, U)
        else:
            fail = f"new penetrating knots after {self.max_rounds} rounds"
        nus = z[self._c_off :]
        caps = np.array([self.omega * w[c.knot] for c in self.contacts])
        if fail is None and (nus > caps * (1 + 1e-9)).any():
            k = self.contacts[int(np.argmax(nus - caps))].knot
            fail = f"contact multiplier at knot {k} above omega w_k: the penalised problem penetrates there"
        X, P = info["X"], info["P"]
        goal_err = waypoint_error(self.waypoints, X)
        margins = np.array([float(getattr(pen, "margin", 0.0)) for pen in self.problem.penalties])
        worst = float((info["gmax"][1:] - margins[None]).max(initial=-np.inf)) if margins.size else -np.inf
        if margins.size:
            worst = max(
                worst, max(float(pen.evaluate(X[:1])[0].max()) - m for pen, m in zip(self.problem.penalties, margins))
            )
        norm = self._norm(r, info)
        if fail is None and goal_err > params.goal_tolerance:
            fail = f"goal error {goal_err:.2e} > {params.goal_tolerance:.1e}"
        if fail is None and worst > 0:
            fail = f"in collision or outside a penalised limit at a knot (by {worst:.3e})"
        touching = int((nus > 0).sum())
        message = (
            fail
            or f"converged in {iterations} Gauss-Newton iterations (multiple shooting), residual {norm:.1e}, "
            f"{touching} contacts"
        )
        costates = np.stack([info["Pminus"], P], axis=1)
        return ShootingReport(
            success=fail is None,
            message=message,
            newton_iterations=iterations,
            residual=norm,
            costate0=P[0].copy(),
            costate0_from_duals=p0_start,
            jumps=[z[s].copy() for s in self._nu_slices[:-1]],
            contacts=[Contact(c.knot, c.penalty, float(nu)) for c, nu in zip(self.contacts, nus)],
            continuous_cost=info["cost"],
            goal_error=goal_err,
            worst_violation=worst,
            states=X,
            controls=info["U"],
            costates=costates,
            wall_time=time.perf_counter() - start,
        )
