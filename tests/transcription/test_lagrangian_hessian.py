"""The second-order LEOCP's curvature (transcription/lagrangian_hessian.py): its second derivatives
against central differences, its convexification against dense eigenvalues, and the SQP tail it gives."""

from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sl

import escp_drake as ed
from escp_drake.examples import attitude_slew, torus_arm
from escp_drake.robots.drake_models import example_problem
from escp_drake.scp.parameters import SecondOrderParameters
from escp_drake.transcription.discrete_problem import DiscreteProblem
from escp_drake.transcription.lagrangian_hessian import BandedTest, convexify, hard_rows_gram, point_rows


def _fd_hessian(d: DiscreteProblem, X, U, y, k, eps=1e-4):
    """d^2 (y_k' r_k) / d(x_k, x_{k+1}, u_k)^2 by central differences of the residual itself."""
    N = X.shape[1]
    z0 = np.concatenate([X[k], X[k + 1], U[k]])

    def f(z):
        XX, UU = X.copy(), U.copy()
        XX[k], XX[k + 1], UU[k] = z[:N], z[N : 2 * N], z[2 * N :]
        return float(y[k] @ d.residual(XX, UU)[k])

    n = z0.size
    H = np.zeros((n, n))
    E = eps * np.eye(n)
    for i in range(n):
        for j in range(i, n):
            H[i, j] = H[j, i] = (
                f(z0 + E[i] + E[j]) - f(z0 + E[i] - E[j]) - f(z0 - E[i] + E[j]) + f(z0 - E[i] - E[j])
            ) / (4 * eps * eps)
    return H


@pytest.mark.parametrize("scheme,substeps", [("midpoint", 1), ("trapezoidal", 1), ("gauss2", 1), ("gauss2", 3)])
def test_dynamics_hessian_matches_central_differences_on_a_plant(scheme, substeps):
    """The acrobot from Drake's model file, in every scheme and with substeps."""
    problem, _ = example_problem("acrobot", seed=2, num_knots=6, discretization=scheme)
    problem = replace(problem, substeps=substeps)
    rng = np.random.default_rng(1)
    X = problem.initial_guess[0] + 0.3 * rng.standard_normal(problem.initial_guess[0].shape)
    U = rng.uniform(-3, 3, problem.initial_guess[1].shape)
    y = rng.standard_normal((X.shape[0] - 1, X.shape[1]))
    d = DiscreteProblem(problem)
    H = d.dynamics_hessian(X, U, y)
    for k in (0, 3):
        Hfd = _fd_hessian(d, X, U, y, k)
        assert np.max(np.abs(H[k] - Hfd)) <= 2e-5 * max(1.0, np.abs(Hfd).max())


def test_dynamics_hessian_matches_central_differences_on_the_torus():
    problem = torus_arm(seed=1, n=2, num_knots=5, horizon=4.0)
    rng = np.random.default_rng(2)
    X, U = problem.initial_guess[0], rng.uniform(-0.5, 0.5, problem.initial_guess[1].shape)
    y = rng.standard_normal((4, 4))
    d = DiscreteProblem(problem)
    H = d.dynamics_hessian(X, U, y)
    assert np.max(np.abs(H[2] - _fd_hessian(d, X, U, y, 2))) <= 1e-6


def _dense(test: BandedTest, blocks, K, N, m):
    """The blocks summed into the full matrix over x_0, u_0, x_1, ..., as the module lays them out."""
    M = np.zeros((test.n, test.n))
    k = np.arange(K - 1)[:, None]
    s = N + m
    idx = np.concatenate([k * s + np.arange(N), (k + 1) * s + np.arange(N), k * s + N + np.arange(m)], axis=1)
    for b, i in zip(blocks, idx):
        M[np.ix_(i, i)] += b
    return M


def test_convexify_leaves_a_convex_hessian_alone_and_uses_finsler_before_any_shift():
    K, N, m = 6, 2, 1
    rng = np.random.default_rng(0)
    lin = DiscreteProblem(torus_arm(seed=0, n=1, num_knots=K, horizon=3.0)).linearize_dynamics(
        torus_arm(seed=0, n=1, num_knots=K, horizon=3.0).initial_guess[0], 0.2 * np.ones((K - 1, 1))
    )
    h, R = np.full(K - 1, 0.5), np.eye(m)
    cost, gram, gram_linear = hard_rows_gram(lin, h, R, N, m)
    G, g = point_rows(K, N, m, [(0, np.eye(N), np.zeros(N))])  # the initial state's rows
    gram, gram_linear = gram + G, gram_linear + g
    test = BandedTest(K, N, m)
    # a convex curvature: taken as it is
    A = rng.standard_normal((K - 1, 2 * N + m, 2 * N + m))
    psd = 0.1 * np.einsum("kij,klj->kil", A, A)
    out = convexify(psd, cost, gram, gram_linear, test, N)
    assert out.rho == 0.0 and out.delta == 0.0 and np.array_equal(out.blocks, psd)
    # indefinite in the states only: the cost's curvature in u makes the reduced Hessian definite
    # (the states follow from the controls), so a Finsler weight is enough, and nothing is shifted
    ind = np.zeros_like(psd)
    ind[:, :N, :N] = -0.05 * np.eye(N)
    out = convexify(ind, cost, gram, gram_linear, test, N)
    assert out.rho > 0.0 and out.delta == 0.0
    full = _dense(test, cost + out.blocks, K, N, m)
    assert np.linalg.eigvalsh(full).min() > 0.0
    # the LEOCP's model on the feasible set is unchanged: Q - H = 2 rho J'J vanishes on null(J)
    J = np.concatenate([lin.jac_x0, lin.jac_x1, lin.jac_u], axis=2)
    Z = sl.null_space(J[1])
    assert np.abs(Z.T @ (out.blocks[1] - ind[1]) @ Z).max() <= 1e-9 * out.rho


def test_convexify_shifts_where_the_reduced_hessian_is_indefinite():
    K, N, m = 5, 2, 1
    problem = torus_arm(seed=0, n=1, num_knots=K, horizon=3.0)
    lin = DiscreteProblem(problem).linearize_dynamics(problem.initial_guess[0], 0.2 * np.ones((K - 1, 1)))
    cost, gram, gram_linear = hard_rows_gram(lin, np.full(K - 1, 0.5), np.eye(m), N, m)
    H = np.zeros((K - 1, 2 * N + m, 2 * N + m))
    H[:, 2 * N :, 2 * N :] = -5.0  # more negative in u than the cost is positive: no weight helps
    test = BandedTest(K, N, m)
    out = convexify(H, cost, gram, gram_linear, test, N)
    assert out.delta > 0.0
    assert np.linalg.eigvalsh(_dense(test, cost + out.blocks, K, N, m)).min() > 0.0


@pytest.mark.parametrize(
    "make", [lambda: torus_arm(seed=1, n=3, num_knots=30, horizon=10.0), lambda: attitude_slew(seed=1, num_knots=40)]
)
def test_second_order_step_has_a_newton_tail_with_nothing_shifted(make):
    """Curved dynamics (the torus' rotations, the rigid body's), strict minima: near them the
    curvature is used as it is (no shift) and the steps fall quadratically."""
    params = ed.EscpParameters(coarse_start=None, finishes=(), second_order=SecondOrderParameters())
    r = ed.solve(make(), params)
    assert r.converged
    last = [h for h in r.history if h.accepted][-3:]
    assert all(h.hessian_shift == 0.0 for h in last)
    s = [h.step for h in last]
    assert s[2] <= 50.0 * s[1] ** 2 and s[1] < 0.1
    assert r.manifold_error <= 1e-12
    first_order = ed.solve(make(), ed.EscpParameters(coarse_start=None, finishes=()))
    assert abs(r.cost - first_order.cost) <= 1e-6 * max(1.0, abs(first_order.cost))


def test_the_reduced_curvature_is_the_blocks_curvature_on_the_linearised_dynamics():
    """dz = Z du + z_p on the hard rows: 1/2 dz' H dz - 1/2 z_p' H z_p = 1/2 du' Q du + b' du there."""
    from escp_drake.transcription.condensed_curvature import reduced_curvature, state_sensitivities

    problem, _ = example_problem("pendulum", seed=3, num_knots=8)
    rng = np.random.default_rng(4)
    X = problem.initial_guess[0] + 0.1 * rng.standard_normal(problem.initial_guess[0].shape)
    U = rng.uniform(-1, 1, problem.initial_guess[1].shape)
    d = DiscreteProblem(problem)
    lin = d.linearize_dynamics(X, U)
    H = d.dynamics_hessian(X, U, rng.standard_normal((7, X.shape[1])))
    e0 = 0.01 * rng.standard_normal(X.shape[1])
    K1, m = U.shape
    cost_u = 100.0 * np.eye(K1 * m)  # definite enough that nothing is raised
    red = reduced_curvature(H, lin, e0, cost_u, [])
    assert red.delta == 0.0 and red.rho == 0.0 and red.raise_matrix is None
    S, p = state_sensitivities(lin, e0, m)

    def blocks_value(du):
        dX = np.einsum("kni,i->kn", S, du) + p
        dz = np.concatenate([dX[:-1], dX[1:], du.reshape(K1, m)], axis=1)
        return 0.5 * float(np.einsum("ki,kij,kj->", dz, H, dz))

    for _ in range(3):
        du = rng.standard_normal(K1 * m)
        want = blocks_value(du) - blocks_value(np.zeros(K1 * m))
        assert abs(0.5 * du @ red.Q @ du + red.b @ du - want) <= 1e-9 * max(1.0, abs(want))
    # the linearised dynamics hold along dz: r + J dz = 0
    du = rng.standard_normal(K1 * m)
    dX = np.einsum("kni,i->kn", S, du) + p
    rows = lin.residual + np.einsum("kij,kj->ki", lin.jac_x0, dX[:-1]) + np.einsum("kij,kj->ki", lin.jac_x1, dX[1:])
    rows += np.einsum("kij,kj->ki", lin.jac_u, du.reshape(K1, m))
    assert np.abs(rows).max() <= 1e-12
    # an indefinite reduced curvature that no goal weight mends: raised, and then definite
    red = reduced_curvature(-50.0 * np.abs(H).max() * np.eye(H.shape[1])[None].repeat(K1, 0), lin, e0, cost_u, [])
    assert red.delta > 0.0 and np.linalg.eigvalsh(cost_u + red.Q).min() > 0.0


def test_both_forms_land_on_the_same_answer():
    make = lambda: torus_arm(seed=2, n=3, num_knots=30, horizon=10.0)  # noqa: E731
    answers = []
    for form in ("reduced", "finsler"):
        params = ed.EscpParameters(coarse_start=None, finishes=(), second_order=SecondOrderParameters(form=form))
        answers.append(ed.solve(make(), params))
    assert all(r.converged for r in answers)
    np.testing.assert_allclose(answers[0].states, answers[1].states, atol=1e-6)
    with pytest.raises(ValueError, match="parameters.second_order.form"):
        SecondOrderParameters(form="newton")
