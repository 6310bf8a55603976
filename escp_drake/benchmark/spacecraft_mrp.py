"""The free flyer in a chart: attitude as modified Rodrigues parameters, state (r, v, sigma, w) in R^12.

The usual Euclidean route, and the authors' own for their SE(3) free flyer: no manifold at
all, the attitude in local coordinates with the kinematics (Schaub and Junkins, for the
project's Hamilton, scalar-first quaternions with body rates, q' = 0.5 q * (0, w))

    sigma' = 1/4 B(sigma) w,    B(sigma) = (1 - sigma'sigma) I + 2 [sigma x] + 2 sigma sigma',

valid for every attitude except a turn by 2 pi from the chart's origin (|sigma| -> inf);
the benchmark's slews stay far from it. The rest is the free flyer of spacecraft.py.
"""

from __future__ import annotations

import numpy as np

from ..model.system import EmbeddedSystem, constant_input_matrix
from ..systems.attitude import _skew_batch, gyroscopic_weighted_hessian
from ..robots.spacecraft import ACCEL_MAX, ANG_ACCEL_MAX, INERTIA, MASS, flyer_inertia_and_controls


def mrp_rates(s: np.ndarray, w: np.ndarray) -> np.ndarray:
    """sigma' = 1/4 B(sigma) w over knots, (K, 3)."""
    return 0.25 * (
        (1.0 - np.sum(s * s, axis=1, keepdims=True)) * w
        + 2.0 * np.cross(s, w)
        + 2.0 * s * np.sum(s * w, axis=1, keepdims=True)
    )


def free_flyer_mrp(
    mass: float = MASS, inertia=INERTIA, accel_max: float = ACCEL_MAX, ang_accel_max: float = ANG_ACCEL_MAX
) -> EmbeddedSystem:
    J, Jinv, control_set = flyer_inertia_and_controls(mass, inertia, accel_max, ang_accel_max)
    eye = np.eye(3)

    def dynamics(x, u):
        v, s, w = x[3:6], x[6:9], x[9:12]
        ss = s @ s
        sdot = 0.25 * ((1.0 - ss) * w + 2.0 * np.cross(s, w) + 2.0 * s * (s @ w))
        return np.concatenate([v, np.asarray(u[:3]) / mass, sdot, Jinv @ (np.asarray(u[3:6]) - np.cross(w, J @ w))])

    def batch_dynamics(X, U):
        s, w = X[:, 6:9], X[:, 9:12]
        wdot = (U[:, 3:6] - np.cross(w, w @ J.T)) @ Jinv.T
        return np.concatenate([X[:, 3:6], U[:, :3] / mass, mrp_rates(s, w), wdot], axis=1)

    def batch_jacobian(X, U):
        K = X.shape[0]
        s, w = X[:, 6:9], X[:, 9:12]
        sw = np.sum(s * w, axis=1)[:, None, None]
        A = np.zeros((K, 12, 12))
        A[:, 0:3, 3:6] = eye
        # d sigma'/d sigma = 1/4 (-2 w sigma' - 2 [w x] + 2 (sigma'w) I + 2 sigma w')
        A[:, 6:9, 6:9] = 0.25 * (
            -2.0 * w[:, :, None] * s[:, None, :]
            - 2.0 * _skew_batch(w)
            + 2.0 * sw * eye
            + 2.0 * s[:, :, None] * w[:, None, :]
        )
        ss = np.sum(s * s, axis=1)[:, None, None]
        A[:, 6:9, 9:12] = 0.25 * ((1.0 - ss) * eye + 2.0 * _skew_batch(s) + 2.0 * s[:, :, None] * s[:, None, :])
        # d(w x Jw)/dw = [w]x J - [Jw]x
        A[:, 9:12, 9:12] = -np.einsum("ij,kjl->kil", Jinv, _skew_batch(w) @ J - _skew_batch(w @ J.T))
        B = np.zeros((K, 12, 6))
        B[:, 3:6, 0:3] = eye / mass
        B[:, 9:12, 3:6] = Jinv
        return A, B

    def batch_weighted_hessian(X, U, C):
        # c' sigma' = 1/4 ((1 - |s|^2) c.w + 2 c.(s x w) + 2 (c.s)(s.w)), c = C[:, 6:9]:
        #   d^2/ds^2  = 1/4 (-2 (c.w) I + 2 (c w' + w c'))
        #   d^2/ds dw = 1/4 (-2 s c' - 2 [c]x + 2 c s' + 2 (c.s) I)   (rows s, columns w)
        s, w, c = X[:, 6:9], X[:, 9:12], C[:, 6:9]
        cw = np.sum(c * w, axis=1)[:, None, None]
        cs = np.sum(c * s, axis=1)[:, None, None]
        W = np.zeros((X.shape[0], 12, 12))
        W[:, 6:9, 6:9] = 0.5 * (-cw * eye + c[:, :, None] * w[:, None, :] + w[:, :, None] * c[:, None, :])
        Wsw = 0.5 * (-s[:, :, None] * c[:, None, :] - _skew_batch(c) + c[:, :, None] * s[:, None, :] + cs * eye)
        W[:, 6:9, 9:12], W[:, 9:12, 6:9] = Wsw, np.transpose(Wsw, (0, 2, 1))
        W[:, 9:12, 9:12] = gyroscopic_weighted_hessian(C[:, 9:12], J, Jinv)
        return W, np.zeros((X.shape[0], 6, 12))

    return EmbeddedSystem(
        name="free flyer in MRP coordinates R^12",
        state_dim=12,
        control_dim=6,
        dynamics=dynamics,
        manifold_residual=lambda X: np.zeros(np.shape(X)[:-1] + (0,)),
        control_set=control_set,
        batch_dynamics=batch_dynamics,
        batch_jacobian=batch_jacobian,
        batch_input_matrix=constant_input_matrix(batch_jacobian, 12, 6),
        batch_weighted_hessian=batch_weighted_hessian,
    )


def to_mrp_states(X: np.ndarray) -> np.ndarray:
    """(r, v, q, w) knots (K, 13) -> (r, v, sigma, w) (K, 12), the quaternions' signs made continuous
    from q_w >= 0 at the first knot, so that the MRPs are continuous too."""
    from ..model.manifolds import quat_to_mrp

    q = np.array(X[:, 6:10], dtype=float)
    if q[0, 0] < 0:
        q[0] = -q[0]
    for k in range(1, q.shape[0]):
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.concatenate([X[:, 0:6], quat_to_mrp(q), X[:, 10:13]], axis=1)


def to_quaternion_states(Y: np.ndarray) -> np.ndarray:
    """(r, v, sigma, w) (K, 12) -> (r, v, q, w) (K, 13)."""
    from ..model.manifolds import mrp_to_quat

    return np.concatenate([Y[:, 0:6], mrp_to_quat(Y[:, 6:9]), Y[:, 9:12]], axis=1)
