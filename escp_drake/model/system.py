"""An embedded control-affine system: vector fields on R^N, a manifold residual, a control set.

The paper's embedded dynamics (ref:AffineDynamicsRN)

    x' = F(x, u) = F_0(x) + sum_j u_j F_j(x),    x in R^N,

extend the dynamics of a manifold M inside R^N (M = E^{-1}(0)). E-SCP linearises F in R^N
and never imposes E(x) = 0: hard dynamics keep the iterates on M (Remark 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from .autodiff import jacobian_xu
from .control_set import ControlSet

DynamicsFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
BatchDynamicsFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
BatchJacobianFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
BatchInputMatrixFn = Callable[[np.ndarray], np.ndarray]
BatchWeightedHessianFn = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
Gauss2ResidualFn = Callable[
    [np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
]
Gauss2ResidualHessianFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
ResidualFn = Callable[[np.ndarray], np.ndarray]


@dataclass
class EmbeddedSystem:
    """A drift control-affine system embedded in R^N.

    Args:
        name: a label for summaries.
        state_dim: N, the ambient dimension.
        control_dim: m.
        dynamics: F(x, u) = F_0(x) + sum_j u_j F_j(x) for one knot. It must accept float
            arrays and arrays of Drake ``AutoDiffXd`` (use numpy operations and ``np.empty(...,
            dtype=x.dtype)`` rather than float literals in place), so that Jacobians come from
            Drake autodiff.
        manifold_residual: E(x) for one or many states (..., N) -> (..., r); M = E^{-1}(0).
            It measures the manifold error and checks inputs; it never enters the program.
        control_set: the convex set U.
        batch_dynamics: optional numpy F over all knots, (K, N), (K, m) -> (K, N), for speed.
        batch_jacobian: optional analytic Jacobians over all knots, (K, N), (K, m) ->
            (dF/dx (K, N, N), dF/du (K, N, m)); checked against autodiff by
            :meth:`jacobian_mismatch` (the test suite does it for every built-in system).
        batch_input_matrix: optional [F_1(x) ... F_m(x)] over all knots, (K, N) -> (K, N, m):
            dF/du alone, which the shooting method's maximality condition needs at every
            integration stage (also checked by :meth:`jacobian_mismatch`).
        batch_weighted_hessian: optional second derivatives of c' F over all knots, (K, N),
            (K, m), weights c (K, N) -> (d^2 (c'F) / dx^2 (K, N, N), d^2 (c'F) / du dx (K, m, N));
            d^2 F / du^2 = 0 for a control-affine F. The KKT Newton finish takes them by
            differences of ``batch_jacobian`` without it (:meth:`weighted_hessians`; the test
            suite checks the two agree).
        gauss2_residual: optional closed form of the two-stage Gauss step's residual for a system
            where it has one (the torus: a rotation per joint), (x_k (K, N), x_{k+1} (K, N),
            u_k (K, m), h_k (K,)) -> (r_k, dr/dx_k, dr/dx_{k+1}, dr/du_k). It may be any residual
            with the same zeros as the stage equations'; the discretisation then skips those
            (escp_drake/transcription/discretization.py), and the test suite checks the two agree.
        gauss2_residual_hessian: with ``gauss2_residual``, the second derivatives of c_k' r_k over
            (x_k, x_{k+1}, u_k), (x_k, x_{k+1}, u_k, h_k, c (K, N)) -> (K, 2N + m, 2N + m), for the
            KKT Newton finish.
        state_names, control_names: optional labels of each coordinate, for plots and messages.
        state_groups: optional {group name: coordinate indices} (positions, velocities, attitude,
            rates), each drawn in a panel of its own.
        unit_norm_groups: optional coordinate index groups whose norm is 1 on M (a circle's
            (cos, sin), a quaternion), when E(x) is exactly those rows: what a method that
            imposes or penalises the manifold itself (the benchmark's peers) needs to know.
    """

    name: str
    state_dim: int
    control_dim: int
    dynamics: DynamicsFn
    manifold_residual: ResidualFn
    control_set: ControlSet
    batch_dynamics: Optional[BatchDynamicsFn] = None
    batch_jacobian: Optional[BatchJacobianFn] = None
    batch_input_matrix: Optional[BatchInputMatrixFn] = None
    batch_weighted_hessian: Optional[BatchWeightedHessianFn] = None
    gauss2_residual: Optional[Gauss2ResidualFn] = None
    gauss2_residual_hessian: Optional[Gauss2ResidualHessianFn] = None
    state_names: Optional[Sequence[str]] = None
    control_names: Optional[Sequence[str]] = None
    state_groups: Optional[dict] = None
    unit_norm_groups: Optional[Sequence[Sequence[int]]] = None

    def __post_init__(self) -> None:
        for field_name in ("state_dim", "control_dim"):
            v = getattr(self, field_name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"system.{field_name} must be a positive integer, got {v!r}")
        if not callable(self.dynamics):
            raise ValueError(f"system.dynamics must be callable, got {self.dynamics!r}")
        if not callable(self.manifold_residual):
            raise ValueError(f"system.manifold_residual must be callable, got {self.manifold_residual!r}")
        if self.gauss2_residual_hessian is not None and self.gauss2_residual is None:
            raise ValueError("system.gauss2_residual_hessian needs system.gauss2_residual")
        if not isinstance(self.control_set, ControlSet):
            raise ValueError(f"system.control_set must be a ControlSet, got {type(self.control_set).__name__}")
        if self.control_set.dim != self.control_dim:
            raise ValueError(
                f"system.control_set.dim = {self.control_set.dim} does not match control_dim = {self.control_dim}"
            )
        for field_name, size in (("state_names", self.state_dim), ("control_names", self.control_dim)):
            names = getattr(self, field_name)
            if names is not None and len(names) != size:
                raise ValueError(f"system.{field_name} has {len(names)} names for {size} coordinates")
        for idx in self.unit_norm_groups or ():
            if not all(isinstance(i, (int, np.integer)) and 0 <= i < self.state_dim for i in idx):
                raise ValueError(f"system.unit_norm_groups: {list(idx)} is outside 0..{self.state_dim - 1}")
        for group, idx in (self.state_groups or {}).items():
            if any(not 0 <= int(i) < self.state_dim for i in idx):
                raise ValueError(f"system.state_groups[{group!r}] = {list(idx)} is outside 0..{self.state_dim - 1}")

    def labels(self) -> tuple[list[str], list[str], dict]:
        """(state names, control names, state groups), with x0.., u0.. and one group where not given."""
        states = list(self.state_names) if self.state_names is not None else [f"x{i}" for i in range(self.state_dim)]
        controls = (
            list(self.control_names) if self.control_names is not None else [f"u{i}" for i in range(self.control_dim)]
        )
        groups = dict(self.state_groups) if self.state_groups else {"embedded state": list(range(self.state_dim))}
        return states, controls, groups

    # -- evaluation over knots -------------------------------------------------------------
    def f(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """F at each row of (X, U): (K, N), (K, m) -> (K, N)."""
        if self.batch_dynamics is not None:
            return np.asarray(self.batch_dynamics(X, U), dtype=float)
        return np.array([np.asarray(self.dynamics(x, u), dtype=float) for x, u in zip(X, U)])

    def f_and_jacobians(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """F, dF/dx and dF/du at each row of (X, U): analytic when given, else Drake autodiff."""
        if self.batch_jacobian is not None:
            A, B = self.batch_jacobian(X, U)
            return self.f(X, U), np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        return self.autodiff_jacobians(X, U)

    def input_matrices(self, X: np.ndarray) -> np.ndarray:
        """dF/du = [F_1(x) ... F_m(x)] at each row of X, (K, N, m): the same for every u (control-affine)."""
        if self.batch_input_matrix is not None:
            return np.asarray(self.batch_input_matrix(X), dtype=float)
        U0 = np.zeros((X.shape[0], self.control_dim))
        if self.batch_jacobian is not None:
            return np.asarray(self.batch_jacobian(X, U0)[1], dtype=float)
        return self.autodiff_jacobians(X, U0)[2]

    def weighted_hessians(
        self, X: np.ndarray, U: np.ndarray, C: np.ndarray, eps: float = 1e-6
    ) -> tuple[np.ndarray, np.ndarray]:
        """(d^2 (c_k'F) / dx^2 (K, N, N), d^2 (c_k'F) / du dx (K, m, N)) at each row of (X, U):
        analytic when given, else central differences of the Jacobians (step ``eps``)."""
        if self.batch_weighted_hessian is not None:
            Wxx, Wux = self.batch_weighted_hessian(X, U, C)
            return np.asarray(Wxx, dtype=float), np.asarray(Wux, dtype=float)
        K, N, m = X.shape[0], self.state_dim, self.control_dim
        Wxx, Wux = np.zeros((K, N, N)), np.zeros((K, m, N))
        for j in range(N):
            gx, gu = [], []
            for s in (1.0, -1.0):
                Xp = X.copy()
                Xp[:, j] += s * eps
                _, A, B = self.f_and_jacobians(Xp, U)
                gx.append(np.einsum("kn,kni->ki", C, A))
                gu.append(np.einsum("kn,kni->ki", C, B))
            Wxx[:, :, j] = (gx[0] - gx[1]) / (2.0 * eps)
            Wux[:, :, j] = (gu[0] - gu[1]) / (2.0 * eps)
        return 0.5 * (Wxx + np.transpose(Wxx, (0, 2, 1))), Wux

    def autodiff_jacobians(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        K, N, m = X.shape[0], self.state_dim, self.control_dim
        F = np.empty((K, N))
        A = np.empty((K, N, N))
        B = np.empty((K, N, m))
        for k in range(K):
            F[k], A[k], B[k] = jacobian_xu(self.dynamics, X[k], U[k], "system.dynamics")
        return F, A, B

    def jacobian_mismatch(self, X: np.ndarray, U: np.ndarray) -> float:
        """Largest |analytic - autodiff| entry of (dF/dx, dF/du, F, input matrices) over the rows of (X, U)."""
        F1, A1, B1 = self.f_and_jacobians(X, U)
        F2, A2, B2 = self.autodiff_jacobians(X, U)
        B3 = self.input_matrices(X)
        return float(max(np.abs(F1 - F2).max(), np.abs(A1 - A2).max(), np.abs(B1 - B2).max(), np.abs(B3 - B2).max()))

    def manifold_error(self, X: np.ndarray) -> float:
        """max over rows of |E(x)|_inf (0 for a system on all of R^N)."""
        E = np.asarray(self.manifold_residual(np.atleast_2d(X)), dtype=float)
        return float(np.max(np.abs(E), initial=0.0))


def constant_input_matrix(batch_jacobian: BatchJacobianFn, state_dim: int, control_dim: int) -> BatchInputMatrixFn:
    """A ``batch_input_matrix`` for a system whose F_j do not depend on x (read once from its Jacobian)."""
    B = np.asarray(batch_jacobian(np.zeros((1, state_dim)), np.zeros((1, control_dim)))[1][0], dtype=float)
    return lambda X: np.broadcast_to(B, (X.shape[0],) + B.shape)
