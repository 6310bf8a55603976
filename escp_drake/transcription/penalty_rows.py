"""The LEOCP's penalised rows, screened: only the hinge rows that can matter go to the solver.

The LEOCP writes each penalised row j at knot k as a hinge with a slack (escp_drake/model/penalty.py):

    s >= 0,   s >= g_j(x_k^-) + dg_j/dx (x_k - x_k^-),   cost omega w_k s.

Most rows are far from their kink: obstacles beyond the cut-off, joint limits never
approached. Yet every row costs the interior-point solver a constraint and a slack, and on
the arm the rows far from their kink were most of each solve's time.

**Screening, exact.** The program holds a pool of slots, each a slack and a row whose
coefficients name its knot. An iteration fills the pool with the rows whose value at the
reference is above ``-screen``. After the solve, every left-out row is checked at the
solution by its linearised value. If one is above ``-tolerance`` it joins the pool, and the
LEOCP is solved again. When every left-out row is strictly negative at the solution, the
solution is also optimal for the LEOCP with every row: the left-out hinges are zero there,
with zero subgradient, and they are non-negative everywhere, so adding them to a convex
problem does not move its minimum. Unused slots are zero rows at a unit cost, which pins
their slacks at 0. The pool doubles when it runs out of slots, and it never shrinks.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class PenaltyRowPool:
    """The screened hinge rows of a LEOCP with states ``X`` (K, N) and P rows per knot.

    With ``pairs``, the rows belong to the K-1 intervals and each reads the two knots
    (x_k, x_{k+1}) (escp_drake/transcription/between_knots.py): its Jacobian has 2N columns, which are
    contiguous in vec(X). The row states ``Xr`` and ``X`` the methods take are then the pairs
    [x_k, x_{k+1}] (K-1, 2N) (see :func:`row_states`).
    """

    def __init__(
        self,
        prog,
        X: np.ndarray,
        P: int,
        weights: np.ndarray,
        screen: float = 0.05,
        tolerance: float = 1e-9,
        capacity: int = 32,
        pairs: bool = False,
    ):
        self.prog, self.X = prog, X
        K, self.stride = X.shape
        self.num_x = X.size
        self.pairs = pairs
        self.K = K - 1 if pairs else K  # the row groups: intervals or knots
        self.N = 2 * self.stride if pairs else self.stride  # a row's width
        self.P, self.w = P, weights
        self.screen, self.tolerance = screen, tolerance
        self.capacity = 0
        self.slacks = np.zeros(0, dtype=object)
        self.binding = self.cost = None
        self.bounds: list = []  # the slacks' bindings s >= 0, one per growth, in slot order
        self.costs = np.zeros(0)  # the slots' cost coefficients now
        self.rows = np.zeros(0, dtype=int)  # flat row indices k * P + j of the filled slots
        self._grow(min(max(capacity, 1), self.K * P))

    def _grow(self, need: int) -> None:
        cap = min(self.K * self.P, max(need, 2 * self.capacity))
        s = self.prog.NewContinuousVariables(cap - self.capacity, "s")
        self.bounds.append(self.prog.AddBoundingBoxConstraint(0.0, np.inf, s))
        self.slacks = np.concatenate([self.slacks, s])
        if self.binding is not None:
            self.prog.RemoveConstraint(self.binding)
            self.prog.RemoveCost(self.cost)
        self.capacity = cap
        self.cost = self.prog.AddLinearCost(np.ones(cap), 0.0, self.slacks)
        A = sp.hstack([sp.csc_matrix((cap, self.num_x)), -sp.identity(cap, format="csc")], format="csc")
        self.binding = self.prog.AddLinearConstraint(
            A, np.full(cap, -np.inf), np.zeros(cap), np.concatenate([self.X.reshape(-1), self.slacks])
        )

    def select(
        self, values: np.ndarray, jacobians: np.ndarray, reach: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The rows worth solving with at a reference where the rows take ``values`` (K, P).

        Returns (required, optional): the rows above ``-screen``, and the rows that a step of
        ``reach[k]`` at their knot can bring there to first order, most likely first. Early
        steps are long, and without the reach they left out rows that the solution then
        touched, each of which costs a re-solve. Optional rows
        only fill free slots, so that the pool grows only for rows that a solution touched
        (unused slots cost the solver as much as rows).
        """
        required = np.flatnonzero(values.reshape(-1) > -self.screen)
        if reach is None:
            return required, np.zeros(0, dtype=int)
        v = (values + reach[:, None] * np.linalg.norm(jacobians, axis=2)).reshape(-1)
        optional = np.setdiff1d(np.flatnonzero(v > -self.screen), required, assume_unique=True)
        return required, optional[np.argsort(-v[optional], kind="stable")]

    def write(
        self,
        values: np.ndarray,
        jacobians: np.ndarray,
        Xr: np.ndarray,
        omega: float,
        rows: np.ndarray,
        optional: np.ndarray | None = None,
    ) -> None:
        """Fill the slots with ``rows`` (and as many ``optional`` rows as there are free slots),
        linearised at Xr (values (K, P), jacobians (K, P, N))."""
        rows = np.unique(rows)
        if rows.size > self.capacity:
            self._grow(rows.size)
        if optional is not None and optional.size and rows.size < self.capacity:
            rows = np.union1d(rows, optional[: self.capacity - rows.size])
        n, cap, N = rows.size, self.capacity, self.N
        k, j = rows // self.P, rows % self.P
        Jp = jacobians[k, j]
        r = np.concatenate([np.repeat(np.arange(n), N), np.arange(cap)])
        c = np.concatenate(
            [(k[:, None] * self.stride + np.arange(N)[None, :]).reshape(-1), self.num_x + np.arange(cap)]
        )
        v = np.concatenate([Jp.reshape(-1), -np.ones(cap)])
        A = sp.csc_matrix((v, (r, c)), shape=(cap, self.num_x + cap))
        ub = np.zeros(cap)
        ub[:n] = np.einsum("rn,rn->r", Jp, Xr[k]) - values[k, j]
        self.binding.evaluator().UpdateCoefficients(A, np.full(cap, -np.inf), ub)
        cost = np.ones(cap)
        cost[:n] = omega * self.w[k]
        self.cost.evaluator().UpdateCoefficients(cost, 0.0)
        self.rows, self.costs = rows, cost

    def missing(self, values: np.ndarray, jacobians: np.ndarray, Xr: np.ndarray, X: np.ndarray) -> np.ndarray:
        """The left-out rows whose linearisation at Xr is not strictly negative at the solution X."""
        lin = values + np.einsum("kpn,kn->kp", jacobians, X - Xr)
        out = np.flatnonzero(lin.reshape(-1) > -self.tolerance)
        return np.setdiff1d(out, self.rows, assume_unique=True)

    def refill(
        self,
        values: np.ndarray,
        jacobians: np.ndarray,
        Xr: np.ndarray,
        X: np.ndarray,
        omega: float,
        everything: bool = False,
    ) -> bool:
        """After a solve at X: put the left-out rows that X touches into the pool (every row when
        ``everything``, which ends any re-solve loop for certain). True when the pool changed and
        the program must be solved again."""
        missing = self.missing(values, jacobians, Xr, X)
        if not missing.size:
            return False
        rows = np.arange(self.K * self.P) if everything else np.concatenate([self.rows, missing])
        self.write(values, jacobians, Xr, omega, rows)
        return True

    def snapshot(self) -> tuple:
        """What ``multipliers`` needs of the pool as it is now, to read a solve's multipliers after
        the pool has changed (grown, or been rewritten for the next LEOCP)."""
        return tuple(self.bounds), self.rows.copy(), self.costs.copy()

    def multipliers(self, result, snapshot: tuple | None = None) -> np.ndarray:
        """(K, P): each filled row's hinge multiplier lambda >= 0, 0 elsewhere, from the dual of its
        slack's bound: stationarity in the slack s of a row (cost c s, rows s >= g + J dx and
        s >= 0) gives c = lambda + mu, with mu Drake's dual of s >= 0, so lambda = c - mu.

        The slacks' bounds are read because Drake's ``GetDualSolution`` copies a binding's
        variables, and the row binding's are all of X (its cost grows with the knots), the
        bounds' only the slacks. ``snapshot`` is the pool's at the solve of ``result`` (default: now)."""
        bounds, rows, costs = self.snapshot() if snapshot is None else snapshot
        mu = np.concatenate([np.asarray(result.GetDualSolution(b)).reshape(-1) for b in bounds])
        lam = np.zeros(self.K * self.P)
        lam[rows] = costs[: rows.size] - mu[: rows.size]
        return lam.reshape(self.K, self.P)


def row_states(X: np.ndarray, pairs: bool) -> np.ndarray:
    """The states a pool's rows read: X itself, or the pairs [x_k, x_{k+1}] (K-1, 2N)."""
    return np.concatenate([X[:-1], X[1:]], axis=1) if pairs else X
