"""Substeps of the Gauss step: the transition map of s substeps is s Gauss steps chained, its
Jacobians and second derivatives match differences, it keeps the manifold, and bad values are named."""

import numpy as np
import pytest

from escp_drake import Problem, solve, Status
from escp_drake.robots.drake_models import example_model, example_problem
from escp_drake.robots.plant_system import torque_system
from escp_drake.systems import rigid_body_attitude
from escp_drake.transcription import discretization


def _pendulum_system():
    return torque_system(example_model("pendulum"), 3.0)


def _attitude_system():
    return rigid_body_attitude(np.array([0.1, 0.2, 0.3]))


def _on_manifold(system, rng, K):
    X = rng.standard_normal((K, system.state_dim))
    if system.state_dim == 3:  # the pendulum: (cos q, sin q, v)
        X[:, :2] /= np.linalg.norm(X[:, :2], axis=1, keepdims=True)
    else:  # the attitude: (q in S^3, w)
        X[:, :4] /= np.linalg.norm(X[:, :4], axis=1, keepdims=True)
    return X, rng.standard_normal((K - 1, system.control_dim))


SYSTEMS = {"pendulum": _pendulum_system, "attitude": _attitude_system}


@pytest.mark.parametrize("name", list(SYSTEMS))
@pytest.mark.parametrize("s", [2, 3])
def test_substep_map_is_s_gauss_steps_chained(name, s):
    system = SYSTEMS[name]()
    rng = np.random.default_rng(4)
    X, U = _on_manifold(system, rng, 6)
    h = np.full(5, 0.2)
    Y, _, _ = discretization.gauss2_flow(system, X[:-1], U, h, s)
    # the one-step scheme's own residual (its implicit form) on the grid s times finer is zero
    for k in range(5):
        Z = np.empty((s + 1, system.state_dim))
        Z[0] = X[k]
        for j in range(s):
            Z[j + 1] = discretization.gauss2_flow(system, Z[j : j + 1], U[k : k + 1], h[k : k + 1] / s, 1)[0][0]
        fine = discretization.residual(system, "gauss2", Z, np.repeat(U[k : k + 1], s, axis=0), np.full(s, h[k] / s))
        assert np.max(np.abs(fine)) < 1e-12
        assert np.allclose(Z[-1], Y[k], atol=1e-12, rtol=0)
    r = discretization.residual(system, "gauss2", X, U, h, s)
    assert np.allclose(r, X[1:] - Y, atol=1e-14, rtol=0)


@pytest.mark.parametrize("name", list(SYSTEMS))
def test_substep_jacobian_matches_central_differences(name):
    system = SYSTEMS[name]()
    rng = np.random.default_rng(5)
    X, U = _on_manifold(system, rng, 4)
    h, s, eps = np.full(3, 0.25), 3, 1e-6
    lin = discretization.linearize(system, "gauss2", X, U, h, s)
    assert np.allclose(lin.residual, discretization.residual(system, "gauss2", X, U, h, s), atol=1e-14)
    N = system.state_dim

    def column(k, i, of_u):  # d r_k / d (x_k or u_k)_i by central differences
        plus, minus = [X.copy(), U.copy()], [X.copy(), U.copy()]
        plus[of_u][k, i] += eps
        minus[of_u][k, i] -= eps
        r = [discretization.residual(system, "gauss2", *z, h, s)[k] for z in (plus, minus)]
        return (r[0] - r[1]) / (2 * eps)

    for k in range(3):
        for of_u, jac in ((0, lin.jac_x0), (1, lin.jac_u)):
            for i in range(jac.shape[2]):
                assert np.allclose(column(k, i, of_u), jac[k][:, i], atol=1e-7)
    assert np.allclose(lin.jac_x1, np.eye(N)[None])


def test_substep_hessian_matches_second_differences_of_the_residual():
    system = _pendulum_system()
    rng = np.random.default_rng(6)
    X, U = _on_manifold(system, rng, 3)
    h, s = np.full(2, 0.3), 2
    y = rng.standard_normal((2, system.state_dim))
    H = discretization.dynamics_hessian(system, "gauss2", X, U, h, y, substeps=s)
    N, m = system.state_dim, system.control_dim
    assert H.shape == (2, 2 * N + m, 2 * N + m)
    assert np.allclose(H, np.transpose(H, (0, 2, 1)))

    def phi(k, z):  # y_k' r_k as a function of (x_k, x_{k+1}, u_k)
        Xk = np.stack([z[:N], z[N : 2 * N]])
        return float(y[k] @ discretization.residual(system, "gauss2", Xk, z[None, 2 * N :], h[k : k + 1], s)[0])

    e = 1e-4
    for k in range(2):
        z = np.concatenate([X[k], X[k + 1], U[k]])
        n = z.size
        D = np.zeros((n, n))
        for i in range(n):
            for j in range(n):
                ei, ej = np.eye(n)[i] * e, np.eye(n)[j] * e
                D[i, j] = (phi(k, z + ei + ej) - phi(k, z + ei - ej) - phi(k, z - ei + ej) + phi(k, z - ei - ej)) / (
                    4 * e * e
                )
        assert np.allclose(H[k], D, atol=2e-5 * max(1.0, np.abs(D).max()))


@pytest.mark.parametrize("name", list(SYSTEMS))
def test_substeps_keep_the_manifold(name):
    system = SYSTEMS[name]()
    rng = np.random.default_rng(7)
    X, U = _on_manifold(system, rng, 5)
    Y, _, _ = discretization.gauss2_flow(system, X[:-1], U, np.full(4, 0.3), 5)
    assert system.manifold_error(Y) < 1e-13


def test_bad_substeps_are_named():
    problem, _ = example_problem("pendulum", seed=0)
    kw = dict(
        system=problem.system,
        horizon=problem.horizon,
        num_knots=problem.num_knots,
        x0=problem.x0,
        constraints=problem.constraints,
    )
    for bad in (0, -1, 2.5, True, "2", 1000):
        with pytest.raises(ValueError, match="problem.substeps"):
            Problem(**kw, discretization="gauss2", substeps=bad)
    with pytest.raises(ValueError, match="problem.substeps = 2 needs discretization 'gauss2'"):
        Problem(**kw, discretization="midpoint", substeps=2)


@pytest.mark.slow
def test_a_swing_up_with_substeps_converges_and_stays_on_the_manifold():
    # the pendulum over 4 s on 30 knots, each interval carried by 3 Gauss steps
    problem, model = example_problem("pendulum", seed=1, num_knots=30)
    import dataclasses

    problem = dataclasses.replace(problem, substeps=3)
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    assert result.dynamics_error < 1e-9
    assert result.manifold_error < 1e-12
    # the plan's last knot is the flow of its held controls through the substeps
    r = discretization.residual(problem.system, "gauss2", result.states, result.controls, problem.steps, 3)
    assert np.max(np.abs(r)) < 1e-9
