"""A point mass in R^d: r' = v, v' = u / m. The manifold is all of R^{2d} (E is empty)."""

from __future__ import annotations

import numpy as np

from ..model.control_set import ControlSet
from ..model.system import EmbeddedSystem, constant_input_matrix


def double_integrator(dim: int = 3, mass: float = 1.0, force_limit: float = np.inf) -> EmbeddedSystem:
    if not np.isfinite(mass) or mass <= 0:
        raise ValueError(f"mass must be finite and > 0, got {mass!r}")
    d = int(dim)

    def dynamics(x, u):
        return np.concatenate([x[d:], np.asarray(u) / mass])

    def batch_dynamics(X, U):
        return np.concatenate([X[:, d:], U / mass], axis=1)

    A = np.zeros((2 * d, 2 * d))
    A[:d, d:] = np.eye(d)
    B = np.zeros((2 * d, d))
    B[d:, :] = np.eye(d) / mass

    def batch_jacobian(X, U):
        K = X.shape[0]
        return np.broadcast_to(A, (K, 2 * d, 2 * d)).copy(), np.broadcast_to(B, (K, 2 * d, d)).copy()

    controls = (
        ControlSet(dim=d) if not np.isfinite(force_limit) else ControlSet(dim=d, balls=[(tuple(range(d)), force_limit)])
    )
    return EmbeddedSystem(
        name=f"double integrator R^{d}",
        state_dim=2 * d,
        control_dim=d,
        dynamics=dynamics,
        manifold_residual=lambda X: np.zeros(np.shape(X)[:-1] + (0,)),
        control_set=controls,
        batch_dynamics=batch_dynamics,
        batch_jacobian=batch_jacobian,
        batch_input_matrix=constant_input_matrix(batch_jacobian, 2 * d, d),
    )
