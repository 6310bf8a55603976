"""Initial guesses that need nothing but the problem: interpolation on the manifold, fitted controls.

``Problem``'s default guess (:func:`interpolated_guess`) runs through the start and, at each
pointwise constraint's time, a point that meets that constraint on the manifold:

- each point p_i solves G_i(x) = 0 and E(x) = 0 by minimum-norm Gauss-Newton steps from the
  previous point (the nearest such point, to first order);
- between two points the knots follow the chord in R^N, each projected back onto
  M = E^{-1}(0) by minimum-norm Gauss-Newton steps on E (for circles, spheres and unit
  quaternions this is the normalised chord: the geodesic, with another spacing);
- the controls are the least-squares fit of the discrete dynamics along those knots, with the
  state at the interval's midpoint, u_k = argmin |(x_{k+1} - x_k) / h_k - F(x_mid, u)|, which
  for a control-affine F is linear, then brought into U (box clipped, balls scaled).

Why: x0 at every knot with zero controls linearises a car or a pointing vector about zero
speed, where the goal cannot be reached within the linearisation (the LEOCP is infeasible);
the interpolated guess is on the manifold and moves towards the goal at every knot.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .problem import Problem
    from .system import EmbeddedSystem


def _jacobians(fun, X: np.ndarray, eps: float = 1e-7) -> np.ndarray:
    """Central-difference Jacobians (K, r, N) of fun, rows X (K, N) -> (K, r)."""
    N = X.shape[1]
    return np.stack([(fun(X + eps * np.eye(N)[j]) - fun(X - eps * np.eye(N)[j])) / (2 * eps) for j in range(N)], axis=2)


def _nudge(n: int) -> np.ndarray:
    """A fixed small move off a singular point of a residual (the centre of a sphere)."""
    return 1e-3 * np.cos(np.arange(n) + 1.0)


def _gauss_newton(fun, x: np.ndarray, iterations: int = 30, tolerance: float = 1e-13) -> np.ndarray:
    """Minimum-norm Gauss-Newton steps on fun(x) = 0 from x (the lstsq solution of each step)."""
    x = np.asarray(x, dtype=float).copy()
    rows = lambda Y: np.asarray(fun(Y[0]), dtype=float).reshape(1, -1)
    for _ in range(iterations):
        r = rows(x[None, :])[0]
        if not r.size or np.max(np.abs(r)) <= tolerance:
            break
        J = _jacobians(rows, x[None, :])[0]
        if not np.any(J):
            x = x + _nudge(x.size)
            continue
        x = x - np.linalg.lstsq(J, r, rcond=None)[0]
    return x


def _manifold_fun(system: "EmbeddedSystem"):
    return lambda x: np.asarray(system.manifold_residual(x[None, :]), dtype=float).reshape(-1)


def project_to_manifold(system: "EmbeddedSystem", X: np.ndarray) -> np.ndarray:
    """Each row of X (K, N) moved onto E(x) = 0 by minimum-norm Gauss-Newton steps (unchanged on R^N)."""
    X = np.atleast_2d(np.asarray(X, dtype=float)).copy()
    E_of = lambda Y: np.asarray(system.manifold_residual(Y), dtype=float).reshape(Y.shape[0], -1)
    for _ in range(30):  # all rows at once: batched residuals and differences
        E = E_of(X)
        if E.size == 0 or np.max(np.abs(E)) <= 1e-13:
            break
        J = _jacobians(E_of, X)
        singular = ~np.any(J != 0.0, axis=(1, 2))
        X[singular] += _nudge(X.shape[1])
        step = np.einsum("knr,kr->kn", np.linalg.pinv(J), E)
        X[~singular] -= step[~singular]
    return X


def constraint_point(problem: "Problem", index: int, start: np.ndarray) -> np.ndarray:
    """A state on the manifold that meets ``problem.constraints[index]``, the nearest to ``start``
    to first order. Where the steps from ``start`` stall at a least-squares point that meets
    neither (the constraint's and the manifold's gradients parallel there), they are restarted
    from ``start`` moved by 0.5 along each coordinate, both ways, and the nearest point that meets
    both is taken."""
    con, E = problem.constraints[index], _manifold_fun(problem.system)
    fun = lambda x: np.concatenate([con.evaluate(x)[0], E(x)])
    x = _gauss_newton(fun, start)
    if np.max(np.abs(fun(x)), initial=0.0) <= 1e-9:
        return x
    best, where = np.inf, x
    for j in range(start.size):
        for sign in (1.0, -1.0):
            y = _gauss_newton(fun, start + sign * 0.5 * np.eye(start.size)[j])
            d = float(np.linalg.norm(y - start))
            if np.max(np.abs(fun(y)), initial=0.0) <= 1e-9 and d < best - 1e-12:
                best, where = d, y
    return where


def fit_controls(system: "EmbeddedSystem", X: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """u_k = argmin |(x_{k+1} - x_k) / h_k - F((x_k + x_{k+1}) / 2, u)|, brought into U: (K-1, m)."""
    mid = 0.5 * (X[:-1] + X[1:])
    m = system.control_dim
    F0 = system.f(mid, np.zeros((mid.shape[0], m)))
    B = np.array(system.input_matrices(mid), dtype=float)  # a copy: it may be a read-only broadcast
    target = (X[1:] - X[:-1]) / steps[:, None] - F0
    bad = ~(np.isfinite(B).all(axis=(1, 2)) & np.isfinite(target).all(axis=1))
    B[bad], target[bad] = 0.0, 0.0  # no fit where F is not finite: the solver then names the guess
    U = np.einsum("kmn,kn->km", np.linalg.pinv(B), target)
    return system.control_set.project(U)


def interpolated_guess(problem: "Problem") -> tuple[np.ndarray, np.ndarray]:
    """(X (K, N), U (K-1, m)): through x0 and a point of each pointwise constraint at its knot,
    along projected chords, with fitted controls (see the module's docstring)."""
    sys, K = problem.system, problem.num_knots
    knots = [0] + list(problem.constraint_knots)
    points = [problem.x0]
    for i in range(len(problem.constraints)):
        points.append(constraint_point(problem, i, points[-1]))
    X = np.empty((K, sys.state_dim))
    X[0] = problem.x0
    for (ka, kb), a, b in zip(zip(knots[:-1], knots[1:]), points[:-1], points[1:]):
        s = (np.arange(ka, kb + 1) - ka) / max(kb - ka, 1)
        X[ka : kb + 1] = (1.0 - s)[:, None] * a + s[:, None] * b
    X[knots[-1] :] = points[-1]
    X[1:] = project_to_manifold(sys, X[1:])
    return X, fit_controls(sys, X, problem.steps)
