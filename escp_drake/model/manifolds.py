"""Embeddings and small geometric helpers for the manifolds the built-in systems use.

The torus T^n is embedded in R^{2n} as interleaved pairs (cos q_i, sin q_i); the unit
quaternions S^3 as four plain coordinates (w, x, y, z), scalar first as in Drake's
``Quaternion``. None of these helpers is ever used to constrain or project an iterate:
they build start and goal points, straight-line initial guesses and error measures.
"""

from __future__ import annotations

import numpy as np


def torus_embed(angles: np.ndarray) -> np.ndarray:
    """Map joint angles (..., n) to the embedded torus (..., 2n) as (cos q_1, sin q_1, ...)."""
    angles = np.asarray(angles, dtype=float)
    out = np.empty(angles.shape[:-1] + (2 * angles.shape[-1],))
    out[..., 0::2] = np.cos(angles)
    out[..., 1::2] = np.sin(angles)
    return out


def torus_angles(x: np.ndarray) -> np.ndarray:
    """Inverse of :func:`torus_embed` on (and off) the torus: q_i = atan2(y_i, x_i)."""
    x = np.asarray(x, dtype=float)
    return np.arctan2(x[..., 1::2], x[..., 0::2])


def torus_residual(x: np.ndarray) -> np.ndarray:
    """E(x) = x_i^2 + y_i^2 - 1 for every circle factor."""
    x = np.asarray(x, dtype=float)
    return x[..., 0::2] ** 2 + x[..., 1::2] ** 2 - 1.0


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p * q of quaternions stored (w, x, y, z)."""
    pw, pv = p[0], np.asarray(p[1:4])
    qw, qv = q[0], np.asarray(q[1:4])
    w = pw * qw - pv @ qv
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([[w], v])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2.0)], np.sin(angle / 2.0) * axis])


def quat_omega(w: np.ndarray) -> np.ndarray:
    """The 4x4 matrix Omega(w) with q' = 0.5 Omega(w) q = 0.5 q * (0, w) (body rates).

    Omega(w) is skew-symmetric, so q' is tangent to S^3 for every w: the flow keeps
    |q| = 1 without that ever being imposed.
    """
    wx, wy, wz = w
    return np.array(
        [
            [0.0, -wx, -wy, -wz],
            [wx, 0.0, wz, -wy],
            [wy, -wz, 0.0, wx],
            [wz, wy, -wx, 0.0],
        ],
        dtype=np.asarray(w).dtype if np.asarray(w).dtype == object else float,
    )


def quat_slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc, for each s in [0, 1].

    Returns an array (len(s), 4) of unit quaternions. The shorter arc is taken by
    flipping q1 when q0 . q1 < 0 (q and -q are the same attitude).
    """
    q0 = np.asarray(q0, dtype=float) / np.linalg.norm(q0)
    q1 = np.asarray(q1, dtype=float) / np.linalg.norm(q1)
    s = np.atleast_1d(np.asarray(s, dtype=float))
    d = float(q0 @ q1)
    if d < 0.0:
        q1, d = -q1, -d
    d = min(d, 1.0)
    theta = np.arccos(d)
    if theta < 1e-12:
        return np.tile(q0, (len(s), 1))
    a = np.sin((1.0 - s) * theta) / np.sin(theta)
    b = np.sin(s * theta) / np.sin(theta)
    out = a[:, None] * q0[None, :] + b[:, None] * q1[None, :]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def quat_angle_between(q0: np.ndarray, q1: np.ndarray) -> float:
    """Rotation angle (rad, in [0, pi]) between two attitudes, sign ambiguity included."""
    q0 = np.asarray(q0, dtype=float) / np.linalg.norm(q0)
    q1 = np.asarray(q1, dtype=float) / np.linalg.norm(q1)
    return float(2.0 * np.arccos(min(1.0, abs(float(q0 @ q1)))))


def quat_to_mrp(q: np.ndarray) -> np.ndarray:
    """Modified Rodrigues parameters sigma = q_v / (1 + q_w) of unit quaternions (..., 4) -> (..., 3):
    a chart of S^3 / +-1 everywhere except rotations by 2 pi (q_w = -1)."""
    q = np.asarray(q, dtype=float)
    return q[..., 1:] / (1.0 + q[..., :1])


def mrp_to_quat(s: np.ndarray) -> np.ndarray:
    """The unit quaternion ((1 - |s|^2), 2 s) / (1 + |s|^2) of MRPs (..., 3) -> (..., 4)."""
    s = np.asarray(s, dtype=float)
    n = np.sum(s * s, axis=-1, keepdims=True)
    return np.concatenate([1.0 - n, 2.0 * s], axis=-1) / (1.0 + n)
