"""The coarse start: grids, the carrying of trajectories between them, and that the fine solve
lands on the same solution from it, in fewer iterations, with the coarse solve accounted for."""

from escp_drake import ConvexSolverParameters
import dataclasses

import numpy as np
import pytest

from escp_drake import EscpParameters, solve
from escp_drake.benchmark.instances import make_instance
from escp_drake.scp.coarse_start import CoarseStartParameters, coarse_grid, coarse_problem, refine, restrict
from escp_drake.examples import torus_arm
from escp_drake.finish.newton import NewtonParameters
from escp_drake.model.pointwise import linear_constraint, torus_rows


def test_restrict_keeps_the_displacement_of_the_controls_and_refine_inverts_it_on_nested_grids():
    rng = np.random.default_rng(0)
    fine, coarse = np.linspace(0.0, 6.0, 121), np.linspace(0.0, 6.0, 25)
    U = rng.standard_normal((120, 3))
    X = np.cumsum(np.vstack([np.zeros((1, 3)), 0.05 * U]), axis=0)  # x' = u, exactly
    Xc, Uc = restrict(fine, X, U, coarse)
    assert np.allclose(Xc, X[::5]) and Uc.shape == (24, 3)
    # the integral of u over each coarse interval is kept, so x' = u still holds on the coarse grid
    assert np.allclose(Xc[0] + np.cumsum(np.diff(coarse)[:, None] * Uc, axis=0), Xc[1:])
    Xf, Uf = refine(coarse, Xc, Uc, fine)
    assert np.allclose(Xf[::5], Xc) and np.array_equal(Uf[::5], Uc) and np.array_equal(Uf[4::5], Uc)
    # a linear trajectory with constant controls goes there and back unchanged
    lin = np.outer(fine, [1.0, -2.0, 0.5])
    const = np.tile([1.0, -2.0, 0.5], (120, 1))
    Xr, Ur = refine(coarse, *restrict(fine, lin, const, coarse), fine)
    assert np.allclose(Xr, lin) and np.allclose(Ur, const)


def test_the_coarse_grid_has_every_pointwise_constraint_on_a_knot():
    problem = torus_arm(seed=0, num_knots=120)
    params = CoarseStartParameters()
    assert coarse_grid(problem, params) == 25  # only the goal, at T
    assert coarse_grid(torus_arm(seed=0, num_knots=40), params) is None  # fewer than 2 x 25 knots
    # a waypoint at T/7 (a knot of the 119 intervals) is a knot of grids with a multiple of 7
    # intervals: 22 knots is the nearest count to 25
    T, n = problem.horizon, problem.system.control_dim
    waypoint = linear_constraint(T / 7, torus_rows(np.zeros(n), 2 * n), name="waypoint")
    with_waypoint = dataclasses.replace(problem, constraints=[waypoint, problem.constraints[-1]])
    assert coarse_grid(with_waypoint, params) == 22
    cp = coarse_problem(with_waypoint, 22, params)
    assert cp.constraint_knots == [3, 21] and cp.discretization == "midpoint" and cp.num_knots == 22
    X, U = with_waypoint.default_guess()
    assert np.allclose(cp.initial_guess[0][[0, -1]], X[[0, -1]]) and cp.initial_guess[1].shape == (21, n)


def test_bad_coarse_start_parameters_name_the_field():
    with pytest.raises(ValueError, match="coarse_start.knots"):
        CoarseStartParameters(knots=2)
    with pytest.raises(ValueError, match="coarse_start.discretization"):
        CoarseStartParameters(discretization="euler")
    with pytest.raises(ValueError, match="coarse_start.min_ratio"):
        CoarseStartParameters(min_ratio=0.5)
    with pytest.raises(ValueError, match="parameters.coarse_start"):
        EscpParameters(coarse_start="yes")


def test_the_arm_among_obstacles_lands_on_the_same_solution_from_the_coarse_start():
    problem = make_instance("manipulator", 0).problem
    direct = solve(problem, EscpParameters(coarse_start=None))
    coarse = solve(problem)
    assert direct.converged and coarse.converged
    assert coarse.coarse is not None and coarse.coarse.converged and coarse.coarse.times.size == 25
    assert coarse.iterations < direct.iterations
    assert abs(coarse.cost - direct.cost) <= 1e-7 * direct.cost
    assert np.abs(coarse.states - direct.states).max() < 1e-5
    assert coarse.dynamics_error < 1e-13 and coarse.manifold_error < 1e-11
    assert coarse.penalty < 1e-9
    phases = coarse.phase_times()
    assert 0.0 < phases["coarse"] < coarse.wall_time
    assert "coarse start's 25 knots" in coarse.summary()


def test_a_coarse_solve_that_does_not_converge_leaves_the_fine_solve_as_it_was():
    problem = make_instance("manipulator", 1).problem
    direct = solve(problem, EscpParameters(coarse_start=None))
    stopped = solve(problem, EscpParameters(coarse_start=CoarseStartParameters(max_iterations=1)))
    assert stopped.coarse is not None and not stopped.coarse.converged
    assert stopped.iterations == direct.iterations and stopped.cost == direct.cost
    assert np.array_equal(stopped.states, direct.states)


def test_an_early_newton_attempt_after_the_coarse_start_finishes_without_a_settled_contact_set():
    problem = make_instance("manipulator", 1).problem
    # the mechanism on the knots' rows alone (the rows between the knots add contacts of their own)
    problem.penalties[0].between_knots = 0
    result = solve(problem)
    assert result.converged and result.finished_by == "newton"
    first = next(r for r in result.attempts("newton") if not r.screened)
    assert first.early and first.success and first.scp_iteration < 1 + NewtonParameters().settled
    # without early attempts the same solve waits for the contact set to settle
    waited = solve(problem, EscpParameters(finishes=(NewtonParameters(early_attempts=0),)))
    assert waited.converged and waited.iterations > result.iterations
    assert not any(r.early for r in waited.attempts("newton"))
    assert abs(waited.cost - result.cost) <= 1e-9 * result.cost


def test_the_loose_tolerances_switch_clarabels_options_and_leave_the_users_own():
    from pydrake.solvers import ClarabelSolver

    from escp_drake.transcription.solvers import make_solver

    cs = make_solver("clarabel", {"tol_gap_abs": 1e-9})
    assert set(cs.tight) == {"tol_feas", "tol_gap_rel"}
    cs.loosen_tolerances(1e-6)
    opts = cs.options.options[ClarabelSolver.id().name()]
    assert opts["tol_feas"] == 1e-6 and opts["tol_gap_rel"] == 1e-6 and opts["tol_gap_abs"] == 1e-9
    cs.loosen_tolerances(None)
    opts = cs.options.options[ClarabelSolver.id().name()]
    assert opts["tol_feas"] == 1e-11 and opts["tol_gap_rel"] == 1e-11
    with pytest.raises(ValueError, match="parameters.convex.loose_tolerance"):
        EscpParameters(convex=ConvexSolverParameters(loose_tolerance=-1.0))
    with pytest.raises(ValueError, match="newton.early_attempts"):
        NewtonParameters(early_attempts=-1)
