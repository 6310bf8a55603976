"""Newton's method on the KKT conditions of the discrete problem: the quadratic finish of E-SCP.

**Why.** The LEOCP keeps the cost's Hessian but linearises the dynamics, so it never sees
their curvature: near a solution the SCP iterates converge only linearly (docs/design.md,
"The defaults"). A fixed point of the SCP, with the trust region
inactive, is a KKT point of the discrete problem that the LEOCP linearises:

    minimise   J(z) = sum_k h_k u_k' R u_k + omega sum_k w_k sum_j max(0, g_j(x_k))
    subject to r_k(x_k, x_{k+1}, u_k) = 0          (the discrete dynamics, escp_drake/transcription/discretization.py)
               G^i(x_{k_i}) = 0                    (waypoints and goal)
               u_k in U

with z = (x_1..x_{K-1}, u_0..u_{K-2}) (x_0 = x0 is fixed). At a solution that keeps every
penalised row, the hinge contributes lambda_kj grad g_j(x_k) with lambda_kj in
[0, omega w_k], its subdifferential, and lambda_kj g_j(x_k) = 0. Newton's method on these
conditions reaches that point in a few steps:

    F(z, y, lambda) = [ grad J + A' y + Gc' lambda ;  c(z) ;  phi(lambda / (omega w), -g_c(z)) ] = 0

Here:
- c collects the equality rows (dynamics, G^i, and the active bounds and balls of U), and A = dc/dz;
- g_c are the *contact candidates*: the rows within ``contact_band`` of their kink, or with a
  positive hinge multiplier in the LEOCP duals;
- phi(a, b) = a + b - sqrt(a^2 + b^2) is the Fischer-Burmeister function (the shooting's,
  escp_drake/finish/shooting.py), zero exactly when a >= 0, b >= 0 and a b = 0. With it the method
  finds which candidates touch (the LEOCP's
  linearised rows touch at more knots than the converged trajectory does), which a fixed
  active set cannot.

Each step solves J_F d = -F with the sparse LU of

    J_F = [ H            A'  Gc'       ]
          [ A            0   0         ]
          [ D_g Gc       0   D_nu / ow ]

where H = grad^2 J + sum_i y_i grad^2 c_i + sum_c lambda_c grad^2 g_c is the Lagrangian's
Hessian. Its parts:
- the dynamics' second derivatives (``discretization.dynamics_hessian``): of the system's
  closed-form Gauss step where it has one (the torus), else of F at the scheme's points, the
  system's own (``batch_weighted_hessian``: the torus, the flyers) or by central differences of its
  Jacobians (for a control-affine F, d^2F/du^2 = 0); the residual F itself stays exact, only the
  step is approximate;
- the contacts' second derivatives, by one-sided differences of the penalty's gradients (for signed
  distances of a plant with fewer positions than state coordinates, in the positions:
  ``SignedDistancePenalty.pair_hessians``);
- y I for each active ball.

D_nu gets 1e-9 added (``_DUAL_REGULARIZATION``): where two touching contacts share a gradient
(one knot against two adjoining boxes) J_F is singular without it, and F, hence the answer, does
not change. The steps are damped by a backtracking line search on |F|.

**Acceptance.** An answer is accepted only when it is a KKT point of the penalised problem:
- the scaled residual is at most ``tolerance``, or at most ``floor_tolerance`` where no step
  decreases it any more (rounding: the gradient rows are sums of about 10^3 terms);
- every contact multiplier is at most omega w_k (above it, the hinge would prefer to penetrate);
- every row that is not a candidate is <= 0;
- U holds, with the multipliers of the active bounds and balls of the right sign;
- it lies within ``max_distance`` times the last SCP step of the iterate, or twice the distance
  the SCP's geometric tail has still to go (step / (1 - r), r the steps' recent contraction),
  whichever is larger, so it is the point the SCP was converging to and not another;
- its cost is no higher than the iterate's, up to 1e-4 relative.

A violated row, bound or ball joins its set, and a bound or ball with the wrong sign leaves
it, for up to ``rounds`` rounds. If no round succeeds, SCP carries on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from typing import NamedTuple

from ..transcription import discretization
from ..transcription.between_knots import IntervalRows
from ..model.checks import finite_positive, integer_at_least
from ..model.cost import control_energy
from ..model.penalty import LinearPenalty, as_penalty, rows_by_label
from ..model.problem import Problem
from ..transcription.duals import Duals
from .base import Finish, FinishParameters, Iterate
from .complementarity import fischer_burmeister


# Added to d phi / d nu of every contact's Fischer-Burmeister row in the Newton matrix (F itself is
# unchanged, so the answers are too). Where the body touches two geometries with the same normal at
# one knot (the ISS module's adjoining wall boxes), their rows' gradients coincide and only the sum of
# the two multipliers is determined: without it the LU splits them arbitrarily or finds the matrix
# singular, and the attempts fail.
_DUAL_REGULARIZATION = 1e-9
_ROWS_WITHIN = 0.05  # how far below its kink a penalty row is still evaluated (KktNewton._penalties)


@dataclass
class NewtonParameters(FinishParameters):
    """Settings of the KKT Newton finish (on by default in :class:`GustoParameters`).

    Args:
        trigger_step: try after an accepted SCP iteration whose relative step is at most
            this, and whose iterate keeps every penalised row.
        settled: ... and only once the LEOCP's contact set (the hinge rows with a multiplier
            above ``contact_tolerance * omega * w_k``) has stayed the same for this many accepted
            iterations: before that, Newton's contact guess is wrong and it fails.
        max_attempts: attempts per solve. After a failed attempt, the next one waits until
            the step has halved.
        early_attempts: after a coarse start (escp_drake/scp/coarse_start.py), attempts before the
            contact set has settled, from the first accepted iteration whose step is at most
            ``trigger_step``: the fine SCP starts close to its solution. A failed early attempt
            neither counts among ``max_attempts`` nor delays the others; the next early one
            waits for the step to halve.
        max_iterations: Newton iterations per round of an attempt.
        chord_residual: below this residual, an iteration first tries a chord step: the full step
            with the round's last factorisation of J_F, one evaluation of F instead of new
            Hessians and a new LU. It is kept if
            it cuts the residual tenfold, else the iteration is a Newton step as usual.
        tolerance: convergence bound on the infinity norm of F, its gradient rows divided by
            max(1, |grad J|). Tight, because every dynamics residual left adds to the manifold
            error along the knots.
        floor_tolerance: a residual at most this is accepted where Newton stops decreasing it
            (rounding: the gradient rows are sums of many terms).
        start_residual: an attempt whose |F| at the iterate exceeds this stops there (one
            evaluation, a few ms), far from where Newton converges.
        contact_band: rows with g > -contact_band at the iterate are contact candidates
            (in the penalty's units: metres for signed distances).
        contact_tolerance: so are rows whose LEOCP hinge multiplier exceeds this fraction of
            omega w_k.
        bound_tolerance: relative distance to a bound, or to a ball's radius, that makes it active.
        rounds: active-set corrections per attempt.
        max_distance: the answer must lie within this many last SCP steps of the iterate
            (relative, like the step).
        fd_step: the difference step of the Hessians.
    """

    trigger_step: float = 3e-2
    settled: int = 2
    max_attempts: int = 4
    early_attempts: int = 1
    max_iterations: int = 10
    chord_residual: float = 1e-6
    tolerance: float = 1e-13
    floor_tolerance: float = 1e-10
    start_residual: float = 2e-2
    contact_band: float = 5e-3
    contact_tolerance: float = 1e-6
    bound_tolerance: float = 1e-6
    rounds: int = 3
    max_distance: float = 20.0
    fd_step: float = 1e-6

    def __post_init__(self) -> None:
        for name, minimum in (
            ("settled", 0),
            ("early_attempts", 0),
            ("max_attempts", 1),
            ("max_iterations", 1),
            ("rounds", 1),
        ):
            integer_at_least(f"newton.{name}", getattr(self, name), minimum)
        for name in (
            "trigger_step",
            "chord_residual",
            "tolerance",
            "floor_tolerance",
            "start_residual",
            "contact_band",
            "contact_tolerance",
            "bound_tolerance",
            "max_distance",
            "fd_step",
        ):
            finite_positive(f"newton.{name}", getattr(self, name))
        if self.floor_tolerance < self.tolerance:
            raise ValueError(
                f"newton.floor_tolerance must be >= newton.tolerance = {self.tolerance!r}, got {self.floor_tolerance!r}"
            )

    def create(self) -> "NewtonFinish":
        return NewtonFinish(self)


@dataclass
class NewtonReport:
    """What one attempt did. ``success`` means its trajectory was accepted."""

    success: bool
    message: str
    scp_iteration: int = 0
    screened: bool = False  # stopped at once: the residual at the iterate was above start_residual
    early: bool = False  # an early attempt (NewtonParameters.early_attempts)
    iterations: int = 0  # Newton iterations over all rounds
    chord_steps: int = 0  # of which chord steps (NewtonParameters.chord_residual)
    residuals: list = field(
        default_factory=list
    )  # the scaled residual |F| at the start of each round and after each iteration
    candidates: int = 0  # contact candidates in the last round
    contacts: int = 0  # candidates that touch (lambda > 0) at the answer
    cost: float = np.nan
    states: Optional[np.ndarray] = None
    controls: Optional[np.ndarray] = None
    duals: Optional[Duals] = None  # the KKT multipliers, in the LEOCP's (Drake's) convention
    wall_time: float = 0.0

    @property
    def counted(self) -> bool:
        return not self.screened


def contact_set(
    penalties, omega: float, weights: np.ndarray, tolerance: float, interval_weights: Optional[np.ndarray] = None
) -> frozenset:
    """The hinge rows (k, j) whose LEOCP multiplier (``penalties`` (K, P), as ``Duals.penalties``)
    exceeds ``tolerance * omega * w_k``; with ``penalties`` a pair (knots' (K, P), intervals' (K-1, Q),
    as ``Duals.intervals``), also the rows between the knots, as (k, j, "interval") with weights
    ``interval_weights`` (h_k)."""
    intervals = None
    if isinstance(penalties, tuple):
        penalties, intervals = penalties
    out = set()
    if penalties is not None and penalties.size:
        out |= {(int(k), int(j)) for k, j in zip(*np.nonzero(penalties > tolerance * omega * weights[:, None]))}
    if intervals is not None and intervals.size:
        out |= {
            (int(k), int(j), "interval")
            for k, j in zip(*np.nonzero(intervals > tolerance * omega * interval_weights[:, None]))
        }
    return frozenset(out)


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


class Between(NamedTuple):
    """The label of a row between the knots: sample ``sample`` of its interval, and the penalty's
    own label of the row there. A candidate (k, (i, Between(a, label))) is the row of penalty i
    at x_{k,s} = (1 - s) x_k + s x_{k+1} (escp_drake/transcription/between_knots.py)."""

    sample: int
    label: object


def _is_between(label) -> bool:
    return isinstance(label[1], Between)


@dataclass
class _ActiveSet:
    candidates: (
        list  # (k, (i, label)): penalised row of penalty i at knot k (or between k and k+1), under complementarity
    )
    box: list  # (k, i, bound): u_ki = bound
    balls: list  # (k, b): ||u_k[ball b]|| = r_b


class KktNewton:
    """Newton's method on the KKT conditions of ``problem`` with the hinge weight ``omega``."""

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
        self.intervals = IntervalRows(problem.penalties, N)
        self._start_rows: dict = {}

    def unsupported(self) -> str:
        c = self.p.cost
        if c.control_linear is not None or c.state_cost is not None:
            return "the cost has terms other than ||u||_R^2 (not supported by the Newton finish)"
        if any(k == 0 for k in self.p.constraint_knots):
            return "a pointwise constraint at t = 0"
        return ""

    # -- evaluations ------------------------------------------------------------------------
    def _penalties(self, X: np.ndarray, labelled: bool = False):
        """Values (K', P) and gradients (K', P, N) of every penalty row at the states X (K', N);
        with ``labelled``, also each row's label per state: (penalty index, the penalty's own label
        of the row, e.g. the geometry pair of a signed distance; None for an unused row), and the
        gradients of a labelled penalty are left at zero (the active-set checks read only values).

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
            if labelled:
                g, J, lab = pen.evaluate_labelled(X, within, with_gradient=False)
                Ls.append([[None if a is None else (i, a) for a in row] for row in lab])
            else:
                g, J = pen.evaluate(X)
            Gs.append(g)
            Js.append(J)
        G, J = np.concatenate(Gs, axis=1), np.concatenate(Js, axis=1)
        if not labelled:
            return G, J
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
            if _is_between(label):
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
            if _is_between(label):
                s = self.intervals.fraction(label[0], label[1].sample)
                a[r], b[r] = 1.0 - s, s
                cols[r, self.N :] = self.xi[k + 1]
        return a, b, cols

    @staticmethod
    def _inner(label):
        """The (penalty index, the penalty's own label) a candidate's row is evaluated with."""
        return (label[0], label[1].label) if _is_between(label) else label

    def _rows_at(self, pen_index: int, states: np.ndarray, labels: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(values, gradients (n, N), found) of row ``labels[i]`` of penalty ``pen_index`` at each
        ``states[i]`` (:func:`escp_drake.model.penalty.rows_by_label`)."""
        return rows_by_label(self.p.penalties[pen_index], pen_index, states, labels)

    def _at_candidates(self, X: np.ndarray, candidates: list) -> tuple[np.ndarray, np.ndarray]:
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

    def _evaluate(self, X, U, active: _ActiveSet):
        """Equality rows c and A = dc/dz, candidate rows g_c and Gc = dg_c/dz (and its dense rows), grad J."""
        p, N = self.p, self.N
        lin = discretization.linearize(p.system, p.discretization, X, U, self.h, p.substeps)
        K1 = self.K - 1
        drow = np.arange(K1 * N).reshape(K1, N)
        blocks = [
            _scatter(drow, self.xi[:-1], lin.jac_x0),
            _scatter(drow, self.xi[1:], lin.jac_x1),
            _scatter(drow, self.ui, lin.jac_u),
        ]
        c = [lin.residual.reshape(-1)]
        row = K1 * N
        for con, k in zip(p.constraints, p.constraint_knots):
            g, J = con.evaluate(X[k])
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
        gc, cg = self._at_candidates(X, active.candidates)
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
            if pen.has_pair_hessians and pen.num_positions < ne and pen.positions_are_coordinates:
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
    def _split(self, y: np.ndarray, active: _ActiveSet):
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

    def _sigma(self, active: _ActiveSet) -> np.ndarray:
        """omega w_k per candidate (omega h_k between the knots): the hinge's largest multiplier, the
        scale of lambda."""
        return np.array(
            [self.omega * (self.h[k] if _is_between(label) else self.w[k]) for k, label in active.candidates]
        )

    def _initial_multipliers(self, duals: Optional[Duals], active: _ActiveSet) -> tuple[np.ndarray, np.ndarray]:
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
            source = duals.intervals if _is_between(cand[1]) else duals.penalties
            lam[i] = max(0.0, source[cand[0], j]) if source.size else 0.0
        return y, lam

    def _remap(self, y, lam, old: _ActiveSet, new: _ActiveSet):
        """Carry the multipliers over to a corrected active set (0 for the rows that join it)."""
        _, _, y_box, y_ball = self._split(y, old)
        n_eq = y.size - y_box.size - y_ball.size
        out = [y[:n_eq]]
        for rows_old, vals, rows_new in ((old.box, y_box, new.box), (old.balls, y_ball, new.balls)):
            known = {tuple(r[:2]): v for r, v in zip(rows_old, vals)}
            out.append(np.array([known.get(tuple(r[:2]), 0.0) for r in rows_new]))
        known = dict(zip(old.candidates, lam))
        return np.concatenate(out), np.array([known.get(r, 0.0) for r in new.candidates])

    def initial_active_set(self, X, U, duals: Optional[Duals]) -> _ActiveSet:
        p, tol = self.p, self.params
        G, _, labels = self._penalties(X, labelled=True)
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
        return _ActiveSet(candidates, box, balls)

    def _unpack(self, z: np.ndarray):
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

    def _round(self, X, U, y, lam, active, report: NewtonReport):
        """Semi-smooth Newton iterations with the bounds and balls held; returns (converged, X, U, y, lam, msg)."""
        sigma = self._sigma(active)
        z = np.concatenate([X[1:].reshape(-1), U.reshape(-1)])
        ev = self._evaluate(X, U, active)
        F, dnu, dg = self._F(ev, y, lam, sigma)
        res = float(np.max(np.abs(F)))
        first = res
        if res > self.params.start_residual and not report.residuals:
            report.screened = True
            return False, X, U, y, lam, f"residual {res:.1e} at the iterate > start_residual"
        report.residuals.append(res)
        n, ne = self.n, y.size
        lu = None  # the round's last factorisation of J_F, for chord steps
        for it in range(self.params.max_iterations):
            if res <= self.params.tolerance:
                return True, X, U, y, lam, f"residual {res:.1e}"
            if lu is not None and res <= self.params.chord_residual:
                chord = self._chord_step(lu, z, y, lam, F, res, active, sigma)
                if chord is not None:
                    z, y, lam, X, U, ev, F, dnu, dg, res = chord
                    report.iterations += 1
                    report.chord_steps += 1
                    report.residuals.append(res)
                    continue
            H = self._hessian(X, U, y, lam, active, self._contact_hessians(X, active.candidates, lam, ev[5]))
            J = self._jacobian(ev, H, dnu, dg, sigma)
            try:
                lu = spla.splu(J)
                d = lu.solve(-F)
            except RuntimeError as exc:  # a singular Jacobian: dependent rows
                return False, X, U, y, lam, f"singular Newton matrix ({exc})"
            if not np.isfinite(d).all():
                return False, X, U, y, lam, "non-finite Newton step"
            dz, dy, dl = d[:n], d[n : n + ne], d[n + ne :]
            norm0 = float(F @ F)
            for alpha in (1.0, 0.5, 0.25, 0.125):
                Xn, Un = self._unpack(z + alpha * dz)
                try:
                    evn = self._evaluate(Xn, Un, active)
                except discretization.StageEquationsDiverged:  # a step too long for the Gauss stages
                    continue
                Fn, dnun, dgn = self._F(evn, y + alpha * dy, lam + alpha * dl, sigma)
                if np.isfinite(Fn).all() and float(Fn @ Fn) <= (1.0 - 1e-4 * alpha) * norm0:
                    break
            else:
                if res <= self.params.floor_tolerance:
                    return True, X, U, y, lam, f"residual {res:.1e}, at its rounding floor"
                return False, X, U, y, lam, f"no decrease of the residual ({res:.1e})"
            z, y, lam = z + alpha * dz, y + alpha * dy, lam + alpha * dl
            X, U, ev, F, dnu, dg = Xn, Un, evn, Fn, dnun, dgn
            res = float(np.max(np.abs(F)))
            report.iterations += 1
            report.residuals.append(res)
            hist = report.residuals
            if it >= 1 and res > 0.5 * hist[-3] and not self._patient:
                if res <= self.params.floor_tolerance:
                    return True, X, U, y, lam, f"residual {res:.1e}, at its rounding floor"
                # not halving over two iterations: outside Newton's fast basin, stop paying for it
                return False, X, U, y, lam, f"residual {first:.1e} -> {res:.1e} in {it + 1} iterations"
        if res <= self.params.floor_tolerance:
            return (
                True,
                X,
                U,
                y,
                lam,
                f"residual {res:.1e}" + ("" if res <= self.params.tolerance else ", at its rounding floor"),
            )
        return False, X, U, y, lam, f"residual {res:.1e} after {self.params.max_iterations} iterations"

    def _chord_step(self, lu, z, y, lam, F, res, active, sigma):
        """A full step with an earlier factorisation of J_F, kept only if it cuts the residual
        tenfold: near the solution, where J_F hardly changes, it converges about as fast as a
        Newton step at the price of one evaluation. None when it does not."""
        n, ne = self.n, y.size
        d = lu.solve(-F)
        if not np.isfinite(d).all():
            return None
        zn, yn, ln = z + d[:n], y + d[n : n + ne], lam + d[n + ne :]
        Xn, Un = self._unpack(zn)
        try:
            evn = self._evaluate(Xn, Un, active)
        except discretization.StageEquationsDiverged:
            return None
        Fn, dnun, dgn = self._F(evn, yn, ln, sigma)
        resn = float(np.max(np.abs(Fn)))
        if not np.isfinite(resn) or resn > 0.1 * res:
            return None
        return zn, yn, ln, Xn, Un, evn, Fn, dnun, dgn, resn

    def _corrections(
        self, X, U, y, lam, G, labels, active: _ActiveSet, Gi=None, ilabels=None
    ) -> tuple[_ActiveSet, str]:
        """The corrected active set and what was wrong ('' at a KKT point; 'FAIL:...' when hopeless)."""
        _, _, y_box, y_ball = self._split(y, active)
        tol = 1e-9
        sigma = self._sigma(active)
        if lam.size and np.any(lam > sigma * (1.0 + 1e-6)):
            i = int(np.argmax(lam / sigma))
            return active, (
                f"FAIL:contact multiplier {lam[i]:.3g} > omega w_k = {sigma[i]:.3g} at knot "
                f"{active.candidates[i][0]} (the hinge prefers to penetrate)"
            )
        notes = []
        candidates = list(active.candidates)
        known = set(candidates)
        if G.size:
            ks, js = np.nonzero(G[1:] > tol)
            new = [
                (int(k) + 1, labels[k + 1][j])
                for k, j in zip(ks, js)
                if labels[k + 1][j] is not None and (int(k) + 1, labels[k + 1][j]) not in known
            ]
            if new:
                candidates += new
                notes.append(f"{len(new)} violated rows became candidates")
        if Gi is not None and Gi.size:
            ks, js = np.nonzero(Gi > tol)
            new = [
                (int(k), ilabels[k][j])
                for k, j in zip(ks, js)
                if ilabels[k][j] is not None and (int(k), ilabels[k][j]) not in known
            ]
            if new:
                candidates += new
                notes.append(f"{len(new)} violated rows between the knots became candidates")
        # bounds (c = u - bound): u = upper has y >= 0, u = lower has y <= 0; balls have y >= 0
        cs = self.p.system.control_set
        box = [(k, i, b) for (k, i, b), yb in zip(active.box, y_box) if (yb >= -tol if b == cs.upper[i] else yb <= tol)]
        if len(box) < len(active.box):
            notes.append(f"{len(active.box) - len(box)} bounds released")
        held = {(k, i) for k, i, _ in box}
        for bound, outside in ((cs.upper, U > cs.upper[None, :] + tol), (cs.lower, U < cs.lower[None, :] - tol)):
            for k, i in zip(*np.nonzero(outside)):
                if (int(k), int(i)) not in held:
                    box.append((int(k), int(i), float(bound[i])))
                    notes.append("a bound became active")
        balls = [kb for kb, yb in zip(active.balls, y_ball) if yb >= -tol]
        if len(balls) < len(active.balls):
            notes.append(f"{len(active.balls) - len(balls)} balls released")
        held_b = set(balls)
        for b, ball in enumerate(cs.balls):
            norms = np.linalg.norm(U[:, list(ball.indices)], axis=1)
            for k in np.nonzero(norms > ball.radius * (1.0 + tol))[0]:
                if (int(k), b) not in held_b:
                    balls.append((int(k), b))
                    notes.append("a ball became active")
        return _ActiveSet(candidates, box, balls), "; ".join(notes)

    def run(
        self,
        X: np.ndarray,
        U: np.ndarray,
        duals: Optional[Duals],
        last_step: float,
        scp_cost: float,
        scp_iteration: int = 0,
        patient: bool = False,
    ) -> NewtonReport:
        """One attempt. ``patient``: a residual that does not halve over two iterations does not end
        the round (only ``max_iterations`` does): where the SCP's own tail contracts slowly, Newton's
        iterations are the cheaper ones even outside its fast basin."""
        self._patient = patient
        start = time.perf_counter()
        report = NewtonReport(False, "", scp_iteration)
        why = self.unsupported()
        if why:
            report.message = why
            return report
        X0, U0 = X, U
        active = self.initial_active_set(X, U, duals)
        y, lam = self._initial_multipliers(duals, active)
        for rnd in range(self.params.rounds):
            ok, X, U, y, lam, msg = self._round(X, U, y, lam, active, report)
            if not ok:
                report.message = f"round {rnd + 1}: {msg}"
                break
            G, _, labels = self._penalties(X, labelled=True)
            Gi, ilabels = self._interval_labels(X)
            new_active, note = self._corrections(X, U, y, lam, G, labels, active, Gi, ilabels)
            if note.startswith("FAIL:"):
                report.message = note[5:]
                break
            if not note:
                report.message = msg
                report.success = True
                break
            y, lam = self._remap(y, lam, active, new_active)
            active = new_active
            report.message = f"active set still changing after {self.params.rounds} rounds ({note})"
        report.candidates = len(active.candidates)
        report.contacts = int(np.sum(lam > 0.0)) if lam.size else 0
        report.wall_time = time.perf_counter() - start
        if not report.success:
            return report
        distance = max(
            float(np.max(np.abs(X - X0))) / max(1.0, float(np.max(np.abs(X0)))),
            float(np.max(np.abs(U - U0))) / max(1.0, float(np.max(np.abs(U0)))),
        )
        report.cost = control_energy(self.h, U, self.R)
        if distance > self.params.max_distance * max(last_step, 1e-12):
            report.success = False
            report.message = (
                f"moved {distance:.2e} from the iterate, more than {self.params.max_distance:g} x "
                f"the last step {last_step:.2e}"
            )
            return report
        if report.cost > scp_cost * (1.0 + 1e-4) + 1e-12:
            report.success = False
            report.message = f"cost {report.cost:.8g} above the SCP iterate's {scp_cost:.8g}"
            return report
        report.states, report.controls = X, U
        report.duals = self._duals(X, U, y, lam, active, labels, ilabels)
        report.wall_time = time.perf_counter() - start
        return report

    def _duals(self, X, U, y, lam, active, labels, ilabels) -> Duals:
        """The KKT multipliers in the LEOCP's convention (Drake's dual of an equality row is -y)."""
        y_dyn, y_con, _, _ = self._split(y, active)
        lin = discretization.linearize(self.p.system, self.p.discretization, X, U, self.h, self.p.substeps)
        initial = lin.jac_x0[0].T @ y_dyn[0]  # dJ*/dx0 = -(multiplier of x_0 - x0), from stationarity in x_0
        pen = np.zeros((self.K, int(sum(int(p.num_rows) for p in self.p.penalties))))
        ints = np.zeros((self.K - 1, self.intervals.num_rows))
        for (k, label), v in zip(active.candidates, lam):
            table, out = (ilabels, ints) if _is_between(label) else (labels, pen)
            if label in table[k]:
                out[k, table[k].index(label)] = max(0.0, v)
        return Duals(-y_dyn.copy(), initial, [-c.copy() for c in y_con], pen, ints)


def kkt_newton(
    problem: Problem,
    X: np.ndarray,
    U: np.ndarray,
    duals: Optional[Duals],
    omega: float,
    params: Optional[NewtonParameters] = None,
    last_step: float = 1.0,
    scp_cost: float = np.inf,
    scp_iteration: int = 0,
    patient: bool = False,
) -> NewtonReport:
    """One attempt of the KKT Newton finish from the SCP iterate (X, U) and its LEOCP duals."""
    return KktNewton(problem, omega, params or NewtonParameters()).run(
        X, U, duals, last_step, scp_cost, scp_iteration, patient
    )


class NewtonFinish(Finish):
    """The KKT Newton finish in one solve (the rules of :class:`NewtonParameters`).

    A regular attempt needs the LEOCP's contact set settled for ``settled`` accepted iterations;
    after a coarse start, ``early_attempts`` may come before that. After a failed real attempt
    of either kind the next of that kind waits for the step to halve."""

    name = "newton"

    def __init__(self, params: NewtonParameters):
        self.params = params
        self.reports: list[NewtonReport] = []
        self._contacts: Optional[frozenset] = None
        self._settled = 0  # accepted iterations for which the contact set has held
        self._regular_step = np.inf  # the step at the last failed regular attempt
        self._early_step = np.inf  # the step at the last failed early attempt
        self._early = False  # the attempt that ``ready`` announced is an early one
        self._steps: list[float] = []  # the accepted iterations' relative steps

    def observe(self, iterate: Iterate) -> None:
        self._steps.append(iterate.step)
        p = iterate.problem
        now = contact_set(
            iterate.penalty_multipliers(), iterate.omega_used, p.knot_weights, self.params.contact_tolerance, p.steps
        )
        self._settled = self._settled + 1 if now == self._contacts else 0
        self._contacts = now

    def _made(self, early: bool) -> int:
        return sum(r.counted and r.early == early for r in self.reports)

    def ready(self, iterate: Iterate) -> bool:
        nw = self.params
        if iterate.step > nw.trigger_step or iterate.rows_violated or iterate.elastic:
            return False
        settled = self._settled >= nw.settled
        regular = settled and iterate.step <= 0.5 * self._regular_step and self._made(False) < nw.max_attempts
        early = (
            not settled
            and iterate.coarse_started
            and iterate.step <= 0.5 * self._early_step
            and self._made(True) < nw.early_attempts
        )
        self._early = early
        return regular or early

    SLOW_TAIL = 0.9  # a contraction of the SCP's steps above this makes the attempts patient

    def tail_rate(self) -> float:
        """The SCP's recent contraction r: the median ratio of the last three accepted steps (at most 0.99)."""
        s = self._steps[-4:]
        ratios = [b / a for a, b in zip(s[:-1], s[1:]) if a > 0.0]
        return min(float(np.median(ratios)), 0.99) if ratios else 0.0

    def reach(self, step: float) -> float:
        """The distance scale of the answer's guard, in relative steps: the last step, or twice the
        distance the SCP's geometric tail has still to go, 2 step / (1 - r) / max_distance, whichever
        is larger. A slowly contracting SCP (r near 1) is far from its limit although its step is small."""
        r = self.tail_rate()
        return step if r <= 0.0 else max(step, 2.0 * step / (1.0 - r) / self.params.max_distance)

    def attempt(self, iterate: Iterate) -> NewtonReport:
        report = kkt_newton(
            iterate.problem,
            iterate.states,
            iterate.controls,
            iterate.duals(),
            iterate.omega,
            self.params,
            self.reach(iterate.step),
            iterate.cost,
            iterate.iteration,
            patient=self.tail_rate() > self.SLOW_TAIL,
        )
        report.early = self._early
        self.reports.append(report)
        if not report.success and report.counted:
            if report.early:
                self._early_step = iterate.step
            else:
                self._regular_step = iterate.step
        return report
