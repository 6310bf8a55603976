"""Drake's DirectCollocation as the benchmark's ``drake-dircol-*`` methods on the swing-up plants,
and the first-order-hold replay on the plant that validates it."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from escp_drake import EscpParameters
from escp_drake.benchmark import METHODS, run_benchmark
from escp_drake.benchmark.harness import validate_instance
from escp_drake.model.cost import control_energy, interval_means
from escp_drake.benchmark.instances import Instance, check_robot_and_guess, make_instance
from escp_drake.robots.drake_models import example_problem
from escp_drake.sim.plant_validation import simulate_plant


def _easy_pendulum() -> Instance:
    """The pendulum from near rest to 0.5 rad at rest in 2 s: no obstacles, and 0.5 rad is held by
    less than the 3 N m bound, so the bound need not be active."""
    p, m = example_problem("pendulum", seed=3, goal_q=np.array([0.5]), horizon=2.0, num_knots=30)
    return Instance("pendulum", 3, p, m)


@pytest.fixture(scope="module")
def easy():
    return _easy_pendulum()


@pytest.fixture(scope="module", params=["drake-dircol-snopt", "drake-dircol-ipopt"])
def solved(request, easy):
    return request.param, METHODS[request.param](easy, EscpParameters(time_limit=60.0))


def _as_result(problem, out):
    return SimpleNamespace(
        times=out.times,
        states=out.states,
        controls=out.controls,
        cost=control_energy(problem.steps, out.controls, problem.cost_R, out.hold),
    )


def test_dircol_solves_an_easy_instance_and_its_first_order_hold_replay_validates(solved, easy):
    name, out = solved
    p = easy.problem
    assert out.converged, (name, out.message)
    assert out.hold == "foh" and out.controls.shape == (p.num_knots, 1)
    assert out.dynamics_error < 1e-6  # the collocation constraints met
    assert p.system.manifold_error(out.states) < 1e-14  # joint angles embedded on the circle
    q_end = np.arctan2(out.states[-1, 1], out.states[-1, 0])
    assert abs(q_end - 0.5) < 1e-8 and abs(out.states[-1, 2]) < 1e-8
    report = validate_instance(easy, _as_result(p, out), out.hold)
    assert report.passed, report.failures
    # the plant under the first-order hold follows the collocation's knots to its own accuracy
    assert report.knot_deviation < 1e-3
    # held at its interval means instead, the same input leaves them by far more
    held = simulate_plant(easy.robot, "torque", out.times, interval_means(out.controls, "foh"), p.x0)
    assert np.max(np.abs(held.knot_states - out.states)) > 3.0 * report.knot_deviation


def test_the_tasks_goal_tolerance_bounds_the_validation(solved, easy):
    _, out = solved
    strict = dataclasses.replace(easy, problem=dataclasses.replace(easy.problem, goal_tolerance=1e-12))
    report = validate_instance(strict, _as_result(strict.problem, out), out.hold)
    assert report.goal_tolerance == 1e-12
    assert any(f.startswith("goal error") for f in report.failures), report.failures


def test_a_first_order_hold_of_equal_knot_values_is_the_zero_order_hold(easy):
    p, model = easy.problem, easy.robot
    U = np.full((p.num_knots - 1, 1), 1.7)
    zoh = simulate_plant(model, "torque", p.times, U, p.x0)
    foh = simulate_plant(model, "torque", p.times, np.vstack([U, U[-1:]]), p.x0, hold="foh")
    # two integrations at 1e-11 (relative, per step) of the same flow, stepped differently
    assert np.max(np.abs(foh.knot_states - zoh.knot_states)) < 1e-8
    assert np.max(np.abs(foh.states - zoh.states)) < 1e-8


def test_a_first_order_hold_needs_a_value_at_every_knot(easy):
    p = easy.problem
    with pytest.raises(ValueError, match=r"controls: foh needs 30 rows on 30 knots, got 29"):
        simulate_plant(easy.robot, "torque", p.times, np.zeros((29, 1)), p.x0, hold="foh")
    with pytest.raises(ValueError, match=r"hold 'foh' replays torques"):
        simulate_plant(easy.robot, "kinematic", p.times, np.zeros((30, 1)), p.x0[:2], hold="foh")


def test_control_energy_is_the_integral_of_the_held_input():
    rng = np.random.default_rng(4)
    h = rng.uniform(0.1, 0.5, 6)
    U = rng.normal(size=(7, 2))
    L = rng.normal(size=(2, 2))
    R = L @ L.T + np.eye(2)
    # u linear on each interval: Simpson's rule is exact for the quadratic u' R u
    a, b = U[:-1], U[1:]
    m = 0.5 * (a + b)
    quad = [np.einsum("ki,ij,kj->k", w, R, w) for w in (a, m, b)]
    simpson = float(np.sum(h * (quad[0] + 4.0 * quad[1] + quad[2]) / 6.0))
    assert control_energy(h, U, R, "foh") == pytest.approx(simpson, rel=1e-13)
    held = U[:-1]
    by_hand = float(np.sum(h * np.einsum("ki,ij,kj->k", held, R, held)))
    assert control_energy(h, held, R, "zoh") == pytest.approx(by_hand)
    assert np.array_equal(interval_means(U, "foh"), m)
    with pytest.raises(ValueError, match=r"hold must be one of \('zoh', 'foh'\), got 'cubic'"):
        control_energy(h, U, R, "cubic")


def test_the_swing_up_instances_are_seeded_and_have_one_guess():
    i1, i2 = make_instance("cart-pole", 82003), make_instance("cart-pole", 82003)
    assert np.array_equal(i1.problem.x0, i2.problem.x0)
    assert not np.array_equal(i1.problem.x0, make_instance("cart-pole", 82004).problem.x0)
    assert i1.problem.instance.robot == "cart-pole" and i1.problem.goal_tolerance == 0.05
    assert np.allclose(i1.problem.instance.goal, [0.0, np.pi, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"--init straight: the acrobot swing-up starts from its zero-control guess"):
        check_robot_and_guess("acrobot", "straight")


def test_dircol_on_a_robot_that_is_not_a_plant_is_a_recorded_failure():
    (rec,) = run_benchmark("spacecraft", trials=1, seed=0, methods=["drake-dircol-ipopt"], progress=False)
    assert rec["status"] == "error" and rec["success"] is False and "torque-driven MultibodyPlants" in rec["message"]


@pytest.mark.slow
def test_dircol_keeps_the_acrobots_lower_link_off_its_base_at_the_knots():
    """The acrobot's lower link may hit its base; DirectCollocation gets the instance's margin as
    MinimumDistance constraints at the knots, and its answer keeps it there."""
    inst = make_instance("acrobot", 82001)
    margin = inst.problem.penalties[0].margin
    out = METHODS["drake-dircol-ipopt"](inst, EscpParameters(time_limit=60.0))
    assert out.converged, out.message
    q = inst.robot.positions(out.states)
    distances = [inst.robot.collision.min_distance(qk, 1.0) for qk in q]
    assert min(distances) >= margin - 1e-6


def test_the_torque_driven_arm_starts_from_its_route_held_against_gravity():
    """The torque-driven arm's instance: arm_problem's start and goal for the same seed, at rest;
    the guess's torques are those that hold the arm still at each interval's midpoint."""
    from escp_drake.robots.arm import arm_problem

    inst = make_instance("manipulator-torque", 5)
    p, model = inst.problem, inst.robot
    kinematic, _ = arm_problem(seed=5, arm=None, num_knots=p.num_knots, horizon=p.horizon)
    assert np.allclose(p.instance.start[:7], kinematic.instance.start)
    assert np.allclose(p.instance.goal[:7], kinematic.instance.goal)
    assert p.goal_tolerance == 0.01 and np.all(p.instance.start[7:] == 0.0)
    X, U = p.initial_guess
    Q = model.positions(X)
    for k in (0, p.num_knots // 2):
        mid = np.concatenate([model.embedding.embed(0.5 * (Q[k] + Q[k + 1])[None])[0], np.zeros(7)])
        assert np.max(np.abs(p.system.f(mid[None], U[k : k + 1])[0, 14:])) < 1e-9  # no acceleration at rest
    assert np.max(np.abs(U)) > 1.0  # and gravity is felt


def test_a_replay_on_the_plant_stops_at_its_first_collision():
    """The torque-driven arm's guess is not a trajectory of the plant: replayed, the arm drifts
    into an obstacle, and the validation stops there with the collision as its verdict."""
    from escp_drake.sim.plant_validation import validate_on_plant

    inst = make_instance("manipulator-torque", 5)
    p = inst.problem
    X, U = p.initial_guess
    report = validate_on_plant(p, SimpleNamespace(times=p.times, states=X, controls=U, cost=0.0), inst.robot, "torque")
    stopped = report.trajectory.stopped_at
    assert stopped is not None and stopped < p.horizon
    assert report.min_signed_distance < 0.0 and report.goal_error == np.inf
    assert len(report.trajectory.knot_states) < p.num_knots
    assert any("the replay stopped there" in f for f in report.failures), report.failures


@pytest.mark.slow
def test_stage_iterations_stalled_at_rounding_are_not_divergences():
    """On the torque-driven arm (light wrist links, h = 0.17 s) the Gauss stage iteration stalls a
    little above its 1e-14 tolerance at the rounding of the plant's accelerations: such a candidate
    is evaluated, not rejected as diverged, and the solve ends with a status."""
    from escp_drake import GustoParameters, Status, solve

    inst = make_instance("manipulator-torque", 39000)
    result = solve(inst.problem, EscpParameters(gusto=GustoParameters(max_iterations=10)))
    assert result.status is Status.ITERATION_LIMIT
    assert not [h for h in result.history if "stage equations diverged" in h.note]
    assert all(np.isfinite(h.rho) for h in result.history if h.accepted)


def test_a_stage_solve_that_does_not_converge_raises():
    """A step far beyond 1 / |dF/dx| (the pendulum swinging at 10 rad/s over 10 s): Newton's method
    on the stage equations does not converge, and the divergence is named, not returned."""
    from escp_drake.robots.drake_models import example_model
    from escp_drake.robots.plant_system import torque_system
    from escp_drake.transcription import discretization

    system = torque_system(example_model("pendulum"), 3.0)
    X0 = np.array([[np.cos(2.0), np.sin(2.0), 10.0]])
    with pytest.raises(discretization.StageEquationsDiverged, match="did not converge"):
        discretization.gauss2_stages(system, X0, np.array([[0.0]]), np.array([10.0]))
