"""The sign convention of the returned duals, checked by finite differences of the LEOCP's optimal value."""

import numpy as np

from escp_drake import EscpSolver, Status

from conftest import torus_problem


def _converged_leocp(problem=None):
    """The LEOCP at a converged answer of ``problem`` (a torus instance by default), solved again."""
    if problem is None:
        problem, _, _ = torus_problem(n=2, K=20, T=5.0, seed=11)
    solver = EscpSolver(problem)
    result = solver.solve()
    assert result.status is Status.CONVERGED
    lin, _, _ = solver.loop.linearize(result.states, result.controls)
    b = solver.builder
    b.update(lin, result.delta, result.omega, result.omega)
    sol = b.solve()
    assert sol.success
    return problem, b, sol, b.duals(sol.result)


def _value(builder):
    sol = builder.solve()
    assert sol.success
    return sol.cost


def test_duals_are_sensitivities_of_the_optimal_cost():
    problem, b, sol, (dyn, ini, cons, *_) = _converged_leocp()
    assert np.abs(dyn).max() > 1e-3  # not trivially zero
    eps = 1e-5

    # initial state: x_0 = x0 + eps e_j
    ev = b.initial.evaluator()
    for j in (0, 3):
        vals = []
        for s in (+1, -1):
            rhs = problem.x0.copy()
            rhs[j] += s * eps
            ev.UpdateCoefficients(np.eye(problem.system.state_dim), rhs)
            vals.append(_value(b))
        ev.UpdateCoefficients(np.eye(problem.system.state_dim), problem.x0)
        assert abs((vals[0] - vals[1]) / (2 * eps) - ini[j]) < 1e-4 * max(1.0, abs(ini[j]))

    # dynamics rows: linearised r_k = eps
    ev = b.dynamics.evaluator()
    A, rhs0 = ev.get_sparse_A(), ev.lower_bound().copy()
    N = problem.system.state_dim
    for k, i in ((0, 1), (7, 2), (18, 3)):
        vals = []
        for s in (+1, -1):
            rhs = rhs0.copy()
            rhs[k * N + i] += s * eps
            ev.UpdateCoefficients(A.tocsc(), rhs)
            vals.append(_value(b))
        fd = (vals[0] - vals[1]) / (2 * eps)
        assert abs(fd - dyn[k, i]) < 1e-4 * max(1.0, abs(dyn[k, i]))
    ev.UpdateCoefficients(A.tocsc(), rhs0)

    # goal rows: C x_K = rhs + eps
    ev = b.constraints[0].evaluator()
    C, g0 = ev.GetDenseA(), ev.lower_bound().copy()
    for j in range(C.shape[0]):
        vals = []
        for s in (+1, -1):
            g = g0.copy()
            g[j] += s * eps
            ev.UpdateCoefficients(C, g)
            vals.append(_value(b))
        assert abs((vals[0] - vals[1]) / (2 * eps) - cons[0][j]) < 1e-4 * max(1.0, abs(cons[0][j]))


def test_deferred_duals_are_those_of_their_solve_after_the_program_changed():
    """LeocpBuilder.deferred_duals read after further updates and solves (the dynamics binding
    re-added when its pattern widens, the penalty pool grown) gives the duals of its own solve."""
    problem, b, sol, now = _converged_leocp()
    later = b.deferred_duals(sol.result)
    rng = np.random.default_rng(3)
    X = sol.X + 0.05 * rng.standard_normal(sol.X.shape)
    U = sol.U + 0.05 * rng.standard_normal(sol.U.shape)
    solver_lin = b._lin
    from escp_drake.transcription import discretization

    lin = type(solver_lin)(
        X,
        U,
        discretization.linearize(problem.system, problem.discretization, X, U, problem.steps),
        solver_lin.constraint_values,
        solver_lin.constraint_jacobians,
        solver_lin.penalty_values,
        solver_lin.penalty_jacobians,
        solver_lin.state_cost_grad,
        solver_lin.f0u,
        solver_lin.f0u_jac,
    )
    b.dynamics_rows._pattern_A[:] = False  # force the dynamics binding to be removed and re-added
    b.update(lin, 1.0, 10.0, 10.0)
    assert b.dynamics_rows.changed
    assert b.solve().success
    for a, c in zip(later()[:2], now[:2]):
        assert np.array_equal(a, c)
    assert all(np.array_equal(a, c) for a, c in zip(later()[2], now[2]))


def test_hinge_multipliers_from_the_slack_bounds_are_the_rows_duals():
    """PenaltyRowPool.multipliers reads lambda = c - mu from the slacks' bounds; Drake's duals of
    the rows themselves must be the same numbers, on an arm LEOCP whose rows touch obstacles."""
    from escp_drake.benchmark.instances import make_instance

    _, b, sol, _ = _converged_leocp(make_instance("manipulator", 2).problem)
    checked = 0
    for pool in (b.penalty_rows, b.interval_rows):
        ours = pool.multipliers(sol.result).reshape(-1)
        drake = np.zeros_like(ours)
        drake[pool.rows] = -np.asarray(sol.result.GetDualSolution(pool.binding)).reshape(-1)[: pool.rows.size]
        scale = max(1.0, float(np.abs(drake).max()))
        assert np.abs(ours - drake).max() <= 1e-6 * scale
        checked += int(np.sum(drake > 1e-6))
    assert checked > 0  # some rows are in contact: the multipliers are not trivially zero
