"""Screened LEOCP terms: penalty rows (escp_drake/penalty_rows.py) and trust-region cones (leocp.py).
The solution with them screened is the one with every term in the program."""

import numpy as np
import pytest

from escp_drake import GustoParameters
from escp_drake.gusto import GustoSolver
from escp_drake.systems.spacecraft import spacecraft_problem


def _run(problem, screen, iterations=4, cones=True):
    solver = GustoSolver(problem, GustoParameters(newton=None, max_iterations=iterations))
    solver.builder.penalty_rows.screen = screen
    solver.builder.screen_trust_region = cones
    return solver.solve(), solver.builder.penalty_rows


@pytest.fixture(scope="module")
def problem():
    return spacecraft_problem(seed=1)[0]


@pytest.mark.parametrize("screen", [0.05, 1e-9], ids=["default screen", "nearly every row left out"])
def test_screened_rows_give_the_solution_with_every_row(problem, screen):
    full, pool_full = _run(problem, np.inf, cones=False)
    assert pool_full.rows.size == problem.num_knots * pool_full.P  # screen inf: every row in the pool
    screened, pool = _run(problem, screen)
    assert pool.rows.size < pool_full.rows.size
    assert [r.accepted for r in screened.history] == [r.accepted for r in full.history]
    assert np.abs(screened.states - full.states).max() < 1e-6
    for a, b in zip(screened.history, full.history):
        assert abs(a.leocp_cost - b.leocp_cost) <= 1e-7 * abs(b.leocp_cost)
    # the hinge multipliers of the rows left out are zero, and those of the rows in agree
    assert np.abs(screened.duals.penalties - full.duals.penalties).max() < 1e-5 * max(1.0, full.duals.penalties.max())


def test_screened_trust_region_cones_give_the_solution_with_every_cone(problem):
    full, _ = _run(problem, np.inf, iterations=8, cones=False)
    solver = GustoSolver(problem, GustoParameters(newton=None, max_iterations=8))
    screened = solver.solve()
    assert len(solver.builder.tr_bindings) < problem.num_knots - 1  # cones were left out
    assert [r.accepted for r in screened.history] == [r.accepted for r in full.history]
    assert np.abs(screened.states - full.states).max() < 1e-6
    for a, b in zip(screened.history, full.history):
        assert abs(a.leocp_cost - b.leocp_cost) <= 1e-7 * abs(b.leocp_cost)


def test_a_screened_leocp_the_solver_fails_on_is_solved_again_with_every_term():
    """With the quaternion norm penalised (scp-penalty) Clarabel failed on the screened LEOCP at
    iteration 2 (NumericalError) and solved the full one."""
    from escp_drake import Problem, Status
    from escp_drake.benchmark.methods import ManifoldPenalty, manifold_groups

    p = spacecraft_problem(seed=0)[0]
    pen = ManifoldPenalty(manifold_groups(p.system), p.system.state_dim)
    q = Problem(p.system, p.horizon, p.num_knots, p.x0, p.constraints, cost=p.cost,
                penalties=list(p.penalties) + [pen], initial_guess=p.initial_guess)
    solver = GustoSolver(q, GustoParameters(newton=None, max_iterations=4))
    result = solver.solve()
    assert result.status is not Status.SOLVER_FAILURE, result.message
    assert result.iterations == 4 and solver.builder.solve_count > 4
