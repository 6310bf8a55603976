"""The running cost of (ref:CostRN): ||u||_R^2 + u . F0u(x) + G_a(x) (+ omega G_b(x), see penalty.py).

Discretisation: the control is held over each interval, so the control terms are
h_k (u_k' R u_k + u_k . F0u(x_k)); the state term uses trapezoidal weights on the knots.
In the LEOCP (ref:Cost_k) the quadratic term is kept exactly and the other terms are
linearised; the bilinear u . F0u(x) is linearised jointly in (x, u), which keeps the
subproblem convex (the paper linearises only in x, which leaves a bilinear term).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .autodiff import jacobian_x


@dataclass
class Cost:
    """Running cost weights and terms.

    Args:
        R: positive-definite (m, m) weight of ||u||_R^2 (identity when None).
        control_linear: F0u(x) -> (m,), the coefficient of the term u . F0u(x); optional.
        state_cost: G_a(x) -> scalar (float and AutoDiffXd); optional.
    """

    R: Optional[np.ndarray] = None
    control_linear: Optional[Callable[[np.ndarray], np.ndarray]] = None
    state_cost: Optional[Callable[[np.ndarray], object]] = None

    def resolved_R(self, m: int) -> np.ndarray:
        if self.R is None:
            return np.eye(m)
        R = np.atleast_2d(np.asarray(self.R, dtype=float))
        if R.shape != (m, m):
            raise ValueError(f"cost.R must have shape ({m}, {m}), got {R.shape}")
        if not np.isfinite(R).all():
            raise ValueError("cost.R contains NaN or inf")
        if not np.allclose(R, R.T) or np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 0.0:
            raise ValueError(
                f"cost.R must be symmetric positive definite, got eigenvalues {np.linalg.eigvalsh(0.5 * (R + R.T))}"
            )
        return R

    def state_terms(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G_a at each knot (K,) and its gradient (K, N)."""
        K, N = X.shape
        if self.state_cost is None:
            return np.zeros(K), np.zeros((K, N))
        vals = np.empty(K)
        grads = np.empty((K, N))
        for k in range(K):
            v, g = jacobian_x(lambda x: np.atleast_1d(self.state_cost(x)), X[k], "cost.state_cost")
            vals[k], grads[k] = v[0], g[0]
        return vals, grads

    def control_linear_terms(self, X: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
        """F0u at each knot (K, m) and its Jacobian (K, m, N)."""
        K, N = X.shape
        if self.control_linear is None:
            return np.zeros((K, m)), np.zeros((K, m, N))
        vals = np.empty((K, m))
        jac = np.empty((K, m, N))
        for k in range(K):
            vals[k], jac[k] = jacobian_x(self.control_linear, X[k], "cost.control_linear")
        return vals, jac


HOLDS = ("zoh", "foh")


def control_energy(steps: np.ndarray, controls: np.ndarray, R: np.ndarray, hold: str = "zoh") -> float:
    """The integral of u(t)' R u(t) over the horizon for an input held the way ``hold`` says.

    "zoh": u_k (K-1 rows) held over [t_k, t_{k+1}], the integral sum_k h_k u_k' R u_k, escp's own
    control term; "foh": u linear between knot values u_k (K rows), whose exact integral is
    sum_k h_k (a' R a + a' R b + b' R b) / 3 with a = u_k, b = u_{k+1}. The one cost functional for
    every method's input, so that a collocation method's cost compares with escp's.
    """
    U, h = np.asarray(controls, dtype=float), np.asarray(steps, dtype=float)
    if hold == "zoh":
        return float(np.einsum("k,ki,ij,kj->", h, U, R, U))
    if hold == "foh":
        a, b = U[:-1], U[1:]
        quad = np.einsum("ki,ij,kj->k", a, R, a) + np.einsum("ki,ij,kj->k", a, R, b) + np.einsum("ki,ij,kj->k", b, R, b)
        return float(np.dot(h, quad) / 3.0)
    raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")


def interval_means(controls: np.ndarray, hold: str = "zoh") -> np.ndarray:
    """The mean input over each interval, (K-1, m): the held values themselves, or the knot values'
    midpoints of a first-order hold."""
    U = np.asarray(controls, dtype=float)
    if hold == "zoh":
        return U
    if hold == "foh":
        return 0.5 * (U[:-1] + U[1:])
    raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
