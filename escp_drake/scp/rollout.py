"""An FDDP-style nonlinear rollout of the LEOCP's answer under its linear feedback.

The LEOCP's answer (X_c, U_c) satisfies the dynamics only as linearised: its states carry a new
residual, second order in the step. Crocoddyl's FDDP instead takes the step's controls through the
nonlinear dynamics, with the Riccati sweep's feedback holding the states near the planned ones:

    x~_0 = x0,   u~_k = proj_U(u_c,k + K_k (x~_k - x_c,k)),   r_k(x~_k, x~_{k+1}, u~_k) = 0,

so the candidate is dynamically feasible (its residual is the transition map's solve, not the
linearisation's error), and the manifold is kept by the discrete map itself. The gains K_k come
from a Riccati sweep on the LEOCP's linear model about the iterate, x_{k+1} = A_k x_k + B_k u_k with
A_k = -(dr/dx_{k+1})^-1 dr/dx_k, B_k = -(dr/dx_{k+1})^-1 dr/du_k: stage cost 1/2 u' (2 h_k R) u and
the pointwise rows as a terminal (or waypoint) weight GOAL_WEIGHT |G dx|^2 relative to the cost, the
minimum-effort feedback that brings a deviation back to the goal rows. The goal rows are then
not met exactly by the rollout; the next LEOCP holds them hard, as FDDP closes its gaps over
iterations. Why: on an unstable plant (a swing-up) a LEOCP's answer followed open loop diverges,
and its own states carry a residual that a merit weighs heavily; the rollout has none.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from ..model.problem import Problem
from ..transcription import discretization
from ..transcription.condensed_curvature import transition_jacobians
from ..transcription.discretization import Linearization

GOAL_WEIGHT = 1e6  # the pointwise rows' weight in the sweep, relative to the largest 2 h R
NEWTON_STEPS = 8  # per interval, on r(x_k, x_{k+1}, u_k) = 0 for x_{k+1}
NEWTON_TOLERANCE = 1e-13


def feedback_gains(lin: Linearization, problem: Problem, rows: list) -> np.ndarray:
    """K (K-1, m, N) of the Riccati sweep (the module's docstring); ``rows``: (knot, G) of the
    pointwise rows."""
    A, B, _ = transition_jacobians(lin)
    K1, N, m = B.shape[0], B.shape[1], B.shape[2]
    R = 2.0 * problem.steps[:, None, None] * problem.cost_R[None]
    weight = GOAL_WEIGHT * max(1.0, float(np.max(np.abs(R))))
    Q = np.zeros((K1 + 1, N, N))
    for knot, G in rows:
        Q[knot] += weight * G.T @ G
    P = Q[-1]
    gains = np.zeros((K1, m, N))
    for k in range(K1 - 1, -1, -1):
        BP = B[k].T @ P
        Quu = R[k] + BP @ B[k]
        Qux = BP @ A[k]
        gains[k] = -np.linalg.solve(Quu, Qux)
        P = A[k].T @ P @ A[k] + Qux.T @ gains[k] + Q[k]
        P = 0.5 * (P + P.T)
    return gains


def rollout(
    problem: Problem, Xc: np.ndarray, Uc: np.ndarray, gains: np.ndarray
) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """(X~, U~), the rollout of (Xc, Uc) under ``gains``; None where a transition cannot be solved
    (the stage equations diverge, or Newton's method on an implicit step does not converge)."""
    system, h = problem.system, problem.steps
    K, N = Xc.shape
    X = np.empty_like(Xc)
    U = np.empty_like(Uc)
    X[0] = problem.x0
    explicit = problem.discretization == "gauss2" and system.gauss2_residual is None
    for k in range(K - 1):
        U[k] = problem.system.control_set.project(Uc[k] + gains[k] @ (X[k] - Xc[k]))[0]
        if explicit:  # the Gauss step's map is explicit once its stages are solved: x_{k+1} = Phi^s(x_k, u_k)
            try:
                x1 = discretization.gauss2_flow(system, X[k : k + 1], U[k : k + 1], h[k : k + 1], problem.substeps)[0]
            except discretization.StageEquationsDiverged:
                return None
            if not np.isfinite(x1).all():
                return None
            X[k + 1] = x1[0]
            continue
        x1 = Xc[k + 1] + (X[k] - Xc[k])  # the plan's step from where the rollout is
        for _ in range(NEWTON_STEPS):
            try:
                lin = discretization.linearize(
                    system, problem.discretization, np.stack([X[k], x1]), U[k : k + 1], h[k : k + 1], problem.substeps
                )
            except discretization.StageEquationsDiverged:
                return None
            r = lin.residual[0]
            if not np.isfinite(r).all():
                return None
            if float(np.max(np.abs(r))) <= NEWTON_TOLERANCE * max(1.0, float(np.max(np.abs(x1)))):
                break
            x1 = x1 - np.linalg.solve(lin.jac_x1[0], r)
        else:
            return None
        X[k + 1] = x1
    return X, U
