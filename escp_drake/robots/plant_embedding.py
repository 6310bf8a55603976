"""The embedding of a MultibodyPlant's configuration space, chosen joint by joint.

Each joint's positions q_J map to embedded coordinates x_J, and its velocities v_J move them by
x_J' = G_J(x_J) v_J, a vector field linear in v_J (and, for every type here, in x_J too, so the
midpoint and Gauss steps keep each circle and each quaternion's norm exactly):

=====================  ==================================  ==================  =====================
joint (Drake type)     embedded coordinates x_J            manifold E(x) = 0   x_J' = G_J(x_J) v_J
=====================  ==================================  ==================  =====================
revolute               (cos q, sin q) in R^2               c^2 + s^2 - 1       S x_J v, S = [[0,-1],[1,0]]
prismatic              q in R                              (none)              v
quaternion_floating    Drake's (qw, qx, qy, qz, p) in R^7   |quat|^2 - 1        (1/2 (0, w) * quat, v_p)
planar                 (p_x, p_y, cos th, sin th) in R^4    c^2 + s^2 - 1       (v_x, v_y, S (c, s) w)
weld                   nothing                             (none)              (none)
=====================  ==================================  ==================  =====================

Here (0, w) * quat is the quaternion product with the angular velocity w of the floating body's
frame M in its parent F, expressed in F, which is Drake's convention for the floating joint's
velocities (w_FM, then v_FM, both in F). Other joint types (ball_rpy, universal, rpy_floating,
screw) are refused by name.

The map back to the plant's positions is q = atan2(s, c) for a circle and the identity otherwise;
its Jacobian dq/dx is what the signed-distance chain rule, the task-space rows and the
simulation use (robots/collision.py). Off the manifold it is the gradient of the angle the plant
sees, which keeps every row consistent with the embedding without imposing the manifold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SUPPORTED = ("revolute", "prismatic", "quaternion_floating", "planar", "weld")


@dataclass(frozen=True)
class JointBlock:
    """One joint's slice of the embedding: its type, name, and where its coordinates sit in x, q and v."""

    kind: str
    name: str
    x_start: int
    x_size: int
    q_start: int
    q_size: int
    v_start: int
    v_size: int


def circle_angle(c: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """atan2(s, c) and its gradient (d/dc, d/ds) = (-s, c) / (c^2 + s^2)."""
    r2 = c * c + s * s
    return np.arctan2(s, c), -s / r2, c / r2


class PlantEmbedding:
    """The embedding of ``plant``'s positions, joint by joint (the table above).

    ``position_dim`` is the embedded positions' dimension N_q; ``num_positions`` and
    ``num_velocities`` are the plant's. Every method works on many states at once: X (K, N_q),
    Q (K, nq), V (K, nv).
    """

    def __init__(self, plant):
        from pydrake.multibody.tree import JointIndex

        if not plant.is_finalized():
            raise ValueError("plant: the MultibodyPlant must be finalized before it is embedded")
        blocks, x = [], 0
        joints = [plant.get_joint(JointIndex(i)) for i in range(plant.num_joints())]
        for joint in sorted(joints, key=lambda j: j.position_start()):
            kind = joint.type_name()
            if kind not in SUPPORTED:
                raise ValueError(
                    f"plant joint {joint.name()!r} is of type {kind!r}, which has no embedding here; "
                    f"the supported types are {SUPPORTED}"
                )
            if kind == "weld":
                continue
            size = {"revolute": 2, "prismatic": 1, "quaternion_floating": 7, "planar": 4}[kind]
            blocks.append(
                JointBlock(
                    kind,
                    joint.name(),
                    x,
                    size,
                    joint.position_start(),
                    joint.num_positions(),
                    joint.velocity_start(),
                    joint.num_velocities(),
                )
            )
            x += size
        self.blocks: tuple[JointBlock, ...] = tuple(blocks)
        self.position_dim = x
        self.num_positions = plant.num_positions()
        self.num_velocities = plant.num_velocities()
        if sum(b.q_size for b in blocks) != self.num_positions:
            raise ValueError("plant: its joints do not cover its positions")
        # index arrays per kind, for vectorised maps
        rev = [b for b in blocks if b.kind == "revolute"]
        self._rev_x = np.array([b.x_start for b in rev], dtype=int)
        self._rev_q = np.array([b.q_start for b in rev], dtype=int)
        self._rev_v = np.array([b.v_start for b in rev], dtype=int)
        pri = [b for b in blocks if b.kind == "prismatic"]
        self._pri_x = np.array([b.x_start for b in pri], dtype=int)
        self._pri_q = np.array([b.q_start for b in pri], dtype=int)
        self._pri_v = np.array([b.v_start for b in pri], dtype=int)
        self._quat = [b for b in blocks if b.kind == "quaternion_floating"]
        self._planar = [b for b in blocks if b.kind == "planar"]

    @property
    def is_torus(self) -> bool:
        """Every joint revolute, in the order of the plant's positions: x is T^n's (cos q_1, sin q_1, ...)."""
        return bool(self.blocks) and all(
            b.kind == "revolute" and b.x_start == 2 * i and b.q_start == i and b.v_start == i
            for i, b in enumerate(self.blocks)
        )

    # -- positions --------------------------------------------------------------------------
    def embed(self, Q: np.ndarray) -> np.ndarray:
        """x(q) for each row of Q (K, nq) -> (K, N_q)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        X = np.zeros((Q.shape[0], self.position_dim))
        X[:, self._rev_x] = np.cos(Q[:, self._rev_q])
        X[:, self._rev_x + 1] = np.sin(Q[:, self._rev_q])
        X[:, self._pri_x] = Q[:, self._pri_q]
        for b in self._quat:
            quat = Q[:, b.q_start : b.q_start + 4]
            X[:, b.x_start : b.x_start + 4] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
            X[:, b.x_start + 4 : b.x_start + 7] = Q[:, b.q_start + 4 : b.q_start + 7]
        for b in self._planar:
            X[:, b.x_start : b.x_start + 2] = Q[:, b.q_start : b.q_start + 2]
            X[:, b.x_start + 2] = np.cos(Q[:, b.q_start + 2])
            X[:, b.x_start + 3] = np.sin(Q[:, b.q_start + 2])
        return X

    def positions(self, X: np.ndarray) -> np.ndarray:
        """q(x) for each row of X (K, N_q) -> (K, nq): the angles by atan2, the rest as they are."""
        X = np.atleast_2d(X)
        Q = np.zeros((X.shape[0], self.num_positions))
        Q[:, self._rev_q] = np.arctan2(X[:, self._rev_x + 1], X[:, self._rev_x])
        Q[:, self._pri_q] = X[:, self._pri_x]
        for b in self._quat:
            Q[:, b.q_start : b.q_start + 7] = X[:, b.x_start : b.x_start + 7]
        for b in self._planar:
            Q[:, b.q_start : b.q_start + 2] = X[:, b.x_start : b.x_start + 2]
            Q[:, b.q_start + 2] = np.arctan2(X[:, b.x_start + 3], X[:, b.x_start + 2])
        return Q

    def positions_jacobian(self, X: np.ndarray) -> np.ndarray:
        """dq/dx for each row of X: (K, nq, N_q)."""
        X = np.atleast_2d(X)
        K = X.shape[0]
        D = np.zeros((K, self.num_positions, self.position_dim))
        if self._rev_x.size:
            _, dc, ds = circle_angle(X[:, self._rev_x], X[:, self._rev_x + 1])
            D[:, self._rev_q, self._rev_x] = dc
            D[:, self._rev_q, self._rev_x + 1] = ds
        D[:, self._pri_q, self._pri_x] = 1.0
        for b in self._quat:
            i = np.arange(7)
            D[:, b.q_start + i, b.x_start + i] = 1.0
        for b in self._planar:
            D[:, b.q_start, b.x_start] = D[:, b.q_start + 1, b.x_start + 1] = 1.0
            _, dc, ds = circle_angle(X[:, b.x_start + 2], X[:, b.x_start + 3])
            D[:, b.q_start + 2, b.x_start + 2] = dc
            D[:, b.q_start + 2, b.x_start + 3] = ds
        return D

    def unit_norm_groups(self) -> list[list[int]]:
        """The coordinate groups of unit norm, in the order of ``manifold_residual``'s rows."""
        groups = [[int(i), int(i) + 1] for i in self._rev_x]
        groups += [list(range(b.x_start, b.x_start + 4)) for b in self._quat]
        groups += [[b.x_start + 2, b.x_start + 3] for b in self._planar]
        return groups

    def manifold_residual(self, X: np.ndarray) -> np.ndarray:
        """E(x) (K, r): one row per circle and per quaternion (none for prismatic joints)."""
        X = np.atleast_2d(X)
        parts = [X[:, self._rev_x] ** 2 + X[:, self._rev_x + 1] ** 2 - 1.0]
        for b in self._quat:
            parts.append(np.sum(X[:, b.x_start : b.x_start + 4] ** 2, axis=1, keepdims=True) - 1.0)
        for b in self._planar:
            parts.append((X[:, b.x_start + 2] ** 2 + X[:, b.x_start + 3] ** 2 - 1.0)[:, None])
        return np.concatenate(parts, axis=1)

    # -- velocities -------------------------------------------------------------------------
    def rate(self, X: np.ndarray, V: np.ndarray) -> np.ndarray:
        """x' = G(x) v for each row: (K, N_q), (K, nv) -> (K, N_q)."""
        return np.einsum("kij,kj->ki", self.rate_matrix(X), V)

    def rate_matrix(self, X: np.ndarray) -> np.ndarray:
        """G(x) (K, N_q, nv), with x' = G(x) v; G is linear in x."""
        X = np.atleast_2d(X)
        K = X.shape[0]
        G = np.zeros((K, self.position_dim, self.num_velocities))
        G[:, self._rev_x, self._rev_v] = -X[:, self._rev_x + 1]
        G[:, self._rev_x + 1, self._rev_v] = X[:, self._rev_x]
        G[:, self._pri_x, self._pri_v] = 1.0
        for b in self._quat:
            G[:, b.x_start : b.x_start + 4, b.v_start : b.v_start + 3] = 0.5 * _left_product_matrix(
                X[:, b.x_start : b.x_start + 4]
            )
            i = np.arange(3)
            G[:, b.x_start + 4 + i, b.v_start + 3 + i] = 1.0
        for b in self._planar:
            G[:, b.x_start, b.v_start] = G[:, b.x_start + 1, b.v_start + 1] = 1.0
            G[:, b.x_start + 2, b.v_start + 2] = -X[:, b.x_start + 3]
            G[:, b.x_start + 3, b.v_start + 2] = X[:, b.x_start + 2]
        return G

    def rate_jacobian(self, V: np.ndarray) -> np.ndarray:
        """d(G(x) v)/dx (K, N_q, N_q): constant in x, since G is linear in x."""
        V = np.atleast_2d(V)
        K = V.shape[0]
        A = np.zeros((K, self.position_dim, self.position_dim))
        A[:, self._rev_x, self._rev_x + 1] = -V[:, self._rev_v]
        A[:, self._rev_x + 1, self._rev_x] = V[:, self._rev_v]
        for b in self._quat:
            A[:, b.x_start : b.x_start + 4, b.x_start : b.x_start + 4] = 0.5 * _omega_matrix(
                V[:, b.v_start : b.v_start + 3]
            )
        for b in self._planar:
            A[:, b.x_start + 2, b.x_start + 3] = -V[:, b.v_start + 2]
            A[:, b.x_start + 3, b.x_start + 2] = V[:, b.v_start + 2]
        return A

    # -- names ------------------------------------------------------------------------------
    def coordinate_names(self) -> list[str]:
        """A label per embedded coordinate, from the joints' names."""
        names = [""] * self.position_dim
        for b in self.blocks:
            parts = {
                "revolute": ["cos", "sin"],
                "prismatic": [""],
                "quaternion_floating": ["qw", "qx", "qy", "qz", "x", "y", "z"],
                "planar": ["x", "y", "cos", "sin"],
            }[b.kind]
            for i, p in enumerate(parts):
                names[b.x_start + i] = f"{p} {b.name}".strip()
        return names


def _left_product_matrix(quat: np.ndarray) -> np.ndarray:
    """L(q) (K, 4, 3) with (0, w) * q = L(q) w (Hamilton product, q = (qw, qx, qy, qz))."""
    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    return np.stack(
        [
            np.stack([-x, -y, -z], axis=1),
            np.stack([w, z, -y], axis=1),
            np.stack([-z, w, x], axis=1),
            np.stack([y, -x, w], axis=1),
        ],
        axis=1,
    )


def _omega_matrix(w: np.ndarray) -> np.ndarray:
    """W(w) (K, 4, 4) with (0, w) * q = W(w) q."""
    a, b, c = w[:, 0], w[:, 1], w[:, 2]
    zero = np.zeros_like(a)
    return np.stack(
        [
            np.stack([zero, -a, -b, -c], axis=1),
            np.stack([a, zero, -c, b], axis=1),
            np.stack([b, c, zero, -a], axis=1),
            np.stack([c, -b, a, zero], axis=1),
        ],
        axis=1,
    )
