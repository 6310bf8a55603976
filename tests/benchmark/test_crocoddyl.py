"""Crocoddyl's BoxFDDP as a benchmark method (``crocoddyl-fddp``, an optional extra): it solves an
easy pendulum swing, its answer replays on Drake's plant, and it agrees with escp there."""

import numpy as np
import pytest

from escp_drake import solve
from escp_drake.benchmark.harness import Instance, validate_instance
from escp_drake.model.cost import control_energy
from escp_drake.robots.drake_models import example_problem
from escp_drake.scp.result import ScpResult, Status

crocoddyl = pytest.importorskip("crocoddyl", reason="pip install -e '.[crocoddyl]'")


def test_crocoddyl_fddp_solves_an_easy_pendulum_swing_and_its_answer_validates():
    """A swing to 1 rad (not over the top) in 3 s on 30 knots: BoxFDDP converges, the held controls
    replay on the MultibodyPlant to the goal, stay in the torque box, and cost what escp's answer
    costs to within the terminal weight's slack."""
    from escp_drake.benchmark.crocoddyl_fddp import TERMINAL_WEIGHT, solve_crocoddyl_fddp

    problem, model = example_problem("pendulum", 4, goal_q=np.array([1.0]), horizon=3.0, num_knots=30)
    instance = Instance("pendulum", 4, problem, model)
    out = solve_crocoddyl_fddp(instance, time_limit=120.0)
    assert out.converged and out.dynamics_error < 1e-9
    assert problem.system.control_set.violation(out.controls) == 0.0
    cost = control_energy(problem.steps, out.controls, problem.cost_R)
    figures = (out.iterations, cost, 0.0, out.dynamics_error, 0.0, [])
    as_result = ScpResult(Status.CONVERGED, "", out.times, out.states, out.controls, *figures)
    report = validate_instance(instance, as_result)
    assert report.passed, report.failures
    escp = solve(problem)
    assert escp.converged
    # the goal is a cost for FDDP: its plan stops short of the goal by about grad(cost) / weight
    goal = problem.constraints[-1].evaluate(out.states[-1])[0]
    assert abs(cost - escp.cost) < 1e-2 * escp.cost and 0 < np.max(np.abs(goal)) < 100.0 / TERMINAL_WEIGHT


def test_crocoddyl_fddp_says_which_penalised_rows_it_leaves_out():
    """Crocoddyl's problem has no rows of the instance's SceneGraph: the message names them (the
    replay on the plant checks collisions for every method alike)."""
    import dataclasses

    from escp_drake.benchmark.crocoddyl_fddp import solve_crocoddyl_fddp
    from escp_drake.model.penalty import LinearPenalty

    problem, model = example_problem("pendulum", 4, goal_q=np.array([1.0]), horizon=3.0, num_knots=30)
    speed = LinearPenalty(np.array([[0.0, 0.0, 1.0]]), np.array([10.0]), name="speed limit")
    problem = dataclasses.replace(problem, penalties=[speed])
    out = solve_crocoddyl_fddp(Instance("pendulum", 4, problem, model), time_limit=120.0)
    assert out.converged and "the penalised rows (speed limit) are not modelled" in out.message
