"""Answers off the tuned instances: rows between the knots, virtual controls, default guesses, statuses."""

from dataclasses import replace
from escp_drake import GustoParameters
import numpy as np
import pytest

import escp_drake as ed
from conftest import newton_jacobian_check, torus_problem
from escp_drake import EscpParameters, Status, solve
from escp_drake.benchmark.instances import make_instance
from escp_drake.transcription.between_knots import IntervalRows
from escp_drake.systems.torus import torus_kinematics
from escp_drake.systems.unicycle import pose, straight_guess, unicycle_problem
from escp_drake.sim.validation import validate


def _point_through_a_wall(between_knots: int) -> ed.Problem:
    """x' = u in R^2 from (0, 0) to (1, 0.05) in 5 intervals; a wall 0.12 thick at x = 0.5 lies
    between the knots x = 0.4 and 0.6 of the straight line, which a knot-only check never sees."""
    system = ed.EmbeddedSystem(
        "point",
        2,
        2,
        lambda x, u: u,
        lambda X: np.zeros(np.shape(X)[:-1] + (0,)),
        ed.ControlSet(dim=2, lower=[-3.0, -3.0], upper=[3.0, 3.0]),
    )
    # the rows keep a margin of 0.2 outside the wall (1 - (...) <= 0 inside): violation_slack says so
    wall = ed.FunctionPenalty(
        lambda x: np.array([1.2 - ((x[0] - 0.5) / 0.06) ** 2 - (x[1] / 0.3) ** 2]),
        1,
        "wall",
        between_knots=between_knots,
        violation_slack=0.2,
    )
    goal = ed.PointwiseConstraint(1.0, matrix=np.eye(2), offset=[1.0, 0.05], name="goal")
    s = np.linspace(0, 1, 6)[:, None]
    guess = (s * np.array([1.0, 0.05]), np.tile([1.0, 0.05], (5, 1)))
    return ed.Problem(system, 1.0, 6, np.zeros(2), [goal], penalties=[wall], initial_guess=guess)


def _fine_chord_max(problem, X, samples=200):
    """How deep the chords between the knots go into the wall itself (> 0: through it)."""
    rows = IntervalRows(problem.penalties, X.shape[1])
    return rows.max_violation(X, samples, [0.2])[0]


def test_a_thin_wall_between_two_knots_is_gone_round():
    plain = solve(_point_through_a_wall(0))
    assert plain.converged and _fine_chord_max(_point_through_a_wall(3), plain.states) > 0.5  # straight through it
    problem = _point_through_a_wall(1)
    result = solve(problem)
    assert result.status in (Status.CONVERGED, Status.UNSAFE, Status.OMEGA_MAX_EXCEEDED, Status.ITERATION_LIMIT)
    if result.converged:  # round it: clear on a chord grid far finer than the rows'
        assert _fine_chord_max(problem, result.states) <= 0.0
        assert np.abs(result.states[:, 1]).max() > 0.29


@pytest.mark.slow
def test_the_arm_through_a_shelf_between_knots_now_goes_round_it():
    """Benchmark instance 199007: with knot rows alone it was reported converged while a link
    crossed a 2 cm shelf board 7 cm deep between two knots."""
    inst = make_instance("manipulator", 199007)
    result = solve(inst.problem)
    assert result.status in (Status.CONVERGED, Status.UNSAFE, Status.ITERATION_LIMIT, Status.OMEGA_MAX_EXCEEDED)
    if result.converged:
        report = validate(inst.problem, result, inst.robot)
        assert report.passed, report.failures
        assert report.min_signed_distance >= 0.0


def _pointing(default_guess: bool, goal=(0.0, 0.6, 0.8)):
    system = ed.EmbeddedSystem(
        "S^2",
        3,
        3,
        lambda x, u: np.cross(u, x),
        lambda X: np.sum(np.asarray(X) ** 2, axis=-1, keepdims=True) - 1.0,
        ed.ControlSet(dim=3, balls=[ed.Ball((0, 1, 2), 0.5)]),
    )
    T, K = 8.0, 50
    p0, pf = np.array([1.0, 0.0, 0.0]), np.asarray(goal)
    e1 = np.cross(pf, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(pf, e1)
    goal = ed.PointwiseConstraint(T, matrix=np.vstack([e1, e2]), name="goal")
    guess = None
    if not default_guess:
        s = np.linspace(0.0, 1.0, K)[:, None]
        arc = np.arccos(p0 @ pf)
        guess = ((np.sin((1 - s) * arc) * p0 + np.sin(s * arc) * pf) / np.sin(arc), np.zeros((K - 1, 3)))
    return ed.Problem(system, T, K, p0, [goal], initial_guess=guess), np.arccos(p0 @ pf) ** 2 / T


def test_s2_converges_from_the_default_guess_to_the_geodesic():
    problem, geodesic = _pointing(default_guess=True)
    X, U = problem.default_guess()
    assert problem.system.manifold_error(X) < 1e-12  # the interpolated guess is on the sphere
    result = solve(problem)
    assert result.converged, result.message
    assert result.cost == pytest.approx(geodesic, rel=2e-3)
    assert result.manifold_error < 1e-12
    given = solve(_pointing(default_guess=False)[0])
    assert result.cost == pytest.approx(given.cost, rel=1e-8)


def _unicycle(seed: int):
    rng = np.random.default_rng(seed)
    start, goal = (
        pose(0, 0, rng.uniform(-np.pi, np.pi)),
        pose(*rng.uniform([6, -2], [8, 2]), rng.uniform(-np.pi, np.pi)),
    )
    n = rng.integers(2, 4)
    centres = [start[:2] + s * (goal[:2] - start[:2]) + rng.normal(0, 0.3, 2) for s in rng.uniform(0.25, 0.75, n)]
    return unicycle_problem(start, goal, (centres, rng.uniform(0.3, 0.7, n)))


def test_the_unicycle_converges_from_the_straight_line_with_zero_controls():
    problem = _unicycle(1)
    result = solve(problem)
    assert result.converged, result.message
    assert result.manifold_error < 1e-12 and result.dynamics_error < 1e-12
    assert result.history[-1].slack == 0.0  # a hard LEOCP at the end: no virtual control in its rows
    rows = IntervalRows(problem.penalties, 4)
    assert rows.max_violation(result.states, 50, [0.05])[0] <= 1e-6  # clear between the knots too


def test_virtual_controls_are_zero_at_convergence_and_change_nothing_where_both_converge():
    """From the unicycle's straight line with zero speed the hard rows force the first steps out
    of the trust region; the elastic rows carry it off, and their slack is gone at the end."""
    problem = unicycle_problem(pose(0, 0, 0.0), pose(5, 1.0, 0.0), horizon=10.0, num_knots=30)
    params = EscpParameters(coarse_start=None)
    elastic = solve(problem, params)
    assert elastic.converged, elastic.message
    assert max(r.slack for r in elastic.history) > 1e-3  # the rows were elastic for a while
    assert elastic.history[-1].slack == 0.0 and elastic.dynamics_error < 1e-12
    # from the elastic answer's own trajectory, the hard SCP stays there
    hard = solve(
        ed.Problem(
            problem.system,
            problem.horizon,
            problem.num_knots,
            problem.x0,
            problem.constraints,
            initial_guess=(elastic.states, elastic.controls),
        ),
        replace(params, gusto=replace(params.gusto, virtual_control=False)),
    )
    assert hard.converged and hard.cost == pytest.approx(elastic.cost, rel=1e-8)


def test_a_solve_where_no_step_is_ever_accepted_is_reported_stalled():
    """The torus from a constant guess with rho1 = 0 rejects every candidate: nothing moved."""
    problem, _, _ = torus_problem(seed=3)
    result = solve(
        problem,
        EscpParameters(gusto=GustoParameters(rho0=0.0, rho1=0.0, max_iterations=5), finishes=(), coarse_start=None),
    )
    assert result.status is Status.STALLED
    assert "no step accepted" in result.message and "dynamics residual" in result.message
    assert "still moving" not in result.message


def test_a_cost_of_states_that_violate_the_dynamics_is_flagged_in_the_summary():
    system = torus_kinematics(2, 1.0)
    X, U = straight_guess(pose(0, 0, 0), pose(1, 0, 0), 5)
    result = ed.ScpResult(Status.STALLED, "x", np.linspace(0, 1, 5), X, U, 0, 0.0, 0.0, 0.1, 0.0, [0.0])
    assert "NOT a trajectory" in result.summary()
    assert system is not None


def test_rows_between_the_knots_have_the_chain_rule_jacobian():
    """IntervalRows' Jacobian over (x_k, x_{k+1}) against central differences of its values."""
    problem = _unicycle(2)
    rows = IntervalRows(problem.penalties, 4)
    X, _ = problem.default_guess()
    X = X + 0.05 * np.random.default_rng(0).standard_normal(X.shape)
    G, J = rows.evaluate(X)
    k, eps = 20, 1e-6
    for c in range(8):
        d = np.zeros_like(X)
        d[k + c // 4, c % 4] = eps
        fd = (rows.evaluate(X + d)[0][k] - rows.evaluate(X - d)[0][k]) / (2 * eps)
        assert np.allclose(fd, J[k, :, c], atol=1e-6)


def test_the_newton_matrix_with_contacts_between_the_knots_matches_central_differences():
    """J_F v against differences of F on the arm instance whose answer rides a shelf between knots."""
    from escp_drake.finish.newton.active_set import is_between as _is_between

    problem = make_instance("manipulator", 199007).problem
    r = solve(problem, EscpParameters(gusto=GustoParameters(max_iterations=8), finishes=()))
    Jv, fd, act = newton_jacobian_check(problem, r)
    assert any(_is_between(c[1]) for c in act.candidates)
    assert np.abs(fd - Jv).max() < 1e-5 * np.abs(Jv).max()


@pytest.mark.slow
def test_cli_unicycle_demo_and_bench_with_the_straight_line(tmp_path, capsys):
    from escp_drake.cli import main

    assert main(["demo", "unicycle", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "unicycle" in out and "validation" in out
    assert main(["bench", "unicycle", "--trials", "1", "--methods", "escp", "--out", str(tmp_path / "u")]) == 0
    assert "false successes" in capsys.readouterr().out
    assert (
        main(
            [
                "bench",
                "manipulator",
                "--trials",
                "1",
                "--methods",
                "escp",
                "--init",
                "straight",
                "--out",
                str(tmp_path / "a"),
            ]
        )
        == 0
    )
    assert main(["bench", "unicycle", "--trials", "1", "--init", "roadmap", "--out", str(tmp_path / "r")]) == 2


def test_bench_init_straight_gives_every_method_the_straight_line():
    roadmap = make_instance("manipulator", 3).problem.initial_guess[0]
    straight = make_instance("manipulator", 3, init="straight").problem.initial_guess[0]
    Q = np.arctan2(straight[:, 1::2], straight[:, 0::2])
    assert np.allclose(np.diff(Q, 2, axis=0), 0.0, atol=1e-9)  # a line in the joint angles
    assert not np.allclose(roadmap, straight)


def test_the_guess_helpers_put_chords_on_the_manifolds_the_library_knows():
    from escp_drake.model.manifolds import quat_slerp, torus_embed
    from escp_drake.systems.double_integrator import double_integrator
    from escp_drake.robots.spacecraft import free_flyer

    rng = np.random.default_rng(5)
    flyer = free_flyer()
    a, b = rng.standard_normal(13), rng.standard_normal(13)
    a[6:10] /= np.linalg.norm(a[6:10])
    b[6:10] /= np.linalg.norm(b[6:10])
    s = np.linspace(0, 1, 7)[:, None]
    Y = ed.project_to_manifold(flyer, (1 - s) * a + s * b)
    assert flyer.manifold_error(Y) < 1e-13
    assert np.allclose(Y[:, :6], ((1 - s) * a + s * b)[:, :6]) and np.allclose(Y[:, 10:], ((1 - s) * a + s * b)[:, 10:])
    q = Y[:, 6:10]  # the normalised chord: on the great circle of the SLERP, the same attitudes in order
    arc = quat_slerp(a[6:10], b[6:10], np.linspace(0, 1, 200))
    assert all(np.min(np.linalg.norm(arc - qi, axis=1)) < 2e-2 for qi in q)
    torus = torus_kinematics(3, 1.0)
    Yt = ed.project_to_manifold(torus, 0.5 * (torus_embed([0.1, 0.2, 0.3]) + torus_embed([0.5, -0.2, 1.0])))
    assert np.allclose(Yt, torus_embed([0.3, 0.0, 0.65]))  # the circle's midpoint between the two angles
    di = double_integrator(2)
    X = rng.standard_normal((4, di.state_dim))
    assert np.array_equal(ed.project_to_manifold(di, X), X)  # R^n: nothing to do
    # the controls fitted along a chord of the torus stay within U
    U = ed.fit_controls(
        torus, torus_embed(np.linspace(0, 1, 5)[:, None] * np.array([[0.2, -0.1, 0.3]])), np.full(4, 1.0)
    )
    assert U.shape == (4, 3) and np.all(np.abs(U) <= 1.0)
