"""The KKT Newton finish: it lands where SCP converges, its derivatives match differences, its duals
match the LEOCP's, its answers validate in the Simulator, and a failing attempt falls back to SCP."""

from dataclasses import replace
from escp_drake import GustoParameters
import numpy as np
import pytest

from escp_drake import EscpParameters, Status, solve
from escp_drake.examples import attitude_slew, torus_arm
from escp_drake.benchmark.instances import make_instance
from escp_drake.finish.newton import KktNewton, NewtonParameters, kkt_newton
from escp_drake.robots.spacecraft import spacecraft_problem
from escp_drake.sim.validation import validate
from conftest import newton_jacobian_check

# From the problems' own guesses: from a coarse start (escp_drake/scp/coarse_start.py) these small
# problems are converged by the SCP in a few iterations, before Newton's trigger.
FROM_GUESS = EscpParameters(coarse_start=None)
PLAIN = replace(
    FROM_GUESS, gusto=replace(FROM_GUESS.gusto, step_tolerance=1e-9), finishes=()
)  # SCP alone, far into its linear tail


def _spacecraft(scheme="midpoint"):
    return spacecraft_problem(seed=1, discretization=scheme)[0]


@pytest.mark.parametrize(
    "make",
    [
        lambda: torus_arm(seed=0),
        lambda: attitude_slew(seed=0),
        _spacecraft,
        lambda: torus_arm(seed=0, discretization="gauss2"),
    ],
    ids=["torus T^7", "attitude S^3 x R^3", "spacecraft among obstacles", "torus T^7, gauss2"],
)
def test_newton_lands_where_scp_converges_in_fewer_iterations(make):
    problem = make()
    plain = solve(problem, PLAIN)
    fast = solve(problem, FROM_GUESS)
    assert plain.converged and fast.converged and fast.finished_by == "newton", fast.message
    assert fast.iterations < plain.iterations
    scale = max(1.0, float(np.abs(plain.states).max()))
    assert np.abs(fast.states - plain.states).max() < 1e-6 * scale
    assert abs(fast.cost - plain.cost) <= 1e-8 * plain.cost
    assert fast.dynamics_error < 1e-13 and fast.manifold_error < 1e-11
    assert max(fast.constraint_errors) < 1e-12
    assert "newton" in fast.phase_times() and fast.attempts("newton")[-1].success


@pytest.mark.parametrize("scheme", ["midpoint", "gauss2"])
def test_newton_jacobian_matches_central_differences_among_obstacles(scheme):
    """J_F v against (F(w + eps v) - F(w - eps v)) / 2 eps, with contact candidates and active balls
    (for gauss2 the dynamics Hessian is the stage equations' second-order adjoint)."""
    problem = _spacecraft(scheme)
    r = solve(problem, replace(FROM_GUESS, gusto=replace(FROM_GUESS.gusto, max_iterations=6), finishes=()))
    Jv, fd, act = newton_jacobian_check(problem, r)
    assert act.candidates  # the instance rides an obstacle
    assert np.abs(fd - Jv).max() < 1e-5 * np.abs(Jv).max()


def test_newton_duals_match_the_converged_leocp_duals():
    problem = attitude_slew(seed=0)
    plain = solve(problem, PLAIN)
    fast = solve(problem, FROM_GUESS)
    d0, d1 = plain.duals, fast.duals
    assert np.abs(d1.dynamics - d0.dynamics).max() < 1e-5 * np.abs(d0.dynamics).max()
    assert np.abs(d1.initial - d0.initial).max() < 1e-5 * np.abs(d0.initial).max()
    for a, b in zip(d1.constraints, d0.constraints):
        assert np.abs(a - b).max() < 1e-5 * np.abs(b).max()


def test_newton_answer_among_obstacles_is_a_kkt_point_and_validates():
    problem, flyer = spacecraft_problem(seed=1)
    result = solve(problem, FROM_GUESS)
    assert result.finished_by == "newton", result.message
    lam = result.duals.penalties
    assert (lam >= 0).all() and (lam <= result.omega * problem.knot_weights[:, None] * (1 + 1e-6)).all()
    assert lam.max() > 0  # a contact carries the hinge's multiplier
    report = validate(problem, result, flyer)
    assert report.passed, report.failures
    assert report.min_signed_distance >= 0.0 and result.penalty < 1e-9


def test_contacts_with_one_gradient_leave_the_newton_matrix_regular():
    """Benchmark spacecraft instance 22: at its converged iterate the sphere touches two adjoining
    wall boxes of the ISS module at one knot with the same normal, so two contact rows share a
    gradient and only the sum of their multipliers is determined. Newton still finishes from there,
    at the SCP's answer (without the dual regularisation its matrix was exactly singular)."""
    problem = make_instance("spacecraft", 22).problem
    plain = solve(problem, EscpParameters(gusto=GustoParameters(step_tolerance=1e-7), finishes=()))
    assert plain.converged
    kn = KktNewton(problem, plain.omega, NewtonParameters())
    act = kn.initial_active_set(plain.states, plain.controls, plain.duals)
    gc, cg = kn.candidate_rows(plain.states, act.candidates)
    touching = [i for i in range(len(gc)) if gc[i] > -1e-6]
    twins = [
        (i, j)
        for i in touching
        for j in touching
        if i < j and act.candidates[i][0] == act.candidates[j][0] and np.abs(cg[i] - cg[j]).max() < 1e-6
    ]
    assert twins, "no knot with two touching rows of one gradient: the test no longer tests the degenerate case"
    report = kkt_newton(
        problem,
        plain.states,
        plain.controls,
        plain.duals,
        plain.omega,
        NewtonParameters(),
        last_step=plain.history[-1].step,
        scp_cost=plain.cost,
    )
    assert report.success, report.message
    assert abs(report.cost - plain.cost) <= 1e-8 * plain.cost
    assert np.abs(report.states - plain.states).max() < 1e-5


def test_chord_steps_land_on_the_newton_answer():
    """Below chord_residual the last factorisation is reused; the answer is the one with Newton
    steps throughout, to rounding."""
    problem = _spacecraft()
    chord = solve(problem, FROM_GUESS)
    newton = solve(problem, replace(FROM_GUESS, finishes=(NewtonParameters(chord_residual=1e-300),)))
    assert chord.finished_by == newton.finished_by == "newton"
    assert (
        sum(r.chord_steps for r in chord.attempts("newton")) > 0
        and sum(r.chord_steps for r in newton.attempts("newton")) == 0
    )
    assert abs(chord.cost - newton.cost) <= 1e-12 * newton.cost
    assert np.abs(chord.states - newton.states).max() < 1e-9
    assert chord.dynamics_error < 1e-13


def test_a_residual_stuck_at_its_rounding_floor_is_accepted():
    """A tolerance no float can meet: Newton stops decreasing |F| near 1e-15 and the answer is
    taken there, with the errors and the cost of a converged solve."""
    problem = attitude_slew(seed=0)
    result = solve(problem, replace(FROM_GUESS, finishes=(NewtonParameters(tolerance=1e-300, floor_tolerance=1e-10),)))
    assert result.finished_by == "newton", [r.message for r in result.attempts("newton")]
    assert "rounding floor" in result.attempts("newton")[-1].message
    assert result.attempts("newton")[-1].residuals[-1] <= 1e-10
    assert result.dynamics_error < 1e-13 and result.manifold_error < 1e-11
    plain = solve(problem, replace(FROM_GUESS, finishes=()))
    assert abs(result.cost - plain.cost) < 1e-8 * plain.cost
    with pytest.raises(ValueError, match="newton.floor_tolerance"):
        NewtonParameters(tolerance=1e-8, floor_tolerance=1e-9)


def test_the_gauss_step_answer_is_the_same_with_or_without_newton():
    """In the Gauss step the answer is gauss2's, whether Newton finishes it or (never converging)
    the SCP goes on after its attempt; and it differs measurably from the midpoint rule's."""
    problem = torus_arm(seed=1, discretization="gauss2")
    plain = solve(problem, replace(FROM_GUESS, gusto=replace(FROM_GUESS.gusto, step_tolerance=1e-9), finishes=()))
    fast = solve(problem, FROM_GUESS)
    assert fast.finished_by == "newton" and fast.dynamics_error < 1e-13
    assert abs(fast.cost - plain.cost) <= 1e-8 * plain.cost
    never = NewtonParameters(tolerance=1e-300, floor_tolerance=1e-300, max_iterations=1, max_attempts=1)
    slow = solve(problem, replace(FROM_GUESS, gusto=replace(FROM_GUESS.gusto, step_tolerance=1e-9), finishes=(never,)))
    assert slow.finished_by == "scp" and slow.converged
    assert slow.attempts("newton") and slow.attempts("newton")[0].counted and not slow.attempts("newton")[0].success
    assert abs(slow.cost - plain.cost) <= 1e-8 * plain.cost and slow.dynamics_error < 1e-12
    # the midpoint answer is measurably another one: the schemes are told apart
    midpoint = solve(torus_arm(seed=1), replace(FROM_GUESS, finishes=()))
    assert abs(midpoint.cost - plain.cost) > 1e-6 * plain.cost


def test_a_failing_newton_falls_back_to_scp():
    problem = attitude_slew(seed=0)
    never = NewtonParameters(tolerance=1e-300, floor_tolerance=1e-300, max_iterations=1, max_attempts=1)
    result = solve(problem, replace(FROM_GUESS, finishes=(never,)))
    assert result.status is Status.CONVERGED and result.finished_by == "scp"
    assert len([r for r in result.attempts("newton") if not r.screened]) == 1 and not any(
        r.success for r in result.attempts("newton")
    )
    plain = solve(problem, replace(FROM_GUESS, finishes=()))
    assert abs(result.cost - plain.cost) < 1e-12 * plain.cost and result.iterations == plain.iterations


def test_newton_bad_input_is_rejected_before_any_work():
    with pytest.raises(ValueError, match="newton.trigger_step"):
        NewtonParameters(trigger_step=0.0)
    with pytest.raises(ValueError, match="newton.max_iterations"):
        NewtonParameters(max_iterations=0)
    with pytest.raises(ValueError, match="parameters.finishes must be a tuple"):
        EscpParameters(finishes=NewtonParameters())
    with pytest.raises(ValueError, match="newton.settled"):
        NewtonParameters(settled=-1)
    with pytest.raises(ValueError, match=r"parameters.finishes\[0\]"):
        EscpParameters(finishes=("yes",))
