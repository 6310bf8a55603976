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

    def gauss2_step(X, U, h):
        """Each joint turned by theta(h u) (:func:`gauss2_angle`): the Gauss step of the rotation
        field, whose stability function is the (2, 2) Pade approximant of exp."""
        K = X.shape[0]
        th, dth = gauss2_angle(h[:, None] * U)[:2]
        c, s = np.cos(th), np.sin(th)
        X1 = np.empty(X.shape)
        X1[:, 0::2] = c * X[:, 0::2] - s * X[:, 1::2]
        X1[:, 1::2] = s * X[:, 0::2] + c * X[:, 1::2]
        Jx = np.zeros((K, 2 * n, 2 * n))
        Jx[:, 2 * i, 2 * i], Jx[:, 2 * i, 2 * i + 1] = c, -s
        Jx[:, 2 * i + 1, 2 * i], Jx[:, 2 * i + 1, 2 * i + 1] = s, c
        Ju = np.zeros((K, 2 * n, n))
        w = dth * h[:, None]  # d theta / du
        Ju[:, 2 * i, i], Ju[:, 2 * i + 1, i] = -w * X1[:, 1::2], w * X1[:, 0::2]
        return X1, Jx, Ju

    def gauss2_step_hessian(X, U, h, C):
        # c' x_{k+1}: linear in x; d/du_i = theta_i' c_i' S x1_i with S the quarter turn, so
        # d^2/du_i dx = theta_i' (S Rot)' c_i and d^2/du_i^2 = theta_i'' c_i' S x1_i - theta_i'^2 c_i' x1_i
        K = X.shape[0]
        hu = h[:, None] * U
        th, dth, d2th = gauss2_angle(hu)
        d1, d2 = dth * h[:, None], d2th * h[:, None] ** 2
        c, s = np.cos(th), np.sin(th)
        X1 = np.empty(X.shape)
        X1[:, 0::2] = c * X[:, 0::2] - s * X[:, 1::2]
        X1[:, 1::2] = s * X[:, 0::2] + c * X[:, 1::2]
        cx, cy = C[:, 0::2], C[:, 1::2]
        # S Rot = [[-s, -c], [c, -s]]; its transpose times (cx, cy)
        Wux = np.zeros((K, n, 2 * n))
        Wux[:, i, 2 * i] = d1 * (-s * cx + c * cy)
        Wux[:, i, 2 * i + 1] = d1 * (-c * cx - s * cy)
        Wuu = np.zeros((K, n, n))
        Wuu[:, i, i] = d2 * (-cx * X1[:, 1::2] + cy * X1[:, 0::2]) - d1**2 * (cx * X1[:, 0::2] + cy * X1[:, 1::2])
        return np.zeros((K, 2 * n, 2 * n)), Wux, Wuu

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
        gauss2_step=gauss2_step,
        gauss2_step_hessian=gauss2_step_hessian,
    )


def gauss2_angle(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The angle theta the two-stage Gauss step turns a circle by under x' = (u/h) S x for one step
    of phi = h u, and its first two derivatives in phi:

        theta = 2 atan2(phi / 2, 1 - phi^2 / 12)     (h u + (h u)^5 / 720 + ...)

    since the step's stability function at phi S (S^2 = -I) is (a + b S) / (a - b S) with
    a = 1 - phi^2 / 12, b = phi / 2: a rotation by twice the angle of a + i b.
    """
    a, b = 1.0 - phi**2 / 12.0, 0.5 * phi
    den = a**2 + b**2
    num = 0.5 + phi**2 / 24.0  # a b' - b a'
    dnum, dden = phi / 12.0, -phi / 3.0 * a + 0.5 * phi
    return 2.0 * np.arctan2(b, a), 2.0 * num / den, 2.0 * (dnum * den - num * dden) / den**2
