"""Every documented bad input gives a ValueError naming the field, before any work starts;
a failing subproblem or an exhausted budget ends the solve with a status and the last good iterate."""

from escp_drake import ConvexSolverParameters, NewtonParameters, GustoParameters
import numpy as np
import pytest

from escp_drake import (
    Ball,
    ControlSet,
    Cost,
    EscpParameters,
    EscpSolver,
    PointwiseConstraint,
    Problem,
    Status,
    linear_constraint,
    solve,
    torus_rows,
)
from escp_drake.model.manifolds import torus_embed
from escp_drake.systems import torus_kinematics

from conftest import torus_problem

N_J = 3
SYS = torus_kinematics(N_J, 1.0)
X0 = torus_embed(np.zeros(N_J))
GOAL = linear_constraint(10.0, torus_rows(np.ones(N_J), 2 * N_J))


def make(**over):
    kw = dict(system=SYS, horizon=10.0, num_knots=11, x0=X0, constraints=[GOAL])
    kw.update(over)
    return Problem(**kw)


@pytest.mark.parametrize(
    "over, match",
    [
        (dict(x0=X0 * 1.01), r"problem\.x0 is off the manifold"),
        (dict(x0=X0[:-1]), r"problem\.x0 must have shape \(6,\)"),
        (dict(x0=np.where(np.arange(6) == 2, np.nan, X0)), r"problem\.x0 contains a non-finite value nan"),
        (dict(x0=np.where(np.arange(6) == 1, np.inf, X0)), r"problem\.x0 contains a non-finite value inf"),
        (dict(horizon=0.0), r"problem\.horizon must be finite and > 0, got 0\.0"),
        (dict(horizon=-3.0), r"problem\.horizon .* got -3\.0"),
        (dict(horizon=float("nan")), r"problem\.horizon"),
        (dict(num_knots=1), r"problem\.num_knots must be at least 2, got 1"),
        (dict(num_knots=3.5), r"problem\.num_knots must be an integer"),
        (dict(constraints=[]), r"problem\.constraints is empty"),
        (
            dict(constraints=[linear_constraint(12.0, torus_rows(np.ones(N_J), 6))]),
            r"constraints\[0\]\.time = 12\.0 is outside \(0, T\]",
        ),
        (
            dict(constraints=[linear_constraint(0.0, torus_rows(np.ones(N_J), 6))]),
            r"constraints\[0\]\.time = 0\.0 is outside",
        ),
        (
            dict(
                constraints=[
                    linear_constraint(6.0, torus_rows(np.ones(N_J), 6)),
                    linear_constraint(4.0, torus_rows(np.ones(N_J), 6)),
                ]
            ),
            r"constraints\[1\]\.time = 4\.0 is not after the previous time 6\.0",
        ),
        (
            dict(constraints=[linear_constraint(4.5, torus_rows(np.ones(N_J), 6)), GOAL]),
            r"constraints\[0\]\.time = 4\.5 is not a knot time",
        ),
        (
            dict(constraints=[linear_constraint(10.0, torus_rows(np.ones(2), 4))]),
            r"constraints\[0\]\.matrix has 4 columns",
        ),
        (dict(discretization="euler"), r"problem\.discretization must be one of .* got 'euler'"),
        (dict(goal_tolerance=0.0), r"problem\.goal_tolerance must be finite and > 0, got 0\.0"),
        (dict(goal_tolerance="tight"), r"problem\.goal_tolerance must be a number or None, got 'tight'"),
        (dict(cost=Cost(R=-np.eye(N_J))), r"cost\.R must be symmetric positive definite"),
        (dict(cost=Cost(R=np.eye(2))), r"cost\.R must have shape \(3, 3\)"),
        (
            dict(initial_guess=(np.zeros((11, 6)), np.zeros((9, 3)))),
            r"initial_guess\[1\] \(controls\) must have shape \(10, 3\)",
        ),
        (
            dict(initial_guess=(np.full((11, 6), np.nan), np.zeros((10, 3)))),
            r"initial_guess\[0\] \(states\) contains a non-finite",
        ),
    ],
)
def test_problem_errors_name_the_field(over, match):
    with pytest.raises(ValueError, match=match):
        make(**over)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            dict(dim=2, lower=[0.0, 1.0], upper=[1.0, 0.0]),
            r"control_set is empty: lower\[1\] = 1\.0 > upper\[1\] = 0\.0",
        ),
        (dict(dim=2, lower=[0.0, 0.0, 0.0]), r"control_set\.lower must have shape \(2,\)"),
        (dict(dim=2, upper=[np.nan, 1.0]), r"control_set\.upper contains NaN"),
        (dict(dim=0), r"control_set\.dim must be a positive integer"),
        (dict(dim=2, balls=[Ball((0, 2), 1.0)]), r"control_set\.balls\[0\]\.indices = \(0, 2\)"),
        (dict(dim=2, balls=[Ball((0, 0), 1.0)]), r"control_set\.balls\[0\]\.indices"),
        (dict(dim=2, balls=[Ball((), 1.0)]), r"control_set\.balls\[0\]\.indices is empty"),
        (dict(dim=2, balls=[Ball((0, 1), 0.0)]), r"control_set\.balls\[0\]\.radius must be finite and > 0, got 0\.0"),
        (dict(dim=2, balls=[Ball((0, 1), -1.0)]), r"radius must be finite and > 0, got -1\.0"),
    ],
)
def test_control_set_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ControlSet(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            dict(convex=ConvexSolverParameters(name="gurobi_nope")),
            r"parameters\.convex\.name = 'gurobi_nope' is not a known",
        ),
        (
            dict(convex=ConvexSolverParameters(name="gurobi")),
            r"parameters\.convex\.name = 'gurobi' is not available here",
        ),
        (
            dict(convex=ConvexSolverParameters(name="osqp"), gusto=GustoParameters(trust_region="penalty")),
            r"trust_region = 'penalty' needs a conic solver",
        ),
        (dict(gusto=lambda: GustoParameters(trust_region="box")), r"parameters\.gusto\.trust_region must be one of"),
        (
            dict(gusto=lambda: GustoParameters(delta0=-1.0)),
            r"parameters\.gusto\.delta0 must be finite and > 0, got -1\.0",
        ),
        (dict(gusto=lambda: GustoParameters(rho0=0.9, rho1=0.1)), r"parameters\.gusto\.rho0 = 0\.9 and rho1 = 0\.1"),
        (dict(gusto=lambda: GustoParameters(beta_fail=1.5)), r"parameters\.gusto\.beta_fail must be in \(0, 1\)"),
        (
            dict(gusto=lambda: GustoParameters(max_iterations=0)),
            r"parameters\.gusto\.max_iterations must be a positive integer",
        ),
        (dict(time_limit=-1.0), r"parameters\.time_limit must be > 0"),
        (dict(finishes=lambda: (NewtonParameters(), 3)), r"parameters\.finishes\[1\] must be finish parameters"),
        (
            dict(gusto=ConvexSolverParameters()),
            r"parameters\.gusto must be GustoParameters, got ConvexSolverParameters",
        ),
    ],
)
def test_parameter_and_solver_errors(kwargs, match):
    """Each error names its field; a group's own checks run when the group is made (the lambdas)."""
    problem = make()
    with pytest.raises(ValueError, match=match):
        EscpSolver(problem, EscpParameters(**{k: v() if callable(v) else v for k, v in kwargs.items()}))


def test_ball_control_set_with_a_qp_solver_is_refused():
    from escp_drake.examples import attitude_slew

    problem = attitude_slew(seed=0, num_knots=10)
    with pytest.raises(ValueError, match=r"system\.control_set has Euclidean balls.*'osqp'"):
        EscpSolver(
            problem,
            EscpParameters(gusto=GustoParameters(trust_region="quadratic"), convex=ConvexSolverParameters(name="osqp")),
        )


def test_infeasible_subproblem_ends_with_a_status_and_the_last_good_iterate():
    # joints limited to 1e-3 rad/s cannot travel 1 rad in 10 s: the first LEOCP is infeasible
    problem = make(system=torus_kinematics(N_J, 1e-3))
    X_guess, U_guess = problem.default_guess()
    result = solve(problem, EscpParameters(gusto=GustoParameters(virtual_control=False)))
    assert result.status is Status.SOLVER_FAILURE
    assert "Infeasible" in result.message or "infeasible" in result.message
    assert np.array_equal(result.states, X_guess) and np.array_equal(result.controls, U_guess)
    assert result.iterations == 1 and "solver failed" in result.history[-1].note
    # with the virtual controls (the default) the LEOCPs are feasible, and the unreachable goal shows
    # as virtual controls that no omega drives to zero
    elastic = solve(problem)
    assert elastic.status is Status.OMEGA_MAX_EXCEEDED and "could not be met" in elastic.message
    assert elastic.history[-1].slack > 1e-3


def test_iteration_limit_returns_the_last_accepted_iterate():
    problem, _, _ = torus_problem(seed=3)
    ok = solve(problem, EscpParameters(gusto=GustoParameters(max_iterations=7), finishes=()))
    assert ok.status is Status.ITERATION_LIMIT
    accepted = [r for r in ok.history if r.accepted]
    assert accepted
    assert ok.manifold_error == pytest.approx(accepted[-1].manifold_error)


def test_time_limit_status():
    problem, _, _ = torus_problem(seed=3)
    result = solve(problem, EscpParameters(time_limit=1e-9))
    assert result.status is Status.TIME_LIMIT
    assert np.array_equal(result.states, problem.default_guess()[0])


@pytest.mark.filterwarnings("ignore:invalid value encountered in log")
def test_non_finite_dynamics_at_the_guess_is_refused():
    from escp_drake import EmbeddedSystem

    bad = EmbeddedSystem(
        "bad",
        2,
        1,
        lambda x, u: np.array([np.log(x[0] - 2.0) * u[0], 0.0 * x[1]]),
        lambda X: np.zeros(np.shape(X)[:-1] + (0,)),
        ControlSet(dim=1),
    )
    problem = Problem(bad, 1.0, 3, np.zeros(2), [PointwiseConstraint(1.0, matrix=np.eye(2), offset=np.ones(2))])
    with pytest.raises(ValueError, match=r"not finite at the initial guess"):
        solve(problem)


def test_system_errors():
    from escp_drake import EmbeddedSystem

    with pytest.raises(ValueError, match=r"system\.state_dim must be a positive integer"):
        EmbeddedSystem("s", 0, 1, lambda x, u: x, lambda X: X, ControlSet(dim=1))
    with pytest.raises(ValueError, match=r"system\.control_set\.dim = 2 does not match control_dim = 1"):
        EmbeddedSystem("s", 2, 1, lambda x, u: x, lambda X: X, ControlSet(dim=2))


def test_a_guess_the_gauss_step_cannot_take_is_refused_by_name():
    """x' = x^2 + u at x = 2, u = 5 with 5 s steps: the stage equations K_i = (x + h sum_j a_ij K_j)^2 + u
    have no real solution there (for one stage, K = (x + c K)^2 + u needs 4 c (x + c u) <= 1)."""
    from escp_drake import EmbeddedSystem

    stiff = EmbeddedSystem(
        "stiff",
        1,
        1,
        lambda x, u: np.array([x[0] ** 2 + u[0]]),
        lambda X: np.zeros(np.shape(X)[:-1] + (0,)),
        ControlSet(dim=1),
    )
    goal = PointwiseConstraint(10.0, matrix=np.eye(1), offset=-np.ones(1))
    guess = (np.full((3, 1), 2.0), np.full((2, 1), 5.0))
    problem = Problem(stiff, 10.0, 3, np.array([2.0]), [goal], discretization="gauss2", initial_guess=guess)
    with pytest.raises(ValueError, match=r"problem\.initial_guess: gauss2: the stage equations did not converge"):
        solve(problem)
