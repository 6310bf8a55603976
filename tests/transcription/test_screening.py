"""Screened LEOCP terms: penalty rows (escp_drake/transcription/penalty_rows.py), trust-region cones (leocp.py)
and the bounds of U (control_set.ControlBox).
The solution with them screened is the one with every term in the program, iteration by
iteration, so the solves here keep the solver's tight tolerances throughout and start from the
problems' own guesses."""

from escp_drake import GustoParameters, ConvexSolverParameters
import numpy as np
import pytest

from escp_drake import EscpParameters
from escp_drake.scp.escp_solver import EscpSolver
from escp_drake.robots.spacecraft import spacecraft_problem


def _scp_only(screen_controls=True, screen_trust_region=True, **scp) -> EscpParameters:
    """GuSTO alone, its LEOCPs solved to the solver's own tolerances, from the problem's guess."""
    return EscpParameters(
        gusto=GustoParameters(**scp),
        convex=ConvexSolverParameters(
            loose_tolerance=None, screen_controls=screen_controls, screen_trust_region=screen_trust_region
        ),
        finishes=(),
        coarse_start=None,
    )


def _run(problem, screen, iterations=4, cones=True):
    # hard rows throughout: the screening of U is what is compared (virtual controls are tested elsewhere)
    solver = EscpSolver(
        problem,
        _scp_only(max_iterations=iterations, virtual_control=False, screen_trust_region=cones),
    )
    solver.builder.penalty_rows.screen = screen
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
    solver = EscpSolver(
        problem,
        _scp_only(max_iterations=8),
    )
    screened = solver.solve()
    assert len(solver.builder.tr_bindings) < problem.num_knots - 1  # cones were left out
    assert [r.accepted for r in screened.history] == [r.accepted for r in full.history]
    assert np.abs(screened.states - full.states).max() < 1e-6
    for a, b in zip(screened.history, full.history):
        assert abs(a.leocp_cost - b.leocp_cost) <= 1e-7 * abs(b.leocp_cost)


def test_a_screened_leocp_the_solver_fails_on_is_solved_again_with_every_term():
    """With the quaternion norm penalised (scp-penalty) Clarabel failed on the screened LEOCP at
    iteration 2 (NumericalError) and solved the full one."""
    from escp_drake import Status
    from escp_drake.benchmark.methods import manifold_penalty_problem

    q = manifold_penalty_problem(spacecraft_problem(seed=0)[0])
    solver = EscpSolver(
        q,
        _scp_only(max_iterations=4),
    )
    result = solver.solve()
    assert result.status is not Status.SOLVER_FAILURE, result.message
    assert result.iterations == 4 and solver.builder.solve_count > 4


def _box_run(problem, screen, iterations=6):
    # hard rows throughout: the screening of U is what is compared (virtual controls are tested elsewhere)
    solver = EscpSolver(
        problem,
        _scp_only(max_iterations=iterations, virtual_control=False, screen_controls=screen),
    )
    builder = solver.builder
    left_out, peaks, solve = [], [], builder.solve

    def recorded():
        left_out.append(builder.control_box.left_out)
        out = solve()
        peaks.append(float(np.abs(out.U).max()))
        return out

    builder.solve = recorded
    return solver.solve(), left_out, peaks, builder.solve_count


def test_screened_control_bounds_give_the_solution_with_every_bound():
    """T^2 with a speed limit of 0.3 rad/s from a guess that swings by 2 rad: the LEOCP's
    controls sit on the limit, so the left-out bounds must come back, and the answers agree."""
    from escp_drake import Problem
    from escp_drake.examples import torus_arm
    from escp_drake.model.manifolds import torus_angles, torus_embed
    from escp_drake.systems import torus_kinematics

    base = torus_arm(seed=3, n=2, num_knots=40, horizon=30.0)
    s = np.linspace(0.0, 1.0, 40)[:, None]
    Q = torus_angles(base.initial_guess[0]) + 2.0 * np.sin(6.0 * np.pi * s)
    problem = Problem(
        torus_kinematics(2, velocity_limit=0.3),
        base.horizon,
        base.num_knots,
        base.x0,
        base.constraints,
        initial_guess=(torus_embed(Q), np.zeros((39, 2))),
    )
    full, left_full, peaks_full, _ = _box_run(problem, False)
    screened, left, peaks, solves = _box_run(problem, True)
    assert max(left_full) == 0 and min(peaks_full) > 0.3 * (1.0 - 1e-6)  # every bound in, and they bind
    assert min(left) > 0 and solves > len(screened.history)  # bounds were left out and had to come back
    assert [r.accepted for r in screened.history] == [r.accepted for r in full.history]
    assert np.abs(screened.states - full.states).max() < 1e-8
    assert np.abs(screened.controls - full.controls).max() < 1e-8
    for a, b in zip(screened.history, full.history):
        assert abs(a.leocp_cost - b.leocp_cost) <= 1e-7 * abs(b.leocp_cost)


def test_assumed_steps_screen_the_first_leocp_and_give_the_solution_with_every_term():
    """After a coarse start the first LEOCP is screened as if the last step were zero: no cones,
    only the rows within the pool's screen; the exact re-solves still give the full solution."""
    problem = spacecraft_problem(seed=1)[0]
    X, U = problem.default_guess()
    full = EscpSolver(problem, _scp_only(screen_trust_region=False))
    assumed = EscpSolver(problem, _scp_only())
    assumed.builder.assume_steps(np.zeros(problem.num_knots))
    lin, _, _ = full.loop.linearize(X, U)
    for solver in (full, assumed):
        solver.builder.update(lin, 0.5, 10.0, 10.0)
    assert len(assumed.builder.tr_bindings) == 0 and len(full.builder.tr_bindings) == problem.num_knots - 1
    a, b = assumed.builder.solve(), full.builder.solve()
    assert a.success and b.success
    assert abs(a.cost - b.cost) <= 1e-7 * abs(b.cost) and np.abs(a.X - b.X).max() < 1e-6
    with pytest.raises(ValueError, match="steps must be"):
        assumed.builder.assume_steps(np.zeros(3))


@pytest.mark.parametrize("horizon, binds", [(4.0, True), (5.0, False)], ids=["torque ball binds", "ball never near"])
def test_screened_control_balls_give_the_solution_with_every_ball(horizon, binds):
    """Attitude slews whose torque ball binds (4 s) or stays below 30 % of its radius (5 s): the
    LEOCP adds a ball's cone only once a control comes near it, and the answers agree with those
    of programs holding every cone from the first iteration."""
    from escp_drake.examples import attitude_slew

    problem = attitude_slew(seed=1 if binds else 0, num_knots=40, horizon=horizon)
    ball = problem.system.control_set.balls[0]
    runs = []
    for screen in (False, True):
        solver = EscpSolver(problem, _scp_only(max_iterations=8, screen_controls=screen))
        runs.append((solver.solve(), solver.builder))
    (full, full_builder), (screened, builder) = runs
    use = np.linalg.norm(full.controls[:, list(ball.indices)], axis=1).max() / ball.radius
    assert full_builder.control_balls.left_out == 0
    if binds:
        assert use > 1.0 - 1e-6
        assert builder.solve_count > full_builder.solve_count  # cones had to join and the LEOCP was solved again
    else:
        assert use < 0.3 and len(builder.control_balls.bindings) == 0
    assert [r.accepted for r in screened.history] == [r.accepted for r in full.history]
    assert np.abs(screened.states - full.states).max() < 1e-8
    assert np.abs(screened.controls - full.controls).max() < 1e-8
    for a, b in zip(screened.history, full.history):
        assert abs(a.leocp_cost - b.leocp_cost) <= 1e-7 * abs(b.leocp_cost)
