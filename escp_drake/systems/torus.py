"""Kinematic joints on the torus T^n inside R^{2n} (the paper's arm, ref:dynManip).

State (x_1, y_1, ..., x_n, y_n) = (cos q_1, sin q_1, ...); control u the joint velocities;
x_i' = -y_i u_i, y_i' = x_i u_i. Each circle x_i^2 + y_i^2 = 1 is kept by the flow.
"""

from __future__ import annotations

import numpy as np

from ..control_set import ControlSet
from ..manifolds import torus_residual
from ..system import EmbeddedSystem


def torus_kinematics(n: int, velocity_limit: float | np.ndarray = np.inf, name: str | None = None) -> EmbeddedSystem:
    """n kinematic revolute joints with |u_i| <= velocity_limit."""
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    lim = np.broadcast_to(np.asarray(velocity_limit, dtype=float), (n,)).copy()

    def dynamics(x, u):
        out = np.empty(2 * n, dtype=np.result_type(x, u))
        out[0::2] = -x[1::2] * u
        out[1::2] = x[0::2] * u
        return out

    def batch_dynamics(X, U):
        out = np.empty(X.shape)
        out[:, 0::2] = -X[:, 1::2] * U
        out[:, 1::2] = X[:, 0::2] * U
        return out

    i = np.arange(n)

    def batch_jacobian(X, U):
        K = X.shape[0]
        A = np.zeros((K, 2 * n, 2 * n))
        B = np.zeros((K, 2 * n, n))
        A[:, 2 * i, 2 * i + 1] = -U
        A[:, 2 * i + 1, 2 * i] = U
        return A, batch_input_matrix(X)

    def batch_input_matrix(X):
        B = np.zeros((X.shape[0], 2 * n, n))
        B[:, 2 * i, i] = -X[:, 1::2]
        B[:, 2 * i + 1, i] = X[:, 0::2]
        return B

    def batch_weighted_hessian(X, U, C):
        # c'F = sum_i u_i (c_{x_i} (-y_i) + c_{y_i} x_i): linear in x for a given u
        K = X.shape[0]
        Wux = np.zeros((K, n, 2 * n))
        Wux[:, i, 2 * i] = C[:, 1::2]
        Wux[:, i, 2 * i + 1] = -C[:, 0::2]
        return np.zeros((K, 2 * n, 2 * n)), Wux

    return EmbeddedSystem(
        name=name or f"torus T^{n}",
        state_dim=2 * n,
        control_dim=n,
        dynamics=dynamics,
        manifold_residual=torus_residual,
        control_set=ControlSet(dim=n, lower=-lim, upper=lim),
        batch_dynamics=batch_dynamics,
        batch_jacobian=batch_jacobian,
        batch_input_matrix=batch_input_matrix,
        batch_weighted_hessian=batch_weighted_hessian,
    )
