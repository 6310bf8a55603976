"""The Lagrangian's curvature on the controls alone: the reduced Hessian of the hard dynamics rows.

The LEOCP holds its linearised dynamics hard, r_k + Jx0_k dx_k + Jx1_k dx_{k+1} + Ju_k du_k = 0 with
dx_0 = x0 - x_0, so on its feasible set every state step is an affine function of the control
steps, dz = Z du + z_p (Z by a forward recursion over the knots, causal). There the curvature
1/2 dz' H dz of transcription/lagrangian_hessian.py is exactly

    1/2 du' (Z' H Z) du + du' Z' H z_p + constant,

a quadratic in the controls alone: the *reduced* Hessian, the one a minimum asks to be positive
definite. So the LEOCP can carry it as one quadratic cost on U, with no Finsler weight on the
dynamics rows (whose weights run past 1e4 on a swing-up, where the reduced Hessian is flat beside
the dynamics' curvature). The goal rows G dx_K + g = 0 remain, which the reduced Hessian need only
be definite on: rho |G dx_K + g|^2, zero on the feasible set, is added for rho in RHOS (times the
scale) until the cost's 2 h R plus the reduced curvature factor by Cholesky; else the eigenvalues
below EPS (times the scale) are raised to it (acados' PROJECT, on the reduced Hessian). Near a
strict minimum nothing is raised, and the LEOCP's step is the SQP step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.linalg import LinAlgError, cho_factor

from .discretization import Linearization

RHOS = (0.0, 1.0, 1e2, 1e4)  # the goal rows' weights tried, times the scale
EPS = 1e-8  # the least eigenvalue of the reduced Hessian (times the scale) after projection


@dataclass
class ReducedCurvature:
    """1/2 du' Q du + b' du over vec(U - U_ref) ((K-1) m), the curvature in the controls.

    ``rho`` the goal rows' weight used, ``delta`` the largest raise of an eigenvalue (0: none,
    the SQP step); ``hessian`` the interval blocks H it reduces and ``raise_matrix`` what the raise
    added (None: nothing), which the LEOCP's model of the merit reads (scp/merit.py)."""

    Q: np.ndarray
    b: np.ndarray
    rho: float
    delta: float
    hessian: np.ndarray
    raise_matrix: Optional[np.ndarray] = None


def transition_jacobians(lin: Linearization) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, c): the linearised dynamics r_k + Jx0 dx_k + Jx1 dx_{k+1} + Ju du_k = 0 solved for the
    next state, dx_{k+1} = A_k dx_k + B_k du_k + c_k."""
    inv = np.linalg.inv(lin.jac_x1)
    return -inv @ lin.jac_x0, -inv @ lin.jac_u, -np.einsum("kij,kj->ki", inv, lin.residual)


def state_sensitivities(lin: Linearization, e0: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(S (K, N, (K-1) m), p (K, N)): dx_k = S_k du + p_k on the linearised dynamics from dx_0 = e0."""
    K1, N, _ = lin.jac_x0.shape
    A, B, c = transition_jacobians(lin)
    S = np.zeros((K1 + 1, N, K1 * m))
    p = np.zeros((K1 + 1, N))
    p[0] = e0
    for k in range(K1):
        S[k + 1] = A[k] @ S[k]
        S[k + 1][:, k * m : (k + 1) * m] += B[k]
        p[k + 1] = A[k] @ p[k] + c[k]
    return S, p


def reduced_curvature(
    H: np.ndarray,
    lin: Linearization,
    e0: np.ndarray,
    cost_u: np.ndarray,
    goal_rows: list,
) -> Optional[ReducedCurvature]:
    """The module's reduced curvature of the interval blocks H (K-1, 2N + m, 2N + m, in the order
    (x_k, x_{k+1}, u_k)), convex with the cost's ``cost_u`` (the block-diagonal 2 h_k R,
    ((K-1) m)^2); ``goal_rows``: (knot, G, g) of the hard pointwise rows G dx + g = 0."""
    if not np.isfinite(H).all():
        return None
    K1, N = lin.jac_x0.shape[:2]
    m = lin.jac_u.shape[2]
    S, p = state_sensitivities(lin, e0, m)
    n = K1 * m
    # dz_k = T_k du + t_k over (x_k, x_{k+1}, u_k)
    T = np.zeros((K1, 2 * N + m, n))
    T[:, :N], T[:, N : 2 * N] = S[:-1], S[1:]
    for k in range(K1):
        T[k, 2 * N :, k * m : (k + 1) * m] = np.eye(m)
    t = np.concatenate([p[:-1], p[1:], np.zeros((K1, m))], axis=1)
    HT = H @ T
    raw = np.einsum("kai,kaj->ij", T, HT)
    raw = 0.5 * (raw + raw.T)
    raw_linear = np.einsum("kai,ka->i", HT, t)
    scale = max(1.0, float(np.max(np.abs(raw), initial=0.0)), float(np.max(np.abs(cost_u), initial=0.0)))
    C = [G @ S[k] for k, G, _ in goal_rows]
    d = [G @ p[k] + g for k, G, g in goal_rows]
    gram = sum((Ci.T @ Ci for Ci in C), np.zeros((n, n)))
    gram_linear = sum((Ci.T @ di for Ci, di in zip(C, d)), np.zeros(n))
    for rho in RHOS:
        r = rho * scale
        Q = raw + 2.0 * r * gram
        try:
            cho_factor(cost_u + Q, check_finite=False)
        except LinAlgError:
            continue
        return ReducedCurvature(Q, raw_linear + 2.0 * r * gram_linear, r, 0.0, H)
    r = RHOS[-1] * scale
    Q = raw + 2.0 * r * gram
    w, V = np.linalg.eigh(cost_u + Q)
    raised = np.maximum(w, EPS * scale)
    extra = (V * (raised - w)) @ V.T
    return ReducedCurvature(
        Q + 0.5 * (extra + extra.T), raw_linear + 2.0 * r * gram_linear, r, float(np.max(raised - w)), H, extra
    )
