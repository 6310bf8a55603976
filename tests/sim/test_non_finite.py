"""Nothing non-finite passes the validation (issue: NaN trajectories), and a diverging replay is a
failed report that names the time, not an exception or a hang."""

import numpy as np
import pytest

from escp_drake import examples
from escp_drake.model.trajectory import Trajectory
from escp_drake.robots.drake_models import example_problem
from escp_drake.scp.parameters import EscpParameters
from escp_drake.scp.escp_solver import solve
from escp_drake.sim.plant_validation import validate_on_plant
from escp_drake.sim.validation import validate


@pytest.fixture(scope="module")
def torus_answer():
    problem = examples.torus_arm(seed=3, n=2, num_knots=20, horizon=4.0)
    result = solve(problem, EscpParameters(coarse_start=None))
    assert result.converged
    return problem, result


def _spoiled(result, field, index, value):
    t, X, U, c = result.times.copy(), result.states.copy(), result.controls.copy(), result.cost
    if field == "cost":
        c = value
    else:
        {"times": t, "states": X, "controls": U}[field][index] = value
    return Trajectory(t, X, U, c)


@pytest.mark.parametrize(
    "field,index,value",
    [
        ("states", (10, 0), np.nan),
        ("states", (3, 1), np.inf),
        ("controls", (5, 1), np.nan),
        ("controls", (0, 0), -np.inf),
        ("times", 4, np.nan),
        ("cost", None, np.nan),
        ("cost", None, np.inf),
    ],
)
def test_any_non_finite_entry_fails_validation_by_name(torus_answer, field, index, value):
    problem, result = torus_answer
    assert validate(problem, result).passed
    report = validate(problem, _spoiled(result, field, index, value))
    assert not report.passed
    assert field in report.failures[0] and "non-finite" in report.failures[0]


def test_non_finite_entries_fail_on_the_plant_too():
    problem, model = example_problem("pendulum", seed=4, num_knots=20)
    X, U = problem.initial_guess
    t = problem.times
    bad = U.copy()
    bad[3, 0] = np.nan
    report = validate_on_plant(problem, Trajectory(t, X, bad, 0.0), model, "torque")
    assert not report.passed and "controls[3, 0]" in report.failures[0]
    worse = X.copy()
    worse[7, 2] = np.inf
    report = validate_on_plant(problem, Trajectory(t, worse, U, 0.0), model, "torque")
    assert not report.passed and "states[7, 2]" in report.failures[0]


def test_a_diverging_plant_replay_is_a_failed_report_naming_the_time():
    """An absurd torque on the pendulum's plant spins it past any bound: the replay stops there."""
    problem, model = example_problem("pendulum", seed=4, num_knots=20)
    X, U = problem.initial_guess
    huge = np.full_like(U, 1e12)
    report = validate_on_plant(problem, Trajectory(problem.times, X, huge, 0.0), model, "torque")
    assert not report.passed
    diverged = [f for f in report.failures if "diverged" in f]
    assert diverged and "at t = " in diverged[0]


def test_a_trajectory_of_the_wrong_shape_or_times_is_refused_by_name(torus_answer):
    problem, result = torus_answer
    t, X, U = result.times, result.states, result.controls
    with pytest.raises(ValueError, match="trajectory.times must increase: times\\[2\\]"):
        Trajectory(np.concatenate([t[:3], t[2:3], t[4:]]), X, U)
    with pytest.raises(ValueError, match="trajectory.states: 3 coordinates per state, the system has 4"):
        validate(problem, Trajectory(t, X[:, :3], U, result.cost))
    with pytest.raises(ValueError, match="trajectory.controls: 1 per control, the system has 2"):
        validate(problem, Trajectory(t, X, U[:, :1], result.cost))
    with pytest.raises(ValueError, match="trajectory.times: 10 knots, the problem has 20"):
        validate(problem, Trajectory(t[:10], X[:10], U[:9], result.cost))
