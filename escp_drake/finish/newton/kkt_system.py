"""The KKT system of the discrete problem that the Newton finish solves: the residual F and its
Jacobian J_F (escp_drake/finish/newton/__init__.py for the equations), written for one active set."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import scipy.sparse as sp

from ...model.penalty import LinearPenalty, as_penalty, rows_by_label
from ...model.problem import Problem
from ...transcription import discretization
from ...transcription.discrete_problem import DiscreteProblem
from ...transcription.duals import Duals
from ..complementarity import fischer_burmeister
from .active_set import ActiveSet, Between, is_between
from .parameters import NewtonParameters


# Added to d phi / d nu of every contact's Fischer-Burmeister row in the Newton matrix (F itself is
# unchanged, so the answers are too). Where the body touches two geometries with the same normal at
# one knot (the ISS module's adjoining wall boxes), their rows' gradients coincide and only the sum of
# the two multipliers is determined: without it the LU splits them arbitrarily or finds the matrix
# singular, and the attempts fail.
_DUAL_REGULARIZATION = 1e-9
_ROWS_WITHIN = 0.05  # how far below its kink a penalty row is still evaluated (KktSystem._labelled_rows)


def _scatter(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray):
    """Flatten dense blocks vals (B, r, c) at rows (B, r) x cols (B, c); entries with index -1 are dropped."""
    R = np.broadcast_to(rows[:, :, None], vals.shape).reshape(-1)
    C = np.broadcast_to(cols[:, None, :], vals.shape).reshape(-1)
    V = vals.reshape(-1)
    keep = (R >= 0) & (C >= 0) & (V != 0.0)  # structural zeros out: the LU's fill depends on them
    return R[keep], C[keep], V[keep]


@dataclass
class _Triplets:
    """A sparse matrix as COO triplets (duplicates add up), kept so until J_F is assembled: scipy's
    matrix constructors and bmat were about a quarter of an attempt's time on the spacecraft."""

    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    shape: tuple

    @classmethod
    def of(cls, triplets: list, shape: tuple) -> "_Triplets":
        if not triplets:
            return cls(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), shape)
        return cls(
            np.concatenate([t[0] for t in triplets]),
            np.concatenate([t[1] for t in triplets]),
            np.concatenate([t[2] for t in triplets]),
            shape,
        )

    def rmatvec(self, v: np.ndarray) -> np.ndarray:
        """M' v."""
        return np.bincount(self.cols, weights=self.vals * v[self.rows], minlength=self.shape[1])


class KktSystem:
    """The KKT conditions F(z, y, lambda) = 0 of ``problem`` with the hinge weight ``omega``, their
    Jacobian J_F, and the active sets they are written for (the package's docstring)."""

    def __init__(self, problem: Problem, omega: float, params: NewtonParameters):
        self.p, self.omega, self.params = problem, float(omega), params
        sys = problem.system
        self.K, self.N, self.m = problem.num_knots, sys.state_dim, sys.control_dim
        K, N, m = self.K, self.N, self.m
        self.h, self.w, self.R = problem.steps, problem.knot_weights, problem.cost_R
        self.nx, self.nu = (K - 1) * N, (K - 1) * m
        self.n = self.nx + self.nu
        # variable index of x_k (k = 0 is fixed: -1) and of u_k
        self.xi = np.vstack([np.full((1, N), -1), np.arange(self.nx).reshape(K - 1, N)])
        self.ui = self.nx + np.arange(self.nu).reshape(K - 1, m)
        self.n_con = sum(c.num_rows(problem.x0) for c in problem.constraints)
        self.discrete = DiscreteProblem(problem)  # the residuals, rows and cost it is written from
        self.intervals = self.discrete.intervals
        self._start_rows: dict = {}

    def unsupported(self) -> str:
        c = self.p.cost
        if c.control_linear is not None or c.state_cost is not None:
            return "the cost has terms other than ||u||_R^2 (not supported by the Newton finish)"
        if any(k == 0 for k in self.p.constraint_knots):
            return "a pointwise constraint at t = 0"
        return ""

    # -- evaluations ------------------------------------------------------------------------
    def _labelled_rows(self, X: np.ndarray):
        """Values (K', P) of every penalty row at the states X (K', N), their gradients (left at
        zero: the active-set checks read only values), and each row's label per state: (penalty
        index, the penalty's own label of the row, e.g. the geometry pair of a signed distance;
        None for an unused row).

        A signed-distance penalty orders its rows by distance, so row j is not the same pair
        from one state to the next: two pairs at the margin at one knot swap rows, and the row's
        gradient jumps. Newton's residual must be a smooth function of the state, so it follows
        the contact candidates by their labels, not by their row numbers.
        """
        K = X.shape[0]
        Gs, Js, Ls = [np.zeros((K, 0))], [np.zeros((K, 0, self.N))], []
        # the rows that matter here are the candidates (g > -contact_band), the violated rows, and
        # the LEOCP's contacts (g ~ 0 at the iterate): the deeper ones may read as unused
        within = np.full(K, max(_ROWS_WITHIN, 2.0 * self.params.contact_band))
        for i, pen in enumerate(map(as_penalty, self.p.penalties)):
            g, J, lab = pen.evaluate_labelled(X, within, with_gradient=False)
            Ls.append([[None if a is None else (i, a) for a in row] for row in lab])
            Gs.append(g)
            Js.append(J)
        G, J = np.concatenate(Gs, axis=1), np.concatenate(Js, axis=1)
        return G, J, [sum((L[k] for L in Ls), []) for k in range(K)]

    def _interval_labels(self, X: np.ndarray) -> tuple[np.ndarray, list]:
        """Values (K-1, Q) of the rows between the knots and their candidate labels (i, Between(a, label))."""
        if not self.intervals:
            return np.zeros((self.K - 1, 0)), [[] for _ in range(self.K - 1)]
        within = np.full(X.shape[0], max(_ROWS_WITHIN, 2.0 * self.params.contact_band))
        G, lab = self.intervals.labelled(X, within)
        return G, [[None if a is None else (a[0], Between(a[1], a[2])) for a in row] for row in lab]

    def _candidate_states(self, X: np.ndarray, candidates: list) -> np.ndarray:
        """The state each candidate's row reads: x_k, or x_{k,s} for a row between the knots."""
        out = np.empty((len(candidates), self.N))
        for r, (k, label) in enumerate(candidates):
            if is_between(label):
                s = self.intervals.fraction(label[0], label[1].sample)
                out[r] = (1.0 - s) * X[k] + s * X[k + 1]
            else:
                out[r] = X[k]
        return out

    def _candidate_weights(self, candidates: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(a, b, columns (nc, 2N)): d x_c = a d x_k + b d x_{k+1}, and the variables of (x_k, x_{k+1})
        (-1 where fixed or absent)."""
        nc = len(candidates)
        a, b = np.ones(nc), np.zeros(nc)
        cols = np.full((nc, 2 * self.N), -1, dtype=np.int64)
        for r, (k, label) in enumerate(candidates):
            cols[r, : self.N] = self.xi[k]
            if is_between(label):
                s = self.intervals.fraction(label[0], label[1].sample)
                a[r], b[r] = 1.0 - s, s
                cols[r, self.N :] = self.xi[k + 1]
        return a, b, cols

    @staticmethod
    def _inner(label):
        """The (penalty index, the penalty's own label) a candidate's row is evaluated with."""
        return (label[0], label[1].label) if is_between(label) else label

    def _rows_at(self, pen_index: int, states: np.ndarray, labels: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(values, gradients (n, N), found) of row ``labels[i]`` of penalty ``pen_index`` at each
        ``states[i]`` (:func:`escp_drake.model.penalty.rows_by_label`)."""
        return rows_by_label(self.p.penalties[pen_index], pen_index, states, labels)

    def candidate_rows(self, X: np.ndarray, candidates: list) -> tuple[np.ndarray, np.ndarray]:
        """Value and gradient (N,) of each candidate (k, label) at its state (x_k, or x_{k,s} between
        the knots); a candidate whose row has gone gets g = -1 and a zero gradient."""
        nc = len(candidates)
        gc, cg = np.full(nc, -1.0), np.zeros((nc, self.N))
        Xc = self._candidate_states(X, candidates)
        for pen_index in range(len(self.p.penalties)):
            members = [i for i, (_, label) in enumerate(candidates) if label[0] == pen_index]
            if members:
                g, J, _ = self._rows_at(pen_index, Xc[members], [self._inner(candidates[i][1]) for i in members])
                gc[members], cg[members] = g, J
        return gc, cg

    def _evaluate(self, X, U, active: ActiveSet):
        """Equality rows c and A = dc/dz, candidate rows g_c and Gc = dg_c/dz (and its dense rows), grad J."""
        p, N = self.p, self.N
        lin = self.discrete.linearize_dynamics(X, U)
        K1 = self.K - 1
        drow = np.arange(K1 * N).reshape(K1, N)
        blocks = [
            _scatter(drow, self.xi[:-1], lin.jac_x0),
            _scatter(drow, self.xi[1:], lin.jac_x1),
            _scatter(drow, self.ui, lin.jac_u),
        ]
        c = [lin.residual.reshape(-1)]
        row = K1 * N
        for k, g, J in zip(p.constraint_knots, *self.discrete.constraint_rows(X)):
            blocks.append(_scatter(row + np.arange(g.size)[None, :], self.xi[k][None, :], J[None]))
            c.append(g)
            row += g.size
        if active.box:
            kk, ii, bb = (np.array(v) for v in zip(*active.box))
            blocks.append((row + np.arange(kk.size), self.ui[kk, ii], np.ones(kk.size)))
            c.append(U[kk, ii] - bb)
            row += kk.size
        for k, b in active.balls:
            ball = p.system.control_set.balls[b]
            idx = list(ball.indices)
            blocks.append((np.full(len(idx), row), self.ui[k, idx], U[k, idx]))
            c.append(np.array([0.5 * (U[k, idx] @ U[k, idx] - ball.radius**2)]))
            row += 1
        A = _Triplets.of(blocks, (row, self.n))
        # the rows that enter F are the candidates': evaluate the penalties at their knots only
        # (on the arm, signed distances at every knot were a third of an attempt's time)
        nc = len(active.candidates)
        gc, cg = self.candidate_rows(X, active.candidates)
        if nc:
            a, b, cols = self._candidate_weights(active.candidates)
            vals = np.concatenate([a[:, None] * cg, b[:, None] * cg], axis=1)
            Gc = _Triplets.of([_scatter(np.arange(nc)[:, None], cols, vals[:, None, :])], (nc, self.n))
        else:
            Gc = _Triplets.of([], (0, self.n))
        grad = np.zeros(self.n)
        grad[self.nx :] = (2.0 * self.h[:, None] * (U @ self.R.T)).reshape(-1)
        return np.concatenate(c), A, gc, Gc, grad, cg

    def _dynamics_hessian(self, X, U, y_dyn):
        """sum_k y_k' d^2 r_k over (x_k, x_{k+1}, u_k), as COO triplets (discretization.dynamics_hessian)."""
        var = np.concatenate([self.xi[:-1], self.xi[1:], self.ui], axis=1)  # (K-1, 2N+m)
        blocks = discretization.dynamics_hessian(
            self.p.system, self.p.discretization, X, U, self.h, y_dyn, self.params.fd_step, self.p.substeps
        )
        return [_scatter(var, var, blocks)]

    def _contact_hessians(self, X, candidates, lam, cg) -> np.ndarray:
        """grad^2 g for every candidate with lambda != 0 (the others' term lambda grad^2 g vanishes),
        (nc, N, N), by one-sided differences of its gradient ``cg``, followed by label, at every
        iteration (held over a round, they made Newton converge only linearly)."""
        N, eps = self.N, self.params.fd_step
        H = np.zeros((len(candidates), N, N))
        nonlinear = [
            i
            for i, (k, label) in enumerate(candidates)
            if lam[i] != 0.0 and not isinstance(self.p.penalties[label[0]], LinearPenalty)
        ]
        if not nonlinear:
            return H
        Xc = self._candidate_states(X, candidates)
        coords = self._coordinates(Xc[nonlinear], {candidates[i][1][0] for i in nonlinear})
        ne = coords.size
        by_penalty: dict = {}
        for i in nonlinear:
            by_penalty.setdefault(candidates[i][1][0], []).append(i)
        for pen_index, members in by_penalty.items():
            pen = as_penalty(self.p.penalties[pen_index])
            if pen.has_pair_hessians and pen.pair_hessians_cheaper(ne):
                # signed distances of a plant with fewer positions than state coordinates (the arm's
                # 7 angles against 14): differences in the positions, through the chain rule
                H[members] = pen.pair_hessians(Xc[members], [self._inner(candidates[i][1])[1] for i in members], eps)
                continue
            # every candidate's own row at its state, perturbed along each coordinate it can depend on
            Xp = np.repeat(Xc[members], ne, axis=0)
            Xp[np.arange(len(members) * ne), np.tile(coords, len(members))] += eps
            _, Jp, found = self._rows_at(
                pen_index, Xp, [self._inner(candidates[i][1]) for i in members for _ in range(ne)]
            )
            for m, i in enumerate(members):
                Hk = np.zeros((N, N))
                rows = slice(m * ne, (m + 1) * ne)
                Hk[coords] = np.where(
                    found[rows, None], (Jp[rows] - cg[i][None, :]) / eps, 0.0
                )  # row e: d grad / d x_e
                H[i] = 0.5 * (Hk + Hk.T)
        return H

    def _coordinates(self, X: np.ndarray, penalties: set) -> np.ndarray:
        """The state coordinates the given penalties can depend on: for a signed-distance penalty,
        those its map to the plant's positions reads (the free-flyer's 3 of 13), else all."""
        used = np.zeros(self.N, dtype=bool)
        for i in penalties:
            jac = as_penalty(self.p.penalties[i]).positions_jacobian
            used |= np.ones(self.N, dtype=bool) if jac is None else (np.abs(jac(X)) > 0).any(axis=(0, 1))
        return np.flatnonzero(used)

    def _hessian(self, X, U, y, lam, active, contact_H) -> _Triplets:
        y_dyn, y_con, _, y_ball = self._split(y, active)
        trip = self._dynamics_hessian(X, U, y_dyn)
        trip.append(_scatter(self.ui, self.ui, 2.0 * self.h[:, None, None] * self.R[None]))
        for con, k, yc in zip(self.p.constraints, self.p.constraint_knots, y_con):
            if con.matrix is None:  # a nonlinear pointwise constraint: differences of its Jacobian
                eps, x = self.params.fd_step, X[k]
                Hc = np.zeros((self.N, self.N))
                for e in range(self.N):
                    d = np.zeros(self.N)
                    d[e] = eps
                    Hc[:, e] = (con.evaluate(x + d)[1].T @ yc - con.evaluate(x - d)[1].T @ yc) / (2 * eps)
                trip.append(_scatter(self.xi[k][None], self.xi[k][None], 0.5 * (Hc + Hc.T)[None]))
        if active.candidates:
            a, b, cols = self._candidate_weights(active.candidates)
            Hl = contact_H * lam[:, None, None]
            # d^2 g(x_c) over (x_k, x_{k+1}) = [[a^2, ab], [ab, b^2]] (x) grad^2 g (between_knots.py)
            blocks = np.block(
                [
                    [(a * a)[:, None, None] * Hl, (a * b)[:, None, None] * Hl],
                    [(a * b)[:, None, None] * Hl, (b * b)[:, None, None] * Hl],
                ]
            )
            trip.append(_scatter(cols, cols, blocks))
        for (k, b), yb in zip(active.balls, y_ball):
            idx = self.ui[k, list(self.p.system.control_set.balls[b].indices)]
            trip.append((idx, idx, np.full(idx.size, yb)))
        return _Triplets.of(trip, (self.n, self.n))

    # -- bookkeeping ------------------------------------------------------------------------
    def _split(self, y: np.ndarray, active: ActiveSet):
        K1, N = self.K - 1, self.N
        y_dyn = y[: K1 * N].reshape(K1, N)
        row = K1 * N
        y_con = []
        for c in self.p.constraints:
            n = c.num_rows(self.p.x0)
            y_con.append(y[row : row + n])
            row += n
        nb = len(active.box)
        return y_dyn, y_con, y[row : row + nb], y[row + nb :]

    def _sigma(self, active: ActiveSet) -> np.ndarray:
        """omega w_k per candidate (omega h_k between the knots): the hinge's largest multiplier, the
        scale of lambda."""
        return np.array(
            [self.omega * (self.h[k] if is_between(label) else self.w[k]) for k, label in active.candidates]
        )

    def initial_multipliers(self, duals: Optional[Duals], active: ActiveSet) -> tuple[np.ndarray, np.ndarray]:
        """y = -Drake's dual of each equality row, lambda = the hinge multiplier (0 for bounds, balls)."""
        K1, N = self.K - 1, self.N
        y = np.zeros(K1 * N + self.n_con + len(active.box) + len(active.balls))
        lam = np.zeros(len(active.candidates))
        if duals is None:
            return y, lam
        y[: K1 * N] = -np.asarray(duals.dynamics).reshape(-1)
        row = K1 * N
        for d in duals.constraints:
            y[row : row + d.size] = -d
            row += d.size
        for i, cand in enumerate(active.candidates):
            j = self._start_rows.get(cand)
            if j is None:
                continue
            source = duals.intervals if is_between(cand[1]) else duals.penalties
            lam[i] = max(0.0, source[cand[0], j]) if source.size else 0.0
        return y, lam

    def _remap(self, y, lam, old: ActiveSet, new: ActiveSet):
        """Carry the multipliers over to a corrected active set (0 for the rows that join it)."""
        _, _, y_box, y_ball = self._split(y, old)
        n_eq = y.size - y_box.size - y_ball.size
        out = [y[:n_eq]]
        for rows_old, vals, rows_new in ((old.box, y_box, new.box), (old.balls, y_ball, new.balls)):
            known = {tuple(r[:2]): v for r, v in zip(rows_old, vals)}
            out.append(np.array([known.get(tuple(r[:2]), 0.0) for r in rows_new]))
        known = dict(zip(old.candidates, lam))
        return np.concatenate(out), np.array([known.get(r, 0.0) for r in new.candidates])

    def initial_active_set(self, X, U, duals: Optional[Duals]) -> ActiveSet:
        p, tol = self.p, self.params
        G, _, labels = self._labelled_rows(X)
        near = G > -tol.contact_band
        if duals is not None and duals.penalties.size:
            near |= duals.penalties > tol.contact_tolerance * self.omega * self.w[:, None]
        near[0] = False  # x_0 is fixed
        # candidates are (knot, label); the LEOCP's duals are by row, at the iterate
        self._start_rows = {
            (int(k), labels[k][j]): int(j) for k, j in zip(*np.nonzero(near)) if labels[k][j] is not None
        }
        if self.intervals:
            Gi, ilabels = self._interval_labels(X)
            near_i = Gi > -tol.contact_band
            if duals is not None and duals.intervals.size:
                near_i |= duals.intervals > tol.contact_tolerance * self.omega * self.h[:, None]
            self._start_rows.update(
                {(int(k), ilabels[k][j]): int(j) for k, j in zip(*np.nonzero(near_i)) if ilabels[k][j] is not None}
            )
        candidates = list(self._start_rows)
        cs = p.system.control_set
        box = []
        for bound in (cs.lower, cs.upper):
            close = np.abs(U - bound[None, :]) <= tol.bound_tolerance * np.maximum(1.0, np.abs(bound))[None, :]
            box += [(int(k), int(i), float(bound[i])) for k, i in zip(*np.nonzero(close & np.isfinite(bound)[None, :]))]
        balls = []
        for b, ball in enumerate(cs.balls):
            norms = np.linalg.norm(U[:, list(ball.indices)], axis=1)
            balls += [(int(k), b) for k in np.nonzero(norms >= ball.radius * (1.0 - tol.bound_tolerance))[0]]
        return ActiveSet(candidates, box, balls)

    def unpack(self, z: np.ndarray):
        X = np.vstack([self.p.x0[None, :], z[: self.nx].reshape(self.K - 1, self.N)])
        return X, z[self.nx :].reshape(self.K - 1, self.m)

    # -- the method -------------------------------------------------------------------------
    def _F(self, ev, y, lam, sigma):
        c, A, gc, Gc, grad, _ = ev
        phi, d_nu, d_g = fischer_burmeister(lam / sigma, gc) if lam.size else (np.zeros(0),) * 3
        F = np.concatenate([(grad + A.rmatvec(y) + Gc.rmatvec(lam)) / max(1.0, float(np.max(np.abs(grad)))), c, phi])
        return F, d_nu, d_g

    def _jacobian(self, ev, H: _Triplets, d_nu: np.ndarray, d_g: np.ndarray, sigma: np.ndarray) -> sp.csc_matrix:
        """J_F (see the module's docstring) assembled from triplets in one go."""
        _, A, _, Gc, grad, _ = ev
        scale = max(1.0, float(np.max(np.abs(grad))))
        n, ne, nc = self.n, A.shape[0], Gc.shape[0]
        diag = n + ne + np.arange(nc)
        R = np.concatenate([H.rows, A.cols, Gc.cols, n + A.rows, n + ne + Gc.rows, diag])
        C = np.concatenate([H.cols, n + A.rows, n + ne + Gc.rows, A.cols, Gc.cols, diag])
        # _DUAL_REGULARIZATION keeps J regular where touching contacts have dependent gradients
        V = np.concatenate(
            [
                H.vals / scale,
                A.vals / scale,
                Gc.vals / scale,
                A.vals,
                d_g[Gc.rows] * Gc.vals,
                (d_nu + _DUAL_REGULARIZATION) / sigma,
            ]
        )
        size = n + ne + nc
        return sp.csc_matrix((V, (R, C)), shape=(size, size))

    # -- the public residual and Jacobian ------------------------------------------------------
    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """z = (x_1..x_{K-1}, u_0..u_{K-2}), the unknowns (x_0 = x0 is fixed); ``unpack`` inverts it."""
        return np.concatenate([X[1:].reshape(-1), U.reshape(-1)])

    def residual(self, X: np.ndarray, U: np.ndarray, y: np.ndarray, lam: np.ndarray, active: ActiveSet) -> np.ndarray:
        """F at (X, U) with the equality multipliers ``y`` and the candidates' ``lam``, for ``active``
        (its gradient rows scaled by max(1, |grad J|))."""
        return self._F(self._evaluate(X, U, active), y, lam, self._sigma(active))[0]

    def jacobian(
        self, X: np.ndarray, U: np.ndarray, y: np.ndarray, lam: np.ndarray, active: ActiveSet
    ) -> sp.csc_matrix:
        """J_F = dF / d(z, y, lambda) at the same point, as Newton's step solves it."""
        sigma = self._sigma(active)
        ev = self._evaluate(X, U, active)
        _, d_nu, d_g = self._F(ev, y, lam, sigma)
        H = self._hessian(X, U, y, lam, active, self._contact_hessians(X, active.candidates, lam, ev[5]))
        return self._jacobian(ev, H, d_nu, d_g, sigma)
