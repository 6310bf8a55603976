"""The exact l1 merit of the second-order step, and its ratio of actual to predicted decrease.

With the LEOCP carrying the Lagrangian's curvature (transcription/lagrangian_hessian.py), its
answer is an SQP step, which far from a solution can overshoot: the nonlinear dynamics' error at
the candidate is no longer small beside the step. The step is judged as trust-region SQP judges
it (Nocedal and Wright, 18.5), on

    phi(z) = J(z) + omega G_b(z) + y' c(z) + nu |c(z)|_1,    c = (r_k, G^i),

J the true cost, G_b the penalties' integral, r and G^i the dynamics' and the pointwise rows'
residuals, y the candidate LEOCP's multipliers (the Lagrangian's sign, as for the curvature);
nu >= the largest multiplier makes it exact (its minimisers are the problem's). The LEOCP's model
of phi at its answer d is

    q(d) = J(z + d) + 1/2 sum_k dz_k' H_k dz_k + omega G_b,lin(z + d) + y' (-v) + nu |v|_1,

with H_k the curvature the LEOCP had and v its virtual controls (0 when its rows are hard). The
ratio (phi(z) - phi(z + d)) / (phi(z) - q(d)) near 1 says the model predicted the truth. Why the
term y' c: the new residual c(z + d) ~ 1/2 d' (d^2 c) d that the constraints' curvature leaves is
what the model's H accounts for; weighed by nu alone, it rejects full SQP steps near a solution
(the Maratos effect), weighed by y it cancels against the model's curvature.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

ACCEPT = 0.1  # ratios below: the step is rejected and the region shrinks
GROW = 0.75  # ratios above: the region may grow


def infeasibility(residual: np.ndarray, constraint_values: list) -> float:
    """sum_k |r_k|_1 + sum_i |G^i|_1."""
    return float(np.abs(residual).sum() + sum(float(np.abs(g).sum()) for g in constraint_values))


def lagrangian_term(y_dyn: np.ndarray, y_con: list, residual: np.ndarray, constraint_values: list) -> float:
    """y' r + sum_i y_i' G^i: the Lagrangian's share of the merit, with the candidate's multipliers."""
    return float(np.sum(y_dyn * residual) + sum(float(np.dot(y, g)) for y, g in zip(y_con, constraint_values)))


def l1_merit(cost: float, omega: float, penalty: float, infeasible: float, nu: float) -> float:
    """phi = J + omega G_b + nu * infeasibility."""
    return cost + omega * penalty + nu * infeasible


def curvature_value(blocks: np.ndarray, dz: np.ndarray) -> float:
    """1/2 sum_k dz_k' H_k dz_k, dz (K-1, 2N + m) in the order (x_k, x_{k+1}, u_k)."""
    return 0.5 * float(np.einsum("ki,kij,kj->", dz, blocks, dz))


def raise_value(raised: Optional[np.ndarray], dU: np.ndarray) -> float:
    """1/2 du' E du of what the reduced curvature's projection added (0 where nothing was)."""
    if raised is None:
        return 0.0
    du = dU.reshape(-1)
    return 0.5 * float(du @ raised @ du)


def interval_steps(dX: np.ndarray, dU: np.ndarray) -> np.ndarray:
    """The step per interval in the order (x_k, x_{k+1}, u_k), (K-1, 2N + m)."""
    return np.concatenate([dX[:-1], dX[1:], dU], axis=1)


def merit_ratio(actual: float, predicted: float, scale: float) -> float:
    """actual / predicted decrease; where the model predicts no decrease (rounding), 1 if the merit
    did not rise beyond rounding either, else -inf."""
    tiny = 1e-12 * max(1.0, abs(scale))
    if predicted <= tiny:
        return 1.0 if actual >= -tiny else -np.inf
    return actual / predicted


def multiplier_bound(*duals: Optional[object]) -> float:
    """The largest |multiplier| of the dynamics and pointwise rows over the given ``Duals``."""
    out = 0.0
    for d in duals:
        if d is None:
            continue
        out = max(out, float(np.max(np.abs(d.dynamics), initial=0.0)))
        for c in d.constraints:
            out = max(out, float(np.max(np.abs(c), initial=0.0)))
    return out
