"""The FDDP-style rollout of the LEOCP's answer (scp/rollout.py): dynamically feasible by
construction, on the manifold, steered by its feedback; and a swing-up from zero controls with it."""

from dataclasses import replace

import numpy as np
import pytest

import escp_drake as ed
from escp_drake.robots.drake_models import example_problem
from escp_drake.scp.rollout import feedback_gains, rollout
from escp_drake.sim.plant_validation import validate_on_plant
from escp_drake.transcription.discrete_problem import DiscreteProblem


@pytest.mark.parametrize("scheme", ["gauss2", "midpoint"])
def test_a_rollout_holds_the_nonlinear_dynamics_and_the_manifold(scheme):
    problem, _ = example_problem("acrobot", seed=5, num_knots=20, discretization=scheme)
    d = DiscreteProblem(problem)
    rng = np.random.default_rng(0)
    X, U = problem.initial_guess
    lin = d.linearize_dynamics(X, U)
    rows = [(k, c.evaluate(X[k])[1]) for c, k in zip(problem.constraints, problem.constraint_knots)]
    gains = feedback_gains(lin, problem, rows)
    # a plan that does not hold the dynamics: the guess's states with other controls
    Uc = rng.uniform(-2, 2, U.shape)
    Xr, Ur = rollout(problem, X, Uc, gains)
    assert np.abs(d.residual(Xr, Ur)).max() <= 1e-11
    assert problem.system.manifold_error(Xr) <= 1e-12
    assert np.array_equal(Xr[0], problem.x0)
    assert problem.system.control_set.violation(Ur) == 0.0
    # the feedback is what it says: with the plan's own states it changes nothing
    Xo, Uo = rollout(problem, Xr, Ur, gains)
    np.testing.assert_allclose(Xo, Xr, atol=1e-10)
    np.testing.assert_allclose(Uo, Ur, atol=1e-10)


@pytest.mark.slow
def test_a_pendulum_swing_up_from_zero_controls_converges_with_rollouts_and_replays_on_the_plant():
    problem, model = example_problem("pendulum", seed=5)
    result = ed.solve(problem, replace(ed.EscpParameters(), rollout=True))
    assert result.converged, result.message
    assert result.manifold_error <= 1e-12 and result.dynamics_error <= 1e-10
    assert validate_on_plant(problem, result, model, "torque").passed
    assert any("rolled out" in h.note for h in result.history)
