"""Rest-to-rest double integrator in R^3: the minimum-energy cost is 12 m^2 d^2 / T^3."""

import numpy as np
import pytest

from escp_drake import Problem, Status, euclidean_rows, linear_constraint, solve
from escp_drake.systems import double_integrator


@pytest.mark.parametrize("scheme", ["midpoint", "trapezoidal"])
def test_rest_to_rest_energy(scheme):
    m, T, K = 7.0, 10.0, 100
    d = np.array([1.5, -0.7, 0.4])
    goal = linear_constraint(T, euclidean_rows(np.concatenate([d, np.zeros(3)]), 6))
    problem = Problem(double_integrator(3, mass=m), T, K, np.zeros(6), [goal], discretization=scheme)
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    analytic = 12.0 * m**2 * float(d @ d) / T**3
    assert abs(result.cost / analytic - 1.0) < 1e-3
    assert np.allclose(result.states[-1], np.concatenate([d, np.zeros(3)]), atol=1e-9)
    assert result.dynamics_error < 1e-10
    # the LEOCP of a linear system is exact: only the proximal trust-region term slows it down
    assert result.iterations <= 6
