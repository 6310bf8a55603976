"""Discrete dynamics with the control held over each interval, and their joint linearisation.

Residual of interval k (h_k = t_{k+1} - t_k), for the two schemes:

- implicit midpoint:  r_k = x_{k+1} - x_k - h_k F((x_k + x_{k+1}) / 2, u_k)
- trapezoidal (ZOH):  r_k = x_{k+1} - x_k - h_k/2 (F(x_k, u_k) + F(x_{k+1}, u_k))

The LEOCP enforces the first-order expansion of r_k around the previous iterate, jointly in
(x_k, x_{k+1}, u_k): the discrete counterpart of (ref:AffineDynamics_k). For a control-affine
F the expansion in u is exact, so this is the paper's linearisation.

Why the midpoint rule is the default: if the flow keeps a quadratic Q(x) = x' S x (S
symmetric, x' S F(x, u) = 0 for every u, as circles and unit quaternions), the midpoint
step keeps it exactly, since Q(x_{k+1}) - Q(x_k) = (x_{k+1} - x_k)' S (x_{k+1} + x_k)
= 2 h F(x_m, u)' S x_m = 0. Measured on the attitude test: 1e-15 against the
trapezoidal rule's h^2 |w|^2 / 16 drift (tests/test_attitude.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .system import EmbeddedSystem


@dataclass
class Linearization:
    """r_k(x_k, x_{k+1}, u_k) ~ r_k + Jx0_k dx_k + Jx1_k dx_{k+1} + Ju_k du_k, for every interval."""

    residual: np.ndarray  # (K-1, N)
    jac_x0: np.ndarray  # (K-1, N, N)
    jac_x1: np.ndarray  # (K-1, N, N)
    jac_u: np.ndarray  # (K-1, N, m)


def residual(system: EmbeddedSystem, scheme: str, X: np.ndarray, U: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The nonlinear discrete dynamics residual r_k for every interval, (K-1, N)."""
    dX = X[1:] - X[:-1]
    if scheme == "midpoint":
        return dX - h[:, None] * system.f(0.5 * (X[:-1] + X[1:]), U)
    return dX - 0.5 * h[:, None] * (system.f(X[:-1], U) + system.f(X[1:], U))


def linearize(system: EmbeddedSystem, scheme: str, X: np.ndarray, U: np.ndarray, h: np.ndarray) -> Linearization:
    """Residuals and their Jacobians at (X, U)."""
    N = system.state_dim
    eye = np.eye(N)[None, :, :]
    hh = h[:, None, None]
    dX = X[1:] - X[:-1]
    if scheme == "midpoint":
        F, A, B = system.f_and_jacobians(0.5 * (X[:-1] + X[1:]), U)
        r = dX - h[:, None] * F
        return Linearization(r, -eye - 0.5 * hh * A, eye - 0.5 * hh * A, -hh * B)
    F0, A0, B0 = system.f_and_jacobians(X[:-1], U)
    F1, A1, B1 = system.f_and_jacobians(X[1:], U)
    r = dX - 0.5 * h[:, None] * (F0 + F1)
    return Linearization(r, -eye - 0.5 * hh * A0, eye - 0.5 * hh * A1, -0.5 * hh * (B0 + B1))
