"""EscpPlanner in diagrams the tests build themselves: closing the loop, fallbacks, statistics."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource

from escp_drake import Problem, linear_constraint
from escp_drake.control.planner import EscpPlanner, replan_parameters, replan_statistics
from escp_drake.model.pointwise import euclidean_rows
from escp_drake.sim.simulation import EmbeddedDynamics
from escp_drake.systems import double_integrator

GOAL = np.array([1.0, -0.5, 0.0, 0.0])  # position, velocity of a planar point mass


def _diagram(period, push, budget=0.5, fallback="last_plan", brake=None, first_budget=30.0, state_map=None):
    """A 1 kg point mass in the plane, pushed by a constant force the planner does not know,
    planned 0 -> GOAL in 6 s with |f| <= 2 N; returns (diagram, plant, planner)."""
    system = double_integrator(2, mass=1.0, force_limit=2.0)
    problem = Problem(system, 6.0, 31, np.zeros(4), [linear_constraint(6.0, euclidean_rows(GOAL, 4))])
    builder = DiagramBuilder()
    plant = builder.AddSystem(EmbeddedDynamics(system))  # the "plant": the same equations, plus the push
    planner = builder.AddSystem(
        EscpPlanner(
            problem,
            4,
            state_map or (lambda s: s),
            period,
            budget=budget,
            first_budget=first_budget,
            fallback=fallback,
            brake=brake,
            params=replan_parameters(),
            min_horizon=1.0,
        )
    )
    adder = builder.AddSystem(Adder(2, 2))
    force = builder.AddSystem(ConstantVectorSource(np.asarray(push, dtype=float)))
    builder.Connect(planner.GetOutputPort("control"), adder.get_input_port(0))
    builder.Connect(force.get_output_port(), adder.get_input_port(1))
    builder.Connect(adder.get_output_port(), plant.get_input_port(0))
    builder.Connect(plant.get_output_port(0), planner.GetInputPort("state"))
    return builder.Build(), plant, planner


def _state(plant, root_context) -> np.ndarray:
    return plant.GetMyContextFromRoot(root_context).get_continuous_state_vector().CopyToVector()


def _loop(period, push, budget=0.5, fallback="last_plan", brake=None, end=8.0):
    """The point mass of _diagram simulated to ``end``; returns (final state, planner, root context)."""
    diagram, plant, planner = _diagram(period, push, budget, fallback, brake)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(end)
    context = simulator.get_context()
    return _state(plant, context), planner, context


def test_the_closed_loop_reaches_the_goal_where_the_first_plan_replayed_misses_it():
    push = [0.15, 0.1]
    closed, planner, context = _loop(0.4, push)
    opened, _, _ = _loop(100.0, push)  # one plan at t = 0, replayed
    # the push moves the mass about a / 2 period^2 (1.4 cm) between replans, which then correct it
    assert np.linalg.norm(closed[:2] - GOAL[:2]) < 0.06 and np.linalg.norm(closed[2:]) < 0.1
    assert np.linalg.norm(opened[:2] - GOAL[:2]) > 0.5
    records = planner.records(context)
    assert len(records) == 20 and all(r.status == "converged" and not r.fallback for r in records)
    stats = replan_statistics(records)
    assert stats["replans"] == 20 and stats["fallbacks"] == 0 and stats["p50"] > 0
    plan = planner.GetOutputPort("plan").Eval(planner.GetMyContextFromRoot(context))
    assert plan.size == 31 * 4


def test_a_replan_over_budget_takes_the_fallback_and_the_loop_goes_on():
    # a budget no solve meets: after the first (cold) plan, every replan runs over and falls back
    last, planner, context = _loop(0.4, [0.0, 0.0], budget=1e-6)
    records = planner.records(context)
    assert len(records) == 20 and not records[0].fallback and all(r.fallback for r in records[1:])
    # "last_plan": the first plan is followed to its end: undisturbed, it lands at the goal (to the
    # error of the Simulator's default integrator, which steps across the held controls' switches)
    assert np.linalg.norm(last[:2] - GOAL[:2]) < 1e-2
    # "brake": a damper takes over at once and the mass stops short of the goal
    braked, planner, context = _loop(0.4, [0.0, 0.0], budget=1e-6, fallback="brake", brake=lambda x: -2.0 * x[2:])
    assert np.linalg.norm(braked[2:]) < 0.05 and np.linalg.norm(braked[:2] - GOAL[:2]) > 0.3
    problem = Problem(double_integrator(2), 6.0, 31, np.zeros(4), [linear_constraint(6.0, euclidean_rows(GOAL, 4))])
    with pytest.raises(ValueError, match="fallback must be one of"):
        EscpPlanner(problem, 4, lambda s: s, 1.0, fallback="pray")
    with pytest.raises(ValueError, match="period must be finite and > 0"):
        EscpPlanner(problem, 4, lambda s: s, 0.0)


@pytest.mark.slow
def test_the_flyer_in_closed_loop_around_drakes_floating_body():
    """Instance 3 of the flyer, Drake's free body 5 % heavier than the planner's model and pushed:
    the closed loop ends at the goal, clear of the module; the first plan replayed does not."""
    from escp_drake.control.spacecraft_loop import spacecraft_closed_loop

    # a budget near the period: the loop's behaviour is tested, not this machine's speed (at the
    # default 0.4 s a loaded machine's slow replans fall back, and the flyer misses the goal)
    closed = spacecraft_closed_loop(seed=3, budget=0.9)
    opened = spacecraft_closed_loop(seed=3, closed=False)
    assert closed.success and closed.min_signed_distance >= 0.0
    assert closed.statistics["replans"] == 60 and closed.statistics["p50"] is not None
    assert not opened.success and opened.position_error > 0.5


def test_the_unicycle_dodges_a_moving_disc_that_its_first_plan_hits():
    """A disc crossing the car's way on a bending path, the car's actuators 5 % weak: the planner
    sees the disc (centre and velocity) through its obstacles port and predicts it at constant
    velocity; replanning, the car reaches its goal pose clear of the disc, and the first plan
    replayed hits it."""
    from escp_drake.control.moving_discs import MovingDiscsPenalty, unicycle_closed_loop

    closed = unicycle_closed_loop(seed=0)
    opened = unicycle_closed_loop(seed=0, closed=False)
    assert closed.success and closed.min_clearance >= 0.0 and closed.statistics["replans"] == 32
    assert opened.min_clearance < 0.0 and not opened.reached
    # the penalty's rows against differences, at predicted centres
    pen = MovingDiscsPenalty(np.array([0.5]))
    pen.see(1.0, 4.0, np.array([1.0, 2.0, 0.3, -0.2]))
    X = np.random.default_rng(0).standard_normal((9, 4))
    G, J = pen.evaluate(X)
    t = 1.0 + np.linspace(0.0, 4.0, 9)
    c = np.array([1.0, 2.0]) + (t - 1.0)[:, None] * np.array([0.3, -0.2])
    assert np.allclose(G[:, 0], 0.55 - np.linalg.norm(X[:, :2] - c, axis=1))
    e = np.zeros(4)
    e[1] = 1e-6
    assert np.allclose((pen.evaluate(X + e)[0] - pen.evaluate(X - e)[0]) / 2e-6, J[:, :, 1], atol=1e-7)


@pytest.mark.slow
def test_the_arm_replans_around_a_ball_crossing_its_path():
    """A ball crossing the first plan's hand path, the joints 5 % slower than commanded: the closed
    loop ends at the goal configuration clear of the ball and the shelves; the first plan replayed
    ends off the goal."""
    from escp_drake.control.arm_loop import arm_closed_loop

    closed = arm_closed_loop(seed=1)
    opened = arm_closed_loop(seed=1, closed=False)
    assert closed.success and closed.min_clearance >= 0.0 and closed.min_scene_distance >= 0.0
    assert not opened.reached and opened.goal_error > 0.1


def test_each_context_plans_as_if_alone_a_second_simulator_a_reset_and_two_in_turn():
    """What a replan depends on lives in the context: after one Simulator has run, a second on the
    same diagram, the first reset to t = 0, and two contexts advanced 0.5 s in turn each end where
    one context alone ends."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags

    def fixed_step(simulator):  # an integrator without step-size history: a reset then repeats a run exactly
        ResetIntegratorFromFlags(simulator, "runge_kutta2", 0.01)
        return simulator

    push = [0.15, 0.1]
    diagram, plant, planner = _diagram(0.4, push)
    first = fixed_step(Simulator(diagram))
    first.AdvanceTo(4.0)
    alone = _state(plant, first.get_context())
    assert np.linalg.norm(alone[:2] - GOAL[:2]) < 0.5  # on its way (the goal is at 6 s)

    second = fixed_step(Simulator(diagram))
    second.AdvanceTo(4.0)
    np.testing.assert_allclose(_state(plant, second.get_context()), alone, atol=1e-6)
    assert all(r.status == "converged" for r in planner.records(second.get_context()))

    context = first.get_mutable_context()  # a reset: t = 0, the default state, initialised
    context.SetTime(0.0)
    diagram.SetDefaultContext(context)
    first.Initialize()
    first.AdvanceTo(4.0)
    np.testing.assert_allclose(_state(plant, first.get_context()), alone, atol=1e-6)

    # advanced in steps of 0.5 s, the integrator's last step before each stop differs from one run to
    # 4 s: the reference is one context alone advanced the same way
    steps = np.arange(0.5, 4.01, 0.5)
    one = fixed_step(Simulator(diagram))
    for t in steps:
        one.AdvanceTo(t)
    alone = _state(plant, one.get_context())
    a, b = fixed_step(Simulator(diagram)), fixed_step(Simulator(diagram))
    for t in steps:
        a.AdvanceTo(t)
        b.AdvanceTo(t)
    for sim in (a, b):
        np.testing.assert_allclose(_state(plant, sim.get_context()), alone, atol=1e-6)
        assert not any("warm-start" in r.status for r in planner.records(sim.get_context()))


def test_a_failed_first_solve_is_tried_cold_again_at_the_next_replan():
    """No plan after the first replan (its budget no solve meets): the next replans try cold again
    (a solve each, stopped by its time limit), never "no plan to warm-start from"."""
    diagram, plant, planner = _diagram(0.4, [0.0, 0.0], first_budget=1e-6)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(2.0)
    records = planner.records(simulator.get_context())
    assert len(records) == 5 and all(r.fallback and r.status == "time_limit" for r in records)


def test_a_non_finite_measurement_is_a_fallback_step_on_a_manifold_system():
    """A NaN from the sensor of a two-joint arm on the torus (where the projection onto the manifold
    would fail in an SVD) is a failed replan (the fallback), not an exception out of AdvanceTo, and
    the next finite measurement plans again."""
    from escp_drake.model.manifolds import torus_embed
    from escp_drake.systems.torus import torus_kinematics

    system = torus_kinematics(2, velocity_limit=1.0)
    goal = torus_embed(np.array([1.0, -0.5]))
    problem = Problem(system, 4.0, 21, torus_embed(np.zeros(2)), [linear_constraint(4.0, euclidean_rows(goal, 4))])
    calls = [0]

    def flaky(x):
        calls[0] += 1
        return np.full(4, np.nan) if calls[0] in (3, 4) else x

    builder = DiagramBuilder()
    plant = builder.AddSystem(EmbeddedDynamics(system))
    planner = builder.AddSystem(EscpPlanner(problem, 4, flaky, 0.4, params=replan_parameters(), min_horizon=1.0))
    builder.Connect(planner.GetOutputPort("control"), plant.get_input_port(0))
    builder.Connect(plant.get_output_port(0), planner.GetInputPort("state"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()).SetContinuousState(problem.x0)
    simulator.AdvanceTo(2.0)
    records = planner.records(simulator.get_context())
    assert any(r.fallback and "not finite" in r.status for r in records)
    assert records[-1].status == "converged" and not records[-1].fallback


@pytest.mark.parametrize(
    "change, says",
    [
        ({"state_size": 12}, "state_map fails on a state of state_size = 12|maps a state of state_size = 12"),
        ({"min_horizon": 0.0}, "min_horizon must be finite and > 0"),
        ({"end_time": -5.0}, "end_time must be finite and > 0"),
    ],
)
def test_a_planner_with_bad_settings_is_refused_at_construction(change, says):
    from escp_drake.control.planner import EscpPlanner
    from escp_drake.robots.spacecraft import spacecraft_problem

    problem, _ = spacecraft_problem(seed=1)
    kwargs = dict(state_size=13, state_map=lambda x: np.asarray(x)[:13] + 0.0 * np.ones(13), period=1.0)
    kwargs.update(change)
    with pytest.raises(ValueError, match=says):
        EscpPlanner(problem, **kwargs)
