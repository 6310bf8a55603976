"""Discrete dynamics with the control held over each interval, and their joint linearisation.

Residual of interval k (h_k = t_{k+1} - t_k), for the three schemes:

- implicit midpoint:  r_k = x_{k+1} - x_k - h_k F((x_k + x_{k+1}) / 2, u_k)
- trapezoidal (ZOH):  r_k = x_{k+1} - x_k - h_k/2 (F(x_k, u_k) + F(x_{k+1}, u_k))
- Gauss-Legendre, two stages ("gauss2"):  r_k = x_{k+1} - x_k - h_k/2 (K_1 + K_2), with the
  stage slopes K_i = F(x_k + h_k sum_j a_ij K_j, u_k) solved by Newton's method for each
  interval (a = [[1/4, 1/4 - sqrt(3)/6], [1/4 + sqrt(3)/6, 1/4]]). Fourth order where the
  midpoint rule is second, and, like every Gauss method, it keeps the quadratic invariants
  exactly. Its Jacobians follow from the implicit function theorem:
  dK/dv = M^-1 [A_1; A_2] dv-terms, M = I - h [a_ij A_i] with A_i = dF/dx at stage i.
  A system may give the step's residual in closed form instead (``EmbeddedSystem.gauss2_residual``):
  on the torus, x' = u S x per joint makes the step a rotation by 2 atan2(h u / 2, 1 - (h u)^2 / 12),
  as cheap to linearise as the midpoint rule.

Substeps (``Problem.substeps`` = s > 1, "gauss2" only): the control held over the interval, the
state carried by s Gauss steps of h_k / s, r_k = x_{k+1} - Phi^s(x_k, u_k) with Phi the one-step map
x -> x + (h/2s) (K_1 + K_2). The knots, the controls and the LEOCP's size stay; only the transition
map is finer, so that a plan replays on an unstable plant without more knots. Its Jacobians chain
the steps' (dPhi/dx = I + (h/2s) sum_i dK_i/dx); its second derivatives (the Newton finish's) are
central differences of those Jacobians. Each step keeps the quadratic invariants, so the chain does.

The LEOCP enforces the first-order expansion of r_k around the previous iterate, jointly in
(x_k, x_{k+1}, u_k): the discrete counterpart of (ref:AffineDynamics_k). For a control-affine
F the expansion in u is exact, so this is the paper's linearisation.

Why the midpoint rule is the default: if the flow keeps a quadratic Q(x) = x' S x (S
symmetric, x' S F(x, u) = 0 for every u, as circles and unit quaternions), the midpoint
step keeps it exactly, since Q(x_{k+1}) - Q(x_k) = (x_{k+1} - x_k)' S (x_{k+1} + x_k)
= 2 h F(x_m, u)' S x_m = 0, where the trapezoidal rule drifts by O(h^2 |w|^2)
(tests/systems/test_attitude.py checks both).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from ..model.system import EmbeddedSystem

_S3 = np.sqrt(3.0) / 6.0
GAUSS2_A = np.array([[0.25, 0.25 - _S3], [0.25 + _S3, 0.25]])  # the Butcher matrix; b = (1/2, 1/2)


@dataclass
class Linearization:
    """r_k(x_k, x_{k+1}, u_k) ~ r_k + Jx0_k dx_k + Jx1_k dx_{k+1} + Ju_k du_k, for every interval."""

    residual: np.ndarray  # (K-1, N)
    jac_x0: np.ndarray  # (K-1, N, N)
    jac_x1: np.ndarray  # (K-1, N, N)
    jac_u: np.ndarray  # (K-1, N, m)


def gauss2_flow(
    system: EmbeddedSystem, X0: np.ndarray, U: np.ndarray, h: np.ndarray, substeps: int, jacobians: bool = False
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Phi^s(x_k, u_k): ``substeps`` Gauss steps of h_k / s from each X0[k] with U[k] held, (K', N);
    with ``jacobians`` also dPhi^s/dx (K', N, N) and dPhi^s/du (K', N, m), by the chain rule."""
    hs = h / substeps
    hh = 0.5 * hs[:, None, None]
    Y = X0
    Dx = Du = None
    if jacobians:
        Dx = np.broadcast_to(np.eye(X0.shape[1]), (X0.shape[0],) + (X0.shape[1],) * 2).copy()
        Du = np.zeros((X0.shape[0], X0.shape[1], U.shape[1]))
    for _ in range(substeps):
        st = gauss2_stages(system, Y, U, hs, jacobians=jacobians)
        if jacobians:
            D = np.eye(X0.shape[1])[None] + hh * st.dK_dx.sum(axis=1)
            Du = D @ Du + hh * st.dK_du.sum(axis=1)
            Dx = D @ Dx
        Y = Y + 0.5 * hs[:, None] * st.slopes.sum(axis=1)
    return Y, Dx, Du


class Scheme(ABC):
    """One discretisation scheme: its residual r_k(x_k, x_{k+1}, u_k), the residual's Jacobians, and
    where its second derivative reads F (:meth:`hessian_points`), for every interval at once."""

    name: str

    @abstractmethod
    def residual(self, system: EmbeddedSystem, X: np.ndarray, U: np.ndarray, h: np.ndarray) -> np.ndarray:
        """r (K-1, N)."""

    @abstractmethod
    def linearize(self, system: EmbeddedSystem, X: np.ndarray, U: np.ndarray, h: np.ndarray) -> Linearization:
        """r and its Jacobians."""

    @abstractmethod
    def hessian_points(
        self, system: EmbeddedSystem, X: np.ndarray, U: np.ndarray, h: np.ndarray, y: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The triples (Z, T, c) of :func:`hessian_points`."""

    def residual_hessian(
        self, system: EmbeddedSystem, X: np.ndarray, U: np.ndarray, h: np.ndarray, y: np.ndarray
    ) -> Optional[np.ndarray]:
        """d^2 (y_k' r_k) in closed form, where the system gives one for this scheme (None: through F)."""
        return None


def _T_of(K1: int, N: int, m: int, dz_dx0, dz_dx1, dz_du) -> np.ndarray:
    """d(z, u) / d(x_k, x_{k+1}, u_k) (K-1, N + m, 2N + m) of an evaluation point z of F."""
    T = np.zeros((K1, N + m, 2 * N + m))
    T[:, :N, :N], T[:, :N, N : 2 * N], T[:, :N, 2 * N :] = dz_dx0, dz_dx1, dz_du
    T[:, N:, 2 * N :] = np.eye(m)
    return T


class Midpoint(Scheme):
    """r_k = x_{k+1} - x_k - h_k F((x_k + x_{k+1}) / 2, u_k): keeps quadratic invariants exactly."""

    name = "midpoint"

    def residual(self, system, X, U, h):
        return X[1:] - X[:-1] - h[:, None] * system.f(0.5 * (X[:-1] + X[1:]), U)

    def linearize(self, system, X, U, h):
        eye, hh = np.eye(system.state_dim)[None, :, :], h[:, None, None]
        F, A, B = system.f_and_jacobians(0.5 * (X[:-1] + X[1:]), U)
        r = X[1:] - X[:-1] - h[:, None] * F
        return Linearization(r, -eye - 0.5 * hh * A, eye - 0.5 * hh * A, -hh * B)

    def hessian_points(self, system, X, U, h, y):
        K1, N, m = X.shape[0] - 1, X.shape[1], U.shape[1]
        eye, zu = np.broadcast_to(np.eye(N), (K1, N, N)), np.zeros((K1, N, m))
        return [(0.5 * (X[:-1] + X[1:]), _T_of(K1, N, m, 0.5 * eye, 0.5 * eye, zu), h[:, None] * y)]


class Trapezoidal(Scheme):
    """r_k = x_{k+1} - x_k - h_k/2 (F(x_k, u_k) + F(x_{k+1}, u_k)), the control held (ZOH)."""

    name = "trapezoidal"

    def residual(self, system, X, U, h):
        return X[1:] - X[:-1] - 0.5 * h[:, None] * (system.f(X[:-1], U) + system.f(X[1:], U))

    def linearize(self, system, X, U, h):
        eye, hh = np.eye(system.state_dim)[None, :, :], h[:, None, None]
        F0, A0, B0 = system.f_and_jacobians(X[:-1], U)
        F1, A1, B1 = system.f_and_jacobians(X[1:], U)
        r = X[1:] - X[:-1] - 0.5 * h[:, None] * (F0 + F1)
        return Linearization(r, -eye - 0.5 * hh * A0, eye - 0.5 * hh * A1, -0.5 * hh * (B0 + B1))

    def hessian_points(self, system, X, U, h, y):
        K1, N, m = X.shape[0] - 1, X.shape[1], U.shape[1]
        eye, zx, zu = np.broadcast_to(np.eye(N), (K1, N, N)), np.zeros((K1, N, N)), np.zeros((K1, N, m))
        hy = h[:, None] * y
        return [(X[:-1], _T_of(K1, N, m, eye, zx, zu), 0.5 * hy), (X[1:], _T_of(K1, N, m, zx, eye, zu), 0.5 * hy)]


class Gauss2(Scheme):
    """The two-stage Gauss-Legendre step (this module's docstring), or the system's closed form of it."""

    name = "gauss2"

    def residual(self, system, X, U, h):
        if system.gauss2_residual is not None:
            return system.gauss2_residual(X[:-1], X[1:], U, h)[0]
        return X[1:] - X[:-1] - 0.5 * h[:, None] * gauss2_stages(system, X[:-1], U, h).slopes.sum(axis=1)

    def linearize(self, system, X, U, h):
        if system.gauss2_residual is not None:
            return Linearization(*system.gauss2_residual(X[:-1], X[1:], U, h))
        eye, hh = np.eye(system.state_dim)[None, :, :], h[:, None, None]
        st = gauss2_stages(system, X[:-1], U, h, jacobians=True)
        r = X[1:] - X[:-1] - 0.5 * h[:, None] * st.slopes.sum(axis=1)
        Kx, Ku = st.dK_dx.sum(axis=1), st.dK_du.sum(axis=1)  # (K-1, N, N), (K-1, N, m)
        return Linearization(r, -eye - 0.5 * hh * Kx, np.broadcast_to(eye, Kx.shape).copy(), -0.5 * hh * Ku)

    def hessian_points(self, system, X, U, h, y):
        K1, N, m = X.shape[0] - 1, X.shape[1], U.shape[1]
        eye, zx = np.broadcast_to(np.eye(N), (K1, N, N)), np.zeros((K1, N, N))
        hy = h[:, None] * y
        st = gauss2_stages(system, X[:-1], U, h, jacobians=True)
        mu = st.stage_inverse.solve(np.concatenate([0.5 * hy, 0.5 * hy], axis=1)[:, :, None], transpose=True)[:, :, 0]
        out = []
        for i in range(2):
            dz_dx = eye + h[:, None, None] * np.einsum("j,kjab->kab", GAUSS2_A[i], st.dK_dx)
            dz_du = h[:, None, None] * np.einsum("j,kjab->kab", GAUSS2_A[i], st.dK_du)
            out.append((st.points[:, i], _T_of(K1, N, m, dz_dx, zx, dz_du), mu[:, i * N : (i + 1) * N]))
        return out

    def residual_hessian(self, system, X, U, h, y):
        if system.gauss2_residual_hessian is None:
            return None
        return np.asarray(system.gauss2_residual_hessian(X[:-1], X[1:], U, h, y), dtype=float)


_SCHEMES: dict[str, Scheme] = {s.name: s for s in (Midpoint(), Trapezoidal(), Gauss2())}


def scheme_of(scheme: Union[str, Scheme]) -> Scheme:
    """The :class:`Scheme` named ``scheme`` (one of model/schemes.py's SCHEMES), or ``scheme`` itself."""
    if isinstance(scheme, Scheme):
        return scheme
    try:
        return _SCHEMES[scheme]
    except KeyError:
        raise ValueError(f"discretization must be one of {tuple(_SCHEMES)}, got {scheme!r}") from None


def residual(
    system: EmbeddedSystem, scheme: Union[str, Scheme], X: np.ndarray, U: np.ndarray, h: np.ndarray, substeps: int = 1
) -> np.ndarray:
    """The nonlinear discrete dynamics residual r_k for every interval, (K-1, N)."""
    if substeps > 1:
        return X[1:] - gauss2_flow(system, X[:-1], U, h, substeps)[0]
    return scheme_of(scheme).residual(system, X, U, h)


def linearize(
    system: EmbeddedSystem, scheme: Union[str, Scheme], X: np.ndarray, U: np.ndarray, h: np.ndarray, substeps: int = 1
) -> Linearization:
    """Residuals and their Jacobians at (X, U)."""
    if substeps > 1:
        eye = np.eye(system.state_dim)[None, :, :]
        Y, Dx, Du = gauss2_flow(system, X[:-1], U, h, substeps, jacobians=True)
        return Linearization(X[1:] - Y, -Dx, np.broadcast_to(eye, Dx.shape).copy(), -Du)
    return scheme_of(scheme).linearize(system, X, U, h)


@dataclass
class Gauss2Stages:
    """The two stages of the Gauss-Legendre step on every interval (K' intervals)."""

    slopes: np.ndarray  # K_i, (K', 2, N)
    points: np.ndarray  # Z_i = x_k + h sum_j a_ij K_j, (K', 2, N)
    stage_inverse: "_StageInverse | None" = None  # M^-1 at the final stage points, M = dG/dK
    dK_dx: np.ndarray | None = None  # (K', 2, N, N)
    dK_du: np.ndarray | None = None  # (K', 2, N, m)


def _coupled_groups(A: np.ndarray) -> list[np.ndarray]:
    """The coordinates that the stage equations couple, as index arrays (groups, size) by size:
    the connected components of the non-zero pattern of dF/dx over every interval and stage
    (remembered by pattern: a solve asks for the same one at every linearisation)."""
    P = (A != 0).any(axis=(0, 1))
    key = (P.shape[0], np.packbits(P).tobytes())
    groups = _GROUPS.get(key)
    if groups is None:
        groups = _GROUPS[key] = _components(P)
        if len(_GROUPS) > 64:
            _GROUPS.pop(next(iter(_GROUPS)))
    return groups


_GROUPS: dict = {}  # pattern -> _components(pattern)


def _components(P: np.ndarray) -> list[np.ndarray]:
    C = P | P.T | np.eye(P.shape[0], dtype=bool)
    while True:  # the transitive closure, by squaring (cheaper here than scipy's connected_components)
        C2 = (C.astype(np.int64) @ C.astype(np.int64)) > 0
        if (C2 == C).all():
            break
        C = C2
    comps = [np.flatnonzero(row) for row in np.unique(C, axis=0)]
    sizes = sorted({c.size for c in comps})
    return [np.array([c for c in comps if c.size == s]) for s in sizes]


_GROUPED_FROM = 8  # intervals from which _stage_inverse inverts by coupled groups


@dataclass
class _StageInverse:
    """M^-1 for M = dG/dK = I - h [a_ij A_i] (block row i, block column j) on every interval.

    M is block-diagonal up to a permutation, one block per group of coordinates that dF/dx
    couples (on the arm, seven 4 x 4 blocks per interval for one 28 x 28 matrix);
    ``blocks`` holds the inverses of the diagonal blocks. For a few intervals (Drake's NLP route
    asks for one at a time) the grouping's fixed cost is more than it saves: ``dense`` then holds
    M itself, solved as it is.
    """

    blocks: list  # (rows (groups, 2s): both stages' rows of each group, M_g^-1 (K', groups, 2s, 2s))
    dense: np.ndarray | None = None  # M (K', 2N, 2N)

    def solve(self, R: np.ndarray, transpose: bool = False) -> np.ndarray:
        """Y with M Y = R (M' Y = R with ``transpose``), R (K', 2N, c)."""
        if self.dense is not None:
            return np.linalg.solve(np.swapaxes(self.dense, -1, -2) if transpose else self.dense, R)
        Y = np.empty(R.shape)
        for rows, Minv in self.blocks:
            Y[:, rows, :] = (np.swapaxes(Minv, -1, -2) if transpose else Minv) @ R[:, rows, :]
        return Y


def _stage_matrix(A: np.ndarray, h: np.ndarray) -> np.ndarray:
    """M = I - h [a_ij A_i] (block row i, block column j) from stage Jacobians A (K', 2, ..., s, s),
    with h (K',): (K', ..., 2s, 2s)."""
    s = A.shape[-1]
    hb = h.reshape((-1,) + (1,) * (A.ndim - 2))
    M = np.zeros(A.shape[:1] + A.shape[2:-2] + (2 * s, 2 * s))
    for i in range(2):
        for j in range(2):
            M[..., i * s : (i + 1) * s, j * s : (j + 1) * s] = -hb * GAUSS2_A[i, j] * A[:, i]
    M[..., np.arange(2 * s), np.arange(2 * s)] += 1.0
    return M


def _stage_inverse(A: np.ndarray, h: np.ndarray) -> _StageInverse:
    """The _StageInverse of M = I - h [a_ij A_i], A (K', 2, N, N)."""
    K1, _, N, _ = A.shape
    if K1 < _GROUPED_FROM:
        return _StageInverse([], _stage_matrix(A, h))
    blocks = []
    for idx in _coupled_groups(A):
        Ab = A[:, :, idx[:, :, None], idx[:, None, :]]  # (K', 2, groups, s, s)
        blocks.append((np.concatenate([idx, idx + N], axis=1), np.linalg.inv(_stage_matrix(Ab, h))))
    return _StageInverse(blocks)


ROUNDING_STALL = 1e-10  # relative Newton step below which stalled stage iterations count as converged


class StageEquationsDiverged(RuntimeError):
    """The Gauss step's stage equations have no solution that Newton's method finds from F(x, u):
    the step h |dF/dx| is far beyond 1 at these states (a stiff system, or a candidate far from
    the dynamics). The SCP rejects such a candidate; at the initial guess it is an error."""


def gauss2_stages(
    system: EmbeddedSystem,
    X0: np.ndarray,
    U: np.ndarray,
    h: np.ndarray,
    jacobians: bool = False,
    tolerance: float = 1e-14,
    max_iterations: int = 30,
) -> Gauss2Stages:
    """Solve the stage equations K_i = F(x + h sum_j a_ij K_j, u) of every interval at once by
    Newton's method from K_i = F(x, u); with ``jacobians``, also dK/dx and dK/du.

    The last two calls are remembered: the SCP, the KKT Newton and its Hessian ask for the same
    intervals in turn. Raises StageEquationsDiverged if the iteration does not converge (a step
    with h |dF/dx| far beyond 1).
    """
    key = (X0.shape, X0.tobytes(), U.tobytes(), h.tobytes())
    for owner, k, st in _STAGES:
        # the system itself, not its id: an id is reused once its object is gone
        if owner is system and k == key and (st.dK_dx is not None or not jacobians):
            return st
    K1, N = X0.shape
    m = U.shape[1]
    Ks = np.stack([system.f(X0, U)] * 2, axis=1)
    Uu = np.repeat(U, 2, axis=0)
    hh = h[:, None, None]
    step = previous = np.inf
    inv, A_inv = None, None  # the last stage inverse and the dF/dx it was made from
    for it in range(max_iterations + 1):
        Z = X0[:, None, :] + hh * np.einsum("ij,kjn->kin", GAUSS2_A, Ks)
        if not np.isfinite(Z).all():  # overflowed (a huge gravity, a candidate far off): F cannot be read there
            raise StageEquationsDiverged("gauss2: the stage points are not finite")
        F, A, B = system.f_and_jacobians(Z.reshape(-1, N), Uu)
        G = Ks - F.reshape(K1, 2, N)
        size = max(1.0, float(np.max(np.abs(Ks), initial=0.0)))
        # converged: the equations hold to rounding (for F linear in x, after one step), or the
        # last step was at rounding level, or Newton's steps stalled at the rounding of F (no
        # longer halving below ROUNDING_STALL: a plant's accelerations carry cond(M) eps); A and B
        # are then those of the final points
        if (
            float(np.max(np.abs(G), initial=0.0)) <= tolerance * size
            or step <= tolerance * size
            or (step <= ROUNDING_STALL * size and step > 0.5 * previous)
        ):
            break
        if it == max_iterations:
            raise StageEquationsDiverged(
                f"gauss2: the stage equations did not converge in {max_iterations} Newton iterations"
            )
        A = A.reshape(K1, 2, N, N)
        inv, A_inv = _stage_inverse(A, h), A
        d = inv.solve(G.reshape(K1, 2 * N)[:, :, None])[:, :, 0]
        Ks = Ks - d.reshape(K1, 2, N)
        previous, step = step, float(np.max(np.abs(d), initial=0.0))
    st = Gauss2Stages(Ks, Z)
    if jacobians:
        A, B = A.reshape(K1, 2, N, N), B.reshape(K1, 2, N, m)
        # G(K, x, u) = 0: dG/dK dK/dx = [A_1; A_2], dG/dK dK/du = [B_1; B_2]
        rhs = np.concatenate([A.reshape(K1, 2 * N, N), B.reshape(K1, 2 * N, m)], axis=2)
        if inv is None or not np.array_equal(A, A_inv):  # F linear in x (the torus): the last step's M
            inv = _stage_inverse(A, h)
        sol = inv.solve(rhs)
        st = Gauss2Stages(Ks, Z, inv, sol[:, :, :N].reshape(K1, 2, N, N), sol[:, :, N:].reshape(K1, 2, N, m))
    _STAGES.insert(0, (system, key, st))
    del _STAGES[2:]
    return st


_STAGES: list = []  # the last two (system, key, Gauss2Stages) of gauss2_stages


def clear_stage_cache() -> None:
    """Forget the stages ``gauss2_stages`` remembers (after a system's evaluation route changed)."""
    _STAGES.clear()


def _substep_hessian(
    system: EmbeddedSystem, X: np.ndarray, U: np.ndarray, h: np.ndarray, y: np.ndarray, substeps: int, eps: float
) -> np.ndarray:
    """d^2 (y_k' r_k) for r_k = x_{k+1} - Phi^s(x_k, u_k): central differences of the chained
    Jacobians in (x_k, u_k), all intervals and directions in one batch; x_{k+1} enters linearly."""
    K1, N = X.shape[0] - 1, X.shape[1]
    m = U.shape[1]
    n = N + m
    Z = np.concatenate([X[:-1], U], axis=1)  # (K', n)
    steps = eps * np.maximum(1.0, np.abs(Z))  # (K', n)
    pert = np.zeros((2, n, K1, n))
    idx = np.arange(n)
    pert[0, idx, :, idx] = steps.T
    pert[1, idx, :, idx] = -steps.T
    Zp = (Z[None, None] + pert).reshape(-1, n)  # (2 n K', n): direction-major, then interval
    _, Dx, Du = gauss2_flow(system, Zp[:, :N], Zp[:, N:], np.tile(h, 2 * n), substeps, jacobians=True)
    G = -np.einsum("kn,knj->kj", np.tile(y, (2 * n, 1)), np.concatenate([Dx, Du], axis=2))  # y' dr/dz
    G = G.reshape(2, n, K1, n)
    Hz = np.transpose((G[0] - G[1]) / (2.0 * steps.T[:, :, None]), (1, 0, 2))  # (K', direction, n)
    Hz = 0.5 * (Hz + np.transpose(Hz, (0, 2, 1)))
    out = np.zeros((K1, 2 * N + m, 2 * N + m))
    where = np.concatenate([np.arange(N), 2 * N + np.arange(m)])
    out[:, where[:, None], where[None, :]] = Hz
    return out


def dynamics_hessian(
    system: EmbeddedSystem,
    scheme: Union[str, Scheme],
    X: np.ndarray,
    U: np.ndarray,
    h: np.ndarray,
    y: np.ndarray,
    eps: float = 1e-6,
    substeps: int = 1,
) -> np.ndarray:
    """d^2 (y_k' r_k) / d(x_k, x_{k+1}, u_k)^2 for every interval, (K-1, 2N + m, 2N + m).

    From the system's closed-form Gauss residual when it has one (``EmbeddedSystem.gauss2_residual_hessian``),
    else the weighted Hessians of F (``EmbeddedSystem.weighted_hessians``: the system's own, or
    central differences of its Jacobians with step ``eps``) at the scheme's evaluation points,
    through the chain rule of :func:`hessian_points`. Entries at rounding level are zeros of the
    exact Hessian (the spacecraft's dynamics are linear in r, v and u): they are set to zero,
    which keeps the KKT Newton matrix sparse.
    """
    if substeps > 1:
        return _substep_hessian(system, X, U, h, y, substeps, eps)
    closed = scheme_of(scheme).residual_hessian(system, X, U, h, y)
    if closed is not None:
        return closed
    K1, N = X.shape[0] - 1, X.shape[1]
    m = U.shape[1]
    out = np.zeros((K1, 2 * N + m, 2 * N + m))
    for Z, T, c in hessian_points(system, scheme, X, U, h, y):
        Wxx, Wux = system.weighted_hessians(Z, U, c, eps)
        floor = 1e-9 * max(float(np.abs(Wxx).max(initial=0.0)), float(np.abs(Wux).max(initial=0.0)), 1e-300)
        Wxx[np.abs(Wxx) < floor] = 0.0
        Wux[np.abs(Wux) < floor] = 0.0
        W = np.zeros((K1, N + m, N + m))  # control-affine: d^2 F / du^2 = 0
        W[:, :N, :N], W[:, N:, :N], W[:, :N, N:] = Wxx, Wux, np.transpose(Wux, (0, 2, 1))
        out -= np.transpose(T, (0, 2, 1)) @ W @ T
    return out


def hessian_points(
    system: EmbeddedSystem, scheme: Union[str, Scheme], X: np.ndarray, U: np.ndarray, h: np.ndarray, y: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Where the second derivative of sum_k y_k' r_k(x_k, x_{k+1}, u_k) reads F.

    Returns triples (Z, T, c), one per evaluation point of F on each interval: the points Z
    (K-1, N), T = d(Z, u)/d(x_k, x_{k+1}, u_k) (K-1, N + m, 2N + m) and weights c (K-1, N), with

        d^2 (sum_k y_k' r_k) = - sum_points T' [d^2 (c' F)(Z, u) / d(z, u)^2] T     (per interval).

    For the Gauss method (c = mu_i, the adjoint of the stage equations, M' mu = h/2 [y; y] with M = dG/dK) this
    is the second-order adjoint: the terms in d^2 K vanish because the Lagrangian is stationary
    in K at mu.
    """
    return scheme_of(scheme).hessian_points(system, X, U, h, y)
