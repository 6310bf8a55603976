"""The discrete problem every solver evaluates, and the one class per discretisation scheme."""

import numpy as np
import pytest

from escp_drake import solve
from escp_drake.examples import attitude_slew
from escp_drake.model.schemes import SCHEMES
from escp_drake.robots.spacecraft import spacecraft_problem
from escp_drake.systems import rigid_body_attitude
from escp_drake.transcription import discretization
from escp_drake.transcription.discrete_problem import DiscreteProblem


@pytest.mark.parametrize("name", SCHEMES)
def test_each_scheme_is_a_class_whose_jacobians_match_differences_of_its_residual(name):
    """Scheme by scheme, on a random point of the attitude system: the class the name gives,
    its residual the one the module's function returns, and its Jacobians central differences
    of it (to 1e-6 relative)."""
    scheme = discretization.scheme_of(name)
    assert scheme.name == name and discretization.scheme_of(scheme) is scheme
    system = rigid_body_attitude(np.array([0.1, 0.2, 0.3]))
    rng = np.random.default_rng(7)
    X, U = rng.standard_normal((5, system.state_dim)), rng.standard_normal((4, system.control_dim))
    h = np.full(4, 0.1)
    lin = scheme.linearize(system, X, U, h)
    assert np.array_equal(scheme.residual(system, X, U, h), discretization.residual(system, name, X, U, h))
    assert np.allclose(lin.residual, scheme.residual(system, X, U, h), atol=1e-14)
    eps = 1e-6
    for k in range(4):  # one interval at a time: r_k reads (x_k, x_{k+1}, u_k) only
        z = np.concatenate([X[k], X[k + 1], U[k]])
        N = system.state_dim

        def r_of(z):
            Xi, Ui = np.stack([z[:N], z[N : 2 * N]]), z[2 * N :][None]
            return scheme.residual(system, Xi, Ui, h[k : k + 1])[0]

        fd = np.stack([(r_of(z + eps * e) - r_of(z - eps * e)) / (2 * eps) for e in np.eye(z.size)], axis=1)
        analytic = np.concatenate([lin.jac_x0[k], lin.jac_x1[k], lin.jac_u[k]], axis=1)
        assert np.abs(analytic - fd).max() <= 1e-6 * max(1.0, np.abs(fd).max())
    with pytest.raises(ValueError, match=r"discretization must be one of .*got 'euler'"):
        discretization.scheme_of("euler")


def test_the_discrete_problem_gives_the_results_figures():
    """At a converged answer the DiscreteProblem's cost, penalty integral, dynamics error and goal
    rows are the result's own (the engine computes them there), and a residual of zero by hand."""
    problem = spacecraft_problem(seed=2)[0]
    result = solve(problem)
    assert result.converged
    d = DiscreteProblem(problem)
    X, U = result.states, result.controls
    assert d.cost(X, U) == pytest.approx(result.cost, rel=1e-12)
    lin, _, _ = d.linearize(X, U, np.zeros(problem.num_knots))
    assert lin.finite() and d.linearized_penalty_total(lin) == pytest.approx(result.penalty, abs=1e-12)
    assert d.dynamics_error(X, U) == pytest.approx(result.dynamics_error, abs=1e-15)
    assert max(float(np.max(np.abs(g))) for g in d.constraint_values(X)) == pytest.approx(
        max(result.constraint_errors), abs=1e-15
    )
    slewed = attitude_slew(seed=0)
    ds = DiscreteProblem(slewed)
    Xg, Ug = slewed.default_guess()
    assert np.array_equal(
        ds.residual(Xg, Ug), discretization.residual(slewed.system, slewed.discretization, Xg, Ug, slewed.steps)
    )
