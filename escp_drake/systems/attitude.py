"""A rigid body's attitude on S^3 x R^3 inside R^7 (the rotational half of the paper's (Ex)).

State (q, w): q a quaternion (w, x, y, z) as four plain coordinates, never normalised;
w the body angular velocity. q' = 0.5 Omega(w) q, w' = J^-1 (u - w x J w), u the torque.
Omega(w) is skew, so |q| is kept by the flow (and exactly by the midpoint rule).
"""

from __future__ import annotations

import numpy as np

from ..model.control_set import Ball, ControlSet
from ..model.manifolds import quat_omega
from ..model.system import EmbeddedSystem, constant_input_matrix


def inertia_matrix(inertia: np.ndarray | float) -> np.ndarray:
    J = (
        np.diag(np.broadcast_to(np.asarray(inertia, dtype=float), (3,)))
        if np.ndim(inertia) <= 1
        else np.asarray(inertia, dtype=float)
    )
    if J.shape != (3, 3) or np.linalg.eigvalsh(0.5 * (J + J.T)).min() <= 0:
        raise ValueError(f"inertia must be a positive-definite 3x3 matrix (or its diagonal), got {inertia!r}")
    return J


def rigid_body_attitude(inertia: np.ndarray | float = 0.1083, torque_limit: float = np.inf) -> EmbeddedSystem:
    J = inertia_matrix(inertia)
    Jinv = np.linalg.inv(J)

    def dynamics(x, u):
        q, w = x[:4], x[4:7]
        qdot = 0.5 * quat_omega(w) @ q
        wdot = Jinv @ (np.asarray(u) - np.cross(w, J @ w))
        return np.concatenate([qdot, wdot])

    def batch_dynamics(X, U):
        return attitude_rates(X[:, :4], X[:, 4:7], U, J, Jinv)

    def batch_jacobian(X, U):
        A = attitude_jacobian(X[:, :4], X[:, 4:7], J, Jinv)
        B = np.zeros((X.shape[0], 7, 3))
        B[:, 4:, :] = Jinv
        return A, B

    def batch_weighted_hessian(X, U, C):
        return attitude_weighted_hessian(C[:, :4], C[:, 4:7], J, Jinv), np.zeros((X.shape[0], 3, 7))

    controls = (
        ControlSet(dim=3) if not np.isfinite(torque_limit) else ControlSet(dim=3, balls=[Ball((0, 1, 2), torque_limit)])
    )
    return EmbeddedSystem(
        name="rigid-body attitude S^3 x R^3",
        state_dim=7,
        control_dim=3,
        dynamics=dynamics,
        manifold_residual=lambda X: np.sum(np.asarray(X)[..., :4] ** 2, axis=-1, keepdims=True) - 1.0,
        unit_norm_groups=[[0, 1, 2, 3]],
        control_set=controls,
        batch_dynamics=batch_dynamics,
        batch_jacobian=batch_jacobian,
        batch_input_matrix=constant_input_matrix(batch_jacobian, 7, 3),
        batch_weighted_hessian=batch_weighted_hessian,
    )


def attitude_rates(q: np.ndarray, w: np.ndarray, tau: np.ndarray, J: np.ndarray, Jinv: np.ndarray) -> np.ndarray:
    """(q', w') over knots: q' = 0.5 Omega(w) q, w' = J^-1 (tau - w x J w); (K, 7)."""
    qdot = 0.5 * np.einsum("kij,kj->ki", _omega_batch(w), q)
    wdot = (tau - np.cross(w, w @ J.T)) @ Jinv.T
    return np.concatenate([qdot, wdot], axis=1)


def attitude_jacobian(q: np.ndarray, w: np.ndarray, J: np.ndarray, Jinv: np.ndarray) -> np.ndarray:
    """d(q', w')/d(q, w) over knots, (K, 7, 7)."""
    K = q.shape[0]
    A = np.zeros((K, 7, 7))
    A[:, :4, :4] = 0.5 * _omega_batch(w)
    # d(Omega(w) q)/dw: column j is Omega(e_j) q
    A[:, :4, 4:7] = np.einsum("jab,kb->kaj", _HALF_OMEGA_E, q)
    # d(w x Jw)/dw = [w]x J - [Jw]x
    A[:, 4:, 4:] = -np.einsum("ij,kjl->kil", Jinv, _skew_batch(w) @ J - _skew_batch(w @ J.T))
    return A


def attitude_weighted_hessian(cq: np.ndarray, cw: np.ndarray, J: np.ndarray, Jinv: np.ndarray) -> np.ndarray:
    """d^2 (c_q' q' + c_w' w') / d(q, w)^2 over knots, (K, 7, 7): constant in the state, since
    q' is bilinear in (q, w) and w' quadratic in w (the torque enters linearly, d^2 / du dx = 0).

        d^2 / dq_b dw_j = 1/2 (c_q' Omega(e_j))_b,   d^2 / dw^2 = [d]x J - J [d]x  with d = J^-T c_w,

    the second from d' (w x J w), whose Hessian is -([d]x J - J [d]x).
    """
    K = cq.shape[0]
    W = np.zeros((K, 7, 7))
    Wqw = np.einsum("ka,jab->kbj", cq, _HALF_OMEGA_E)
    W[:, :4, 4:], W[:, 4:, :4] = Wqw, np.transpose(Wqw, (0, 2, 1))
    W[:, 4:, 4:] = gyroscopic_weighted_hessian(cw, J, Jinv)
    return W


def gyroscopic_weighted_hessian(cw: np.ndarray, J: np.ndarray, Jinv: np.ndarray) -> np.ndarray:
    """d^2 (c_w' J^-1 (tau - w x J w)) / dw^2 = [d]x J - J [d]x, d = J^-T c_w, over knots (K, 3, 3)."""
    S = _skew_batch(cw @ Jinv)  # the rows of c_w Jinv are the d_k
    return S @ J - J @ S


_HALF_OMEGA_E = 0.5 * np.stack([quat_omega(e) for e in np.eye(3)])


def _skew_batch(v: np.ndarray) -> np.ndarray:
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def _omega_batch(w: np.ndarray) -> np.ndarray:
    O = np.zeros(w.shape[:-1] + (4, 4))
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    O[..., 0, 1], O[..., 0, 2], O[..., 0, 3] = -wx, -wy, -wz
    O[..., 1, 0], O[..., 1, 2], O[..., 1, 3] = wx, wz, -wy
    O[..., 2, 0], O[..., 2, 1], O[..., 2, 3] = wy, -wz, wx
    O[..., 3, 0], O[..., 3, 1], O[..., 3, 2] = wz, wy, -wx
    return O
