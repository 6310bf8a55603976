"""The curvature a first-order LEOCP leaves out, and the least change that keeps the LEOCP convex.

The discrete problem's Lagrangian, with y_k = -(the LEOCP's dual of interval k's dynamics rows)
(transcription/duals.py; the KKT Newton finish's sign), is

    L = sum_k h_k u_k' R u_k + sum_k y_k' r_k(x_k, x_{k+1}, u_k) + (rows that are linear in z),

so its Hessian in z = (x, u) is the cost's 2 h_k R plus, per interval, the block
H_k = d^2 (y_k' r_k) / d(x_k, x_{k+1}, u_k)^2 (``discretization.dynamics_hessian``: the
transition map differentiated twice and weighted by the multipliers). A second-order LEOCP
minimises its linearised problem with 1/2 dz' H dz added: an SQP step, whose multipliers converge
to the problem's own and whose tail is Newton's.

Convex only where it must be. Clarabel needs the whole objective's Hessian P >= 0, while a
minimum needs only the *reduced* Hessian (on the null space of the hard rows A dz = b: initial
state, dynamics, pointwise rows) to be positive definite. Adding rho |A dz - b|^2 changes nothing
on the feasible set, so it leaves the LEOCP's minimiser and multipliers in place, and by Finsler's
lemma P + 2 rho A'A > 0 for rho large enough exactly when the reduced Hessian is > 0. So
``convexify`` tries rho in ``RHOS`` (times the Hessian's scale), and only where no rho makes the
banded Cholesky factorisation succeed (the reduced Hessian indefinite, far from a minimum) adds
delta I by IPOPT's schedule (first 1e-4 times the scale, x100 the first time, x8 after). Near a
strict minimum delta is 0: nothing is clipped, and the step is the SQP step.

Every matrix is held per interval in the order (x_k, x_{k+1}, u_k), the dynamics Hessian's; the
test of definiteness assembles them into one banded matrix in the order x_0, u_0, x_1, u_1, ...,
whose half-bandwidth is 2N + m - 1, and factors it with LAPACK's banded Cholesky
(``scipy.linalg.cholesky_banded``): O(K (2N + m)^3), a fraction of a linearisation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.linalg import LinAlgError, cholesky_banded

from .discretization import Linearization

RHOS = (1.0, 1e2, 1e4)  # Finsler weights tried, times the Hessian's scale
DELTA_FIRST, DELTA_FIRST_GROWTH, DELTA_GROWTH, DELTA_MAX = 1e-4, 100.0, 8.0, 1e12  # IPOPT's schedule, times the scale


@dataclass
class Convexified:
    """The curvature blocks the LEOCP gets, and what was done to make them convex.

    ``blocks`` (K-1, 2N + m, 2N + m) and ``linear`` (K-1, 2N + m) define, per interval,
    1/2 dz' Q_k dz + b_k' dz in dz = (x_k, x_{k+1}, u_k) - the reference's; ``rho`` is the Finsler
    weight used (0: the Hessian was convex as it was), ``delta`` the shift added (0: none, the
    step is the SQP step). ``hessian`` is the curvature without the Finsler term, H + delta I:
    the LEOCP's model of the Lagrangian, which the term does not change on its feasible set."""

    hessian: np.ndarray
    blocks: np.ndarray
    linear: np.ndarray
    rho: float
    delta: float


def _block_indices(K: int, N: int, m: int) -> np.ndarray:
    """Global indices (K-1, 2N + m) in the order x_0, u_0, x_1, u_1, ..., x_{K-1} of each interval's
    variables in the order (x_k, x_{k+1}, u_k)."""
    k = np.arange(K - 1)[:, None]
    s = N + m
    return np.concatenate([k * s + np.arange(N), (k + 1) * s + np.arange(N), k * s + N + np.arange(m)], axis=1)


class BandedTest:
    """Positive definiteness of a sum of interval blocks, by one banded Cholesky factorisation."""

    def __init__(self, K: int, N: int, m: int):
        self.n = K * N + (K - 1) * m
        self.band = 2 * N + m  # rows of the lower banded form (half-bandwidth + 1)
        idx = _block_indices(K, N, m)
        gi = np.broadcast_to(idx[:, :, None], (K - 1,) + (idx.shape[1],) * 2)
        gj = np.broadcast_to(idx[:, None, :], gi.shape)
        self.lower = gi >= gj  # the entries the lower banded form holds
        self.flat = ((gi - gj) * self.n + gj)[self.lower]  # into the (band, n) lower banded form

    def positive_definite(self, blocks: np.ndarray) -> bool:
        ab = np.bincount(self.flat, weights=blocks[self.lower], minlength=self.band * self.n)
        ab = ab.reshape(self.band, self.n)
        try:
            cholesky_banded(ab, lower=True, check_finite=False)
        except LinAlgError:
            return False
        return True


def hard_rows_gram(lin: Linearization, h: np.ndarray, R: np.ndarray, N: int, m: int):
    """Per interval: (2 h_k R on u_k, the cost's Hessian; J_k'J_k and J_k' r_k of the dynamics rows
    r_k + J_k dz = 0, J_k = [dr/dx_k, dr/dx_{k+1}, dr/du_k])."""
    J = np.concatenate([lin.jac_x0, lin.jac_x1, lin.jac_u], axis=2)  # (K-1, N, 2N + m)
    cost = np.zeros((J.shape[0], 2 * N + m, 2 * N + m))
    cost[:, 2 * N :, 2 * N :] = 2.0 * h[:, None, None] * R[None]
    return cost, np.einsum("kni,knj->kij", J, J), np.einsum("kni,kn->ki", J, lin.residual)


def point_rows(K: int, N: int, m: int, rows: list) -> tuple[np.ndarray, np.ndarray]:
    """The Gram matrices (K-1, 2N + m, 2N + m) and linear terms of hard rows C dx_k + c = 0 at knots
    (``rows``: (knot, C, c) each, the initial state and the pointwise constraints), each put in one
    interval's block: knot k < K-1 in interval k's x_k, the last knot in interval K-2's x_{k+1}."""
    G = np.zeros((K - 1, 2 * N + m, 2 * N + m))
    g = np.zeros((K - 1, 2 * N + m))
    for knot, C, c in rows:
        block, at = (knot, slice(0, N)) if knot < K - 1 else (K - 2, slice(N, 2 * N))
        G[block, at, at] += C.T @ C
        g[block, at] += C.T @ c
    return G, g


def convexify(
    H: np.ndarray,
    cost: np.ndarray,
    gram: np.ndarray,
    gram_linear: np.ndarray,
    test: BandedTest,
    N: int,
) -> Optional[Convexified]:
    """The least change (the module's docstring) that makes cost + H + 2 rho gram > 0, as blocks for
    the LEOCP (without ``cost``, which the LEOCP already has). None where even DELTA_MAX fails (a
    non-finite Hessian)."""
    if not np.isfinite(H).all():
        return None
    scale = max(1.0, float(np.max(np.abs(H), initial=0.0)))
    if test.positive_definite(cost + H):
        return Convexified(H, H, np.zeros(H.shape[:2]), 0.0, 0.0)
    for rho in RHOS:
        r = rho * scale
        if test.positive_definite(cost + H + 2.0 * r * gram):
            return Convexified(H, H + 2.0 * r * gram, 2.0 * r * gram_linear, r, 0.0)
    r = RHOS[-1] * scale
    base = H + 2.0 * r * gram
    eye = _spread_identity(H.shape[0], N, H.shape[1] - 2 * N)
    delta = DELTA_FIRST * scale
    growth = DELTA_FIRST_GROWTH
    while delta <= DELTA_MAX * scale:
        if test.positive_definite(cost + base + delta * eye):
            return Convexified(H + delta * eye, base + delta * eye, 2.0 * r * gram_linear, r, delta)
        delta *= growth
        growth = DELTA_GROWTH
    return None


def _spread_identity(K1: int, N: int, m: int) -> np.ndarray:
    """The identity over every variable, as interval blocks: x_k and u_k in interval k, and the last
    knot's state in the last interval."""
    eye = np.zeros((K1, 2 * N + m, 2 * N + m))
    d = np.arange(N)
    eye[:, d, d] = 1.0
    eye[:, 2 * N + np.arange(m), 2 * N + np.arange(m)] = 1.0
    eye[-1, N + d, N + d] = 1.0
    return eye
