"""OMPL's RRT-Connect behind the guesses: routes that start and end where asked and are clear all
along, one route per seed, and a model file whose straight line runs through a wall planned round it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from small_models import POINT

from escp_drake import Status, solve  # noqa: E402
from escp_drake.robots.sampling_planner import rrt_connect  # noqa: E402

# a slot: free except the bar |x| < 0.2, |y| < 0.8 of the square [-1, 1]^2
FREE = lambda p: not (abs(p[0]) < 0.2 and abs(p[1]) < 0.8)


def _dense(route: np.ndarray, spacing: float) -> np.ndarray:
    out = [route[0]]
    for p, q in zip(route[:-1], route[1:]):
        n = max(2, int(np.ceil(np.abs(q - p).max() / spacing)) + 1)
        out += [p + s * (q - p) for s in np.linspace(0, 1, n)[1:]]
    return np.array(out)


def test_a_route_round_a_bar_is_clear_and_one_per_seed() -> None:
    a, b = np.array([-0.9, 0.0]), np.array([0.9, 0.0])
    route = rrt_connect(a, b, [-1, -1], [1, 1], FREE, 0.01, seed=5)
    assert route is not None and route.shape[1] == 2
    np.testing.assert_array_equal(route[0], a)
    np.testing.assert_array_equal(route[-1], b)
    assert all(FREE(p) for p in _dense(route, 0.001))  # ten times finer than the planner's checks
    assert np.all(np.abs(route) <= 1.0)
    again = rrt_connect(a, b, [-1, -1], [1, 1], FREE, 0.01, seed=5)
    np.testing.assert_array_equal(route, again)
    # a free straight line is the route itself
    np.testing.assert_array_equal(rrt_connect(a, [-0.5, 0.0], [-1, -1], [1, 1], FREE, 0.01, seed=5), [a, [-0.5, 0]])


def test_bad_ends_and_a_walled_off_goal() -> None:
    with pytest.raises(ValueError, match="the start .* is not free"):
        rrt_connect([0.0, 0.0], [0.9, 0.0], [-1, -1], [1, 1], FREE, 0.01, seed=1)
    with pytest.raises(ValueError, match="the goal .* is outside the bounds"):
        rrt_connect([-0.9, 0.0], [1.5, 0.0], [-1, -1], [1, 1], FREE, 0.01, seed=1)
    walled = lambda p: abs(p[0]) >= 0.2  # no way across x = 0
    assert rrt_connect([-0.9, 0.0], [0.9, 0.0], [-1, -1], [1, 1], walled, 0.01, seed=1, time_limit=0.3) is None


@pytest.mark.slow
def test_a_model_file_through_a_wall_is_planned_round_it_and_validates(tmp_path: Path) -> None:
    from escp_drake.robots.plant_problem import plant_problem, planned_route, straight_line_clear
    from escp_drake.robots.plant_system import load_plant
    from escp_drake.sim.plant_validation import validate_on_plant

    (tmp_path / "point.urdf").write_text(POINT)
    wall = {"type": "box", "size": [0.2, 2.0, 2.0], "position": [0.0, -0.45, 0.5], "orientation": [1, 0, 0, 0]}
    (tmp_path / "wall.json").write_text(json.dumps({"objects": [wall]}))
    model = load_plant(str(tmp_path / "point.urdf"), scene=str(tmp_path / "wall.json"))
    a, b, margin = np.array([-0.6, 0.0, 0.5]), np.array([0.6, 0.0, 0.5]), 0.02
    assert not straight_line_clear(model, a, b, margin)

    route = planned_route(model, a, b, margin, seed=3)
    assert route is not None
    np.testing.assert_array_equal(route[0], a)
    np.testing.assert_array_equal(route[-1], b)
    # clear of the margin at every millimetre of the route, the ends' neighbourhoods aside
    assert min(model.collision.min_distance(q, 0.1) for q in _dense(route, 0.001)) >= margin

    # "auto": the line is blocked, so the guess follows a route
    problem = plant_problem(model, "kinematic", a, b, 4.0, 40, bounds=1.0, margin=margin)
    assert problem.initial_guess is not None
    X = problem.initial_guess[0]
    np.testing.assert_allclose(X[0], problem.x0)
    result = solve(problem)
    assert result.status is Status.CONVERGED
    report = validate_on_plant(problem, result, model, "kinematic")
    assert report.passed, report.failures
    assert report.min_signed_distance >= 0.0


@pytest.mark.slow
def test_the_arms_planned_route_starts_and_ends_right_and_keeps_its_clearance() -> None:
    from escp_drake.benchmark.instances import make_instance
    from escp_drake.robots.arm import joint_planned_route

    instance = make_instance("manipulator", 11, init="plan")
    arm, described = instance.robot, instance.problem.instance
    a, b = described.start, described.goal
    route = joint_planned_route(arm, a, b, 0.02, 11)
    assert route is not None and len(route) > 2  # the instances' straight lines collide
    np.testing.assert_array_equal(route[0], a)
    np.testing.assert_array_equal(route[-1], b)
    assert np.all(route >= arm.lower) and np.all(route <= arm.upper)
    # every 0.005 rad along it: clear of the margin (its vertices of margin + 1 cm)
    assert min(arm.collision.min_distance(q, 0.1) for q in _dense(route, 0.005)) >= 0.02
    # the instance's guess follows this route from its start to its goal
    from escp_drake.model.manifolds import torus_embed

    X = instance.problem.initial_guess[0]
    np.testing.assert_allclose(X[0], torus_embed(a), atol=1e-12)
    np.testing.assert_allclose(X[-1], torus_embed(b), atol=1e-12)
