"""Is a trajectory already a solution? The first-order test the SCP applies to its initial guess.

A trajectory z = (X, U) that meets the discrete dynamics r_k = 0, the pointwise rows G^i = 0 and U,
with every penalised row strictly below its kink, is a KKT point of the discrete problem when

    grad J(z) + C(z)' y + E' mu = 0   for some y, and mu >= 0,

with J the cost sum_k h_k (u_k' R u_k + u_k . F0u(x_k)) + sum_k w_k G_a(x_k), C the Jacobian of the
equality rows (x_0 = x0, the dynamics of every interval, the pointwise rows) and E the active box
bounds of U, each written g(u) <= 0. The multipliers come from a sparse least-squares solve; the
test passes when the scaled residual |grad J + C' y + E' mu|_inf / max(1, |grad J|_inf) is at most
``tolerance`` and every bound multiplier is non-negative.

Why: a guess that is already a solution (a plant held at rest where it hangs, a warm start on the
answer) must cost no iteration; the LEOCP about it would return it, but only after a convex solve
per iteration, and the coarse start would first move it to a coarser grid and back.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..model.problem import Problem
from ..transcription.discrete_problem import Linearized
from ..transcription.leocp import DynamicsRows

FEASIBILITY = 1e-10  # the rows a stationary guess must meet, absolute (they are hard at convergence)
TOLERANCE = 1e-9  # the scaled stationarity residual


def _equality_jacobian(lin: Linearized, constraint_knots: list[int]) -> sp.csr_matrix:
    """C over z = (vec X, vec U): x_0 = x0, the dynamics' rows (the LEOCP's own, DynamicsRows), the
    pointwise rows'."""
    K, N = lin.X.shape
    m = lin.U.shape[1]
    n = K * N + (K - 1) * m
    dynamics, _ = DynamicsRows(K, N, m).rows(lin.dynamics, lin.X, lin.U)
    rows = [sp.eye(N, n), dynamics]
    for J, k in zip(lin.constraint_jacobians, constraint_knots):
        J = np.atleast_2d(J)
        rows.append(sp.csr_matrix(J) @ sp.eye(N, n, k=k * N))
    return sp.vstack(rows).tocsr()


def _at_bound(U: np.ndarray, bound: np.ndarray, sign: float) -> np.ndarray:
    """Where u is at a finite bound (sign +1: the upper, -1: the lower), to 1e-12 relative."""
    bound = np.broadcast_to(bound, U.shape)
    finite = np.isfinite(bound)
    b = np.where(finite, bound, 0.0)
    return finite & (sign * (U - b) >= -1e-12 * np.maximum(1.0, np.abs(b)))


def guess_is_stationary(problem: Problem, lin: Linearized) -> tuple[bool, str]:
    """Whether the trajectory linearised in ``lin`` is a KKT point of ``problem`` (the module's
    docstring), and why not, or its residual."""
    X, U = lin.X, lin.U
    K, N = X.shape
    m = U.shape[1]
    if float(np.max(np.abs(lin.dynamics.residual), initial=0.0)) > FEASIBILITY:
        return False, "its dynamics do not hold"
    if float(np.max(np.abs(X[0] - problem.x0))) > FEASIBILITY:
        return False, "it does not start at x0"
    if any(float(np.max(np.abs(g), initial=0.0)) > FEASIBILITY for g in lin.constraint_values):
        return False, "a pointwise row does not hold"
    if lin.penalty_values.size and float(np.max(lin.penalty_values)) >= 0.0:
        return False, "a penalised row is at or above its kink"
    between = lin.interval_values
    if between is not None and between.size and float(np.max(between)) >= 0.0:
        return False, "a penalised row between the knots is at or above its kink"
    cs = problem.system.control_set
    if cs.violation(U) > FEASIBILITY:
        return False, "its controls leave U"
    for ball in cs.balls:
        if np.any(np.linalg.norm(U[:, list(ball.indices)], axis=1) >= ball.radius * (1.0 - 1e-12)):
            return False, "a ball of U is active"
    h, w = problem.steps, problem.knot_weights
    grad = np.zeros(K * N + (K - 1) * m)
    gx = grad[: K * N].reshape(K, N)
    gu = grad[K * N :].reshape(K - 1, m)
    gu += 2.0 * h[:, None] * (U @ problem.cost_R.T)
    gu += h[:, None] * lin.f0u[:-1]
    gx[:-1] += np.einsum("k,km,kmn->kn", h, U, lin.f0u_jac[:-1])
    gx += w[:, None] * lin.state_cost_grad
    C = _equality_jacobian(lin, problem.constraint_knots)
    # active box bounds, each a row of E with its sign: g(u) = u - upper <= 0 or lower - u <= 0
    idx_up, idx_lo = np.flatnonzero(_at_bound(U, cs.upper, 1.0)), np.flatnonzero(_at_bound(U, cs.lower, -1.0))
    nb = idx_up.size + idx_lo.size
    if nb:
        E = sp.csr_matrix(
            (
                np.concatenate([np.ones(idx_up.size), -np.ones(idx_lo.size)]),
                (np.arange(nb), K * N + np.concatenate([idx_up, idx_lo])),
            ),
            shape=(nb, grad.size),
        )
        C = sp.vstack([C, E]).tocsr()
    sol = spla.lsqr(C.T, -grad, atol=1e-15, btol=1e-15, iter_lim=20 * C.shape[0])[0]
    residual = float(np.max(np.abs(grad + C.T @ sol), initial=0.0)) / max(1.0, float(np.max(np.abs(grad))))
    if residual > TOLERANCE:
        return False, f"its stationarity residual is {residual:.1e}"
    if nb and float(np.min(sol[-nb:])) < -TOLERANCE * max(1.0, float(np.max(np.abs(sol)))):
        return False, "an active bound of U has a multiplier of the wrong sign"
    return True, f"the initial guess is already a KKT point (stationarity residual {residual:.1e})"
