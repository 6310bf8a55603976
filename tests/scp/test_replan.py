"""Replanning on the same program: a shifted warm start, a shrinking horizon, no rebuild."""

import numpy as np

from escp_drake import EscpParameters, EscpSolver
from escp_drake.robots.spacecraft import spacecraft_problem


def _shifted(result, k, x0, horizon, num_knots):
    """The plan from knot k on, resampled on ``num_knots`` knots over ``horizon`` (quaternion renormalised)."""
    t, X, U = result.times, result.states, result.controls
    tn = t[k] + np.linspace(0.0, horizon, num_knots)
    Xg = np.array([np.interp(tn, t, X[:, j]) for j in range(X.shape[1])]).T
    Xg[:, 6:10] /= np.linalg.norm(Xg[:, 6:10], axis=1, keepdims=True)
    Xg[0] = x0
    idx = np.minimum(np.searchsorted(t, tn[:-1], side="right") - 1, len(U) - 1)
    return Xg, U[idx]


def test_a_warm_replan_reuses_the_program_and_takes_fewer_iterations_than_a_cold_solve():
    problem, _ = spacecraft_problem(seed=4)
    solver = EscpSolver(problem)
    first = solver.solve()
    assert first.converged
    prog, variables = solver.prog, solver.prog.num_vars()
    k = 2
    x0 = first.states[k].copy()
    x0[3:6] += 0.002  # a push
    horizon = problem.horizon - first.times[k]
    warm = solver.replan(x0, _shifted(first, k, x0, horizon, problem.num_knots), horizon=horizon)
    assert solver.prog is prog and solver.prog.num_vars() == variables  # the same program, no rebuild
    assert warm.converged and warm.finished_by == "newton"  # its finish was not switched off
    assert np.allclose(warm.states[0], x0) and abs(warm.times[-1] - horizon) < 1e-12
    cold_problem = problem.retimed(horizon, x0=x0, initial_guess=None)
    assert cold_problem.constraints[0].time == horizon and cold_problem.horizon == horizon
    cold = EscpSolver(cold_problem).solve()
    assert cold.converged
    cold_iterations = cold.iterations + (cold.coarse.iterations if cold.coarse is not None else 0)
    assert warm.iterations < cold_iterations
    assert abs(warm.cost - cold.cost) <= 1e-8 * cold.cost  # the same answer
    # and a second solve of one EscpSolver keeps its finishes: the cones a solve adds are its own
    again = EscpSolver(problem, EscpParameters(coarse_start=None))
    again.solve()
    assert again.user_terms() == 0 and again.solve().finished_by == "newton"
