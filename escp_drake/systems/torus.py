"""Kinematic joints on the torus T^n inside R^{2n} (the paper's arm, ref:dynManip).

State (x_1, y_1, ..., x_n, y_n) = (cos q_1, sin q_1, ...); control u the joint velocities;
x_i' = -y_i u_i, y_i' = x_i u_i. Each circle x_i^2 + y_i^2 = 1 is kept by the flow.
"""

from __future__ import annotations

import numpy as np

from ..model.control_set import ControlSet
from ..model.manifolds import torus_residual
from ..model.system import EmbeddedSystem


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

    def gauss2_residual(X0, X1, U, h):
        """The Gauss step in the midpoint rule's form: r = x1 - x0 - t S (x0 + x1) per joint, with
        t = tan(theta / 2) of the step's turn (:func:`gauss2_half_tangent`)."""
        K = X0.shape[0]
        t, dt = gauss2_half_tangent(h[:, None] * U)[:2]
        mx, my = X0[:, 0::2] + X1[:, 0::2], X0[:, 1::2] + X1[:, 1::2]
        r = X1 - X0
        r[:, 0::2] += t * my  # -t S m = (t m_y, -t m_x)
        r[:, 1::2] -= t * mx
        J0, J1 = np.zeros((K, 2 * n, 2 * n)), np.zeros((K, 2 * n, 2 * n))
        for J, sign in ((J0, -1.0), (J1, 1.0)):  # dr/dx0 = -I - t S, dr/dx1 = I - t S
            J[:, 2 * i, 2 * i] = J[:, 2 * i + 1, 2 * i + 1] = sign
            J[:, 2 * i, 2 * i + 1], J[:, 2 * i + 1, 2 * i] = t, -t
        Ju = np.zeros((K, 2 * n, n))
        w = dt * h[:, None]
        Ju[:, 2 * i, i], Ju[:, 2 * i + 1, i] = w * my, -w * mx
        return r, J0, J1, Ju

    def gauss2_residual_hessian(X0, X1, U, h, C):
        # c' r = c'(x1 - x0) - t(u) c' S m: d^2/du dx0 = d^2/du dx1 = t' S c (S' = -S) and
        # d^2/du^2 = -t'' c' S m; linear in (x0, x1)
        K = X0.shape[0]
        _, dt, d2t = gauss2_half_tangent(h[:, None] * U)
        d1, d2 = dt * h[:, None], d2t * h[:, None] ** 2
        mx, my = X0[:, 0::2] + X1[:, 0::2], X0[:, 1::2] + X1[:, 1::2]
        cx, cy = C[:, 0::2], C[:, 1::2]
        H = np.zeros((K, 5 * n, 5 * n))  # (x0, x1, u)
        u = 4 * n + i
        for off in (0, 2 * n):
            H[:, u, off + 2 * i], H[:, u, off + 2 * i + 1] = -d1 * cy, d1 * cx  # t' S c = t' (-c_y, c_x)
            H[:, off + 2 * i, u], H[:, off + 2 * i + 1, u] = -d1 * cy, d1 * cx
        H[:, u, u] = -d2 * (-cx * my + cy * mx)
        return H

    return EmbeddedSystem(
        name=name or f"torus T^{n}",
        state_dim=2 * n,
        control_dim=n,
        dynamics=dynamics,
        manifold_residual=torus_residual,
        control_set=ControlSet(dim=n, lower=-lim, upper=lim),
        unit_norm_groups=[[2 * i, 2 * i + 1] for i in range(n)],
        batch_dynamics=batch_dynamics,
        batch_jacobian=batch_jacobian,
        batch_input_matrix=batch_input_matrix,
        batch_weighted_hessian=batch_weighted_hessian,
        gauss2_residual=gauss2_residual,
        gauss2_residual_hessian=gauss2_residual_hessian,
    )


def gauss2_half_tangent(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t = tan(theta / 2) for the turn theta of the two-stage Gauss step of x' = (u / h) S x over
    one step of phi = h u, and its first two derivatives in phi:

        t = (phi / 2) / (1 - phi^2 / 12),    theta = 2 atan(t) = h u + (h u)^5 / 720 + ...

    The step's stability function at phi S (S^2 = -I) is (a + b S) / (a - b S), a = 1 - phi^2 / 12,
    b = phi / 2, the Cayley transform of t S with t = b / a: the Gauss step is the midpoint rule
    at the control 2 t / h. In that form (x1 - x0 = t S (x0 + x1)) the radius is kept to rounding
    as in the midpoint rule, since m' S m = 0 exactly in floating point: the explicit rotation
    x1 = R x0 drifted it by 1.5e-15 over the arm's 119 steps. (1 - phi^2 / 12 = 0 is a turn by pi
    in one step, far beyond the arm's 0.25 s steps.)
    """
    a = 1.0 - phi**2 / 12.0
    num = 0.5 + phi**2 / 24.0  # d(phi / 2) / dphi a - (phi / 2) da / dphi
    dt = num / a**2
    d2t = (phi / 12.0 * a**2 + num * phi / 3.0 * a) / a**4
    return 0.5 * phi / a, dt, d2t
