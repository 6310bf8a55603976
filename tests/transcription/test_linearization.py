"""The LEOCP's rows against finite differences of the nonlinear problem, and analytic against autodiff Jacobians."""

import dataclasses

import numpy as np
import pytest

from escp_drake import EscpSolver
from escp_drake.transcription import discretization
from escp_drake.examples import attitude_slew, point_mass, torus_arm
from escp_drake.systems import double_integrator, rigid_body_attitude, torus, torus_kinematics
from escp_drake.robots.spacecraft import free_flyer
from escp_drake.benchmark.spacecraft_mrp import free_flyer_mrp

SYSTEMS = {
    "torus": lambda: torus_kinematics(4, 1.0),
    "double_integrator": lambda: double_integrator(3, 2.0),
    "attitude": lambda: rigid_body_attitude(np.array([0.1, 0.2, 0.3])),
    "attitude_full_inertia": lambda: rigid_body_attitude(
        np.array([[0.1, 0.02, -0.01], [0.02, 0.2, 0.03], [-0.01, 0.03, 0.3]])
    ),
    "free_flyer": lambda: free_flyer(inertia=np.array([0.1, 0.15, 0.12])),
    "free_flyer_mrp": lambda: free_flyer_mrp(inertia=np.array([0.1, 0.15, 0.12])),
}


def _random_point(system, rng, K=6):
    return rng.standard_normal((K, system.state_dim)), rng.standard_normal((K, system.control_dim))


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_analytic_jacobians_match_autodiff(name):
    system = SYSTEMS[name]()
    X, U = _random_point(system, np.random.default_rng(0))
    assert system.jacobian_mismatch(X, U) < 1e-12


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_autodiff_jacobians_match_finite_differences(name):
    system = SYSTEMS[name]()
    X, U = _random_point(system, np.random.default_rng(1), K=1)
    F, A, B = system.autodiff_jacobians(X, U)
    eps = 1e-6
    for j in range(system.state_dim):
        dx = np.zeros_like(X)
        dx[0, j] = eps
        fd = (system.f(X + dx, U) - system.f(X - dx, U))[0] / (2 * eps)
        assert np.allclose(fd, A[0, :, j], atol=1e-8)
    for j in range(system.control_dim):
        du = np.zeros_like(U)
        du[0, j] = eps
        fd = (system.f(X, U + du) - system.f(X, U - du))[0] / (2 * eps)
        assert np.allclose(fd, B[0, :, j], atol=1e-8)


@pytest.mark.parametrize("scheme", ["midpoint", "trapezoidal", "gauss2"])
@pytest.mark.parametrize("make", [torus_arm, attitude_slew, point_mass], ids=["torus", "attitude", "point_mass"])
def test_leocp_dynamics_rows_match_finite_differences(make, scheme):
    problem = make(seed=4, num_knots=12, discretization=scheme)
    rng = np.random.default_rng(2)
    K, N, m = problem.num_knots, problem.system.state_dim, problem.system.control_dim
    X = problem.default_guess()[0] + 0.1 * rng.standard_normal((K, N))
    U = 0.1 * rng.standard_normal((K - 1, m))
    solver = EscpSolver(problem)
    lin, _, _ = solver.loop.linearize(X, U)
    solver.builder.update(lin, 1.0, 10.0, 10.0)
    evaluator = solver.builder.dynamics.evaluator()
    A = evaluator.get_sparse_A().toarray()
    b = evaluator.lower_bound()
    assert np.array_equal(evaluator.lower_bound(), evaluator.upper_bound())
    z = np.concatenate([X.reshape(-1), U.reshape(-1)])
    h = problem.steps

    def r(zz):
        return discretization.residual(
            problem.system, scheme, zz[: K * N].reshape(K, N), zz[K * N :].reshape(K - 1, m), h
        ).reshape(-1)

    # the rows are r(z_ref) + J (z - z_ref) = 0, i.e. A = J and A z_ref - b = r(z_ref)
    assert np.allclose(A @ z - b, r(z), atol=1e-12)
    eps = 1e-6
    J = np.empty_like(A)
    for j in range(z.size):
        dz = np.zeros_like(z)
        dz[j] = eps
        J[:, j] = (r(z + dz) - r(z - dz)) / (2 * eps)
    assert np.max(np.abs(A - J)) < 1e-7


@pytest.mark.parametrize("name", sorted(n for n, make in SYSTEMS.items() if make().batch_weighted_hessian is not None))
def test_weighted_hessians_match_differences_of_the_jacobians(name):
    """A system's own d^2 (c'F) (batch_weighted_hessian) against central differences of its Jacobians."""
    system = SYSTEMS[name]()
    rng = np.random.default_rng(6)
    X, U = _random_point(system, rng)
    C = rng.standard_normal(X.shape)
    Wxx, Wux = system.weighted_hessians(X, U, C)
    Dxx, Dux = dataclasses.replace(system, batch_weighted_hessian=None).weighted_hessians(X, U, C)
    assert np.abs(Wxx - Dxx).max() < 1e-7 and np.abs(Wux - Dux).max() < 1e-7
    assert max(np.abs(Dxx).max(), np.abs(Dux).max()) > 1e-2  # not trivially zero


@pytest.mark.parametrize("K1", [3, 10])  # below and above _GROUPED_FROM: the whole matrix, then by groups
def test_gauss2_stage_solve_by_blocks_matches_the_dense_solve(K1):
    """M Y = R and M' Y = R solved block by block (coordinates grouped by the coupling of dF/dx)
    against one dense solve per interval, for a pattern with groups of sizes 1, 2 and 3."""
    rng = np.random.default_rng(9)
    N = 6
    A = np.zeros((K1, 2, N, N))
    for group in ([0, 3], [1, 4, 5], [2]):
        g = np.array(group)
        A[:, :, g[:, None], g[None, :]] = rng.standard_normal((K1, 2, g.size, g.size))
    h = rng.uniform(0.1, 0.5, K1)
    R = rng.standard_normal((K1, 2 * N, 3))
    M = np.zeros((K1, 2 * N, 2 * N))
    for i in range(2):
        for j in range(2):
            M[:, i * N : (i + 1) * N, j * N : (j + 1) * N] = -h[:, None, None] * discretization.GAUSS2_A[i, j] * A[:, i]
    M += np.eye(2 * N)
    assert [g.shape for g in discretization._coupled_groups(A)] == [(1, 1), (1, 2), (1, 3)]
    assert (discretization._stage_inverse(A, h).dense is None) == (K1 >= discretization._GROUPED_FROM)
    assert np.allclose(discretization._stage_inverse(A, h).solve(R), np.linalg.solve(M, R), atol=1e-12)
    assert np.allclose(
        discretization._stage_inverse(A, h).solve(R, transpose=True),
        np.linalg.solve(np.transpose(M, (0, 2, 1)), R),
        atol=1e-12,
    )


def test_closed_form_gauss_step_matches_the_stage_equations():
    """The torus's Gauss step in closed form (a rotation by theta(h u) per joint) against the
    generic solve of the stage equations: residuals, Jacobians and the dynamics Hessian, off the
    manifold too (the SCP's iterates leave it)."""
    system = torus_kinematics(3, 1.0)
    generic = dataclasses.replace(system, gauss2_residual=None, gauss2_residual_hessian=None)
    rng = np.random.default_rng(11)
    K = 9
    X = rng.standard_normal((K, 6)) * 1.2
    U = 2.0 * rng.standard_normal((K - 1, 3))
    h = np.full(K - 1, 0.25) * (1.0 + 0.1 * rng.random(K - 1))
    y = rng.standard_normal((K - 1, 6))
    # the closed form is the stage equations' residual times (I - t S) per joint: the same zeros
    t = torus.gauss2_half_tangent(h[:, None] * U)[0]
    r1, r2 = (discretization.residual(s, "gauss2", X, U, h) for s in (system, generic))
    scaled = r2.copy()
    scaled[:, 0::2] += t * r2[:, 1::2]
    scaled[:, 1::2] -= t * r2[:, 0::2]
    assert np.abs(r1 - scaled).max() < 1e-13
    # at a step of the stage equations (x_{k+1} from x_k), both residuals vanish
    Xs = X.copy()
    for k in range(K - 1):
        Xs[k + 1] = (
            Xs[k]
            + discretization.gauss2_stages(generic, Xs[k : k + 1], U[k : k + 1], h[k : k + 1]).slopes.sum(axis=1)[0]
            * 0.5
            * h[k]
        )
    assert np.abs(discretization.residual(system, "gauss2", Xs, U, h)).max() < 1e-14
    # Jacobians and the dynamics Hessian against central differences of the closed form
    lin = discretization.linearize(system, "gauss2", X, U, h)
    assert np.abs(lin.residual - r1).max() == 0.0
    eps = 1e-6
    for k in (0, 4):
        z = np.concatenate([X[k], X[k + 1], U[k]])
        J = np.concatenate([lin.jac_x0[k], lin.jac_x1[k], lin.jac_u[k]], axis=1)

        def rk(zz):
            return discretization.residual(system, "gauss2", np.array([zz[:6], zz[6:12]]), zz[None, 12:], h[k : k + 1])[
                0
            ]

        D = np.array([(rk(z + eps * e) - rk(z - eps * e)) / (2 * eps) for e in np.eye(15)]).T
        assert np.abs(J - D).max() < 1e-8
        Hk = discretization.dynamics_hessian(system, "gauss2", X[k : k + 2], U[k : k + 1], h[k : k + 1], y[k : k + 1])[
            0
        ]

        def grad(zz):  # y' dr/dz from the closed form's own Jacobians
            li = discretization.linearize(system, "gauss2", np.array([zz[:6], zz[6:12]]), zz[None, 12:], h[k : k + 1])
            return y[k] @ np.concatenate([li.jac_x0[0], li.jac_x1[0], li.jac_u[0]], axis=1)

        HD = np.array([(grad(z + eps * e) - grad(z - eps * e)) / (2 * eps) for e in np.eye(15)])
        assert np.abs(Hk - HD).max() < 1e-8 and np.abs(Hk).max() > 1e-2
        assert np.abs(Hk - Hk.T).max() == 0.0
