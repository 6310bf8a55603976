"""Penalised state constraints (the G_b hook obstacles use): avoided when possible, omega_max otherwise."""

import numpy as np

from escp_drake import FunctionPenalty, GustoParameters, Status, solve
from escp_drake.manifolds import torus_angles, torus_embed

from conftest import torus_problem


def test_ball_in_the_embedding_is_avoided():
    n, K, T = 2, 40, 10.0
    free, q0, qf = torus_problem(n=n, K=K, T=T, seed=2)
    ref = solve(free)
    # a ball of radius 0.3 in R^4 centred on the geodesic's midpoint, which the straight line crosses
    c = torus_embed(0.5 * (q0 + qf))
    r = 0.3
    pen = FunctionPenalty(lambda x: np.array([r**2 - (x - c) @ (x - c)]), num_rows=1, name="ball")
    problem, _, _ = torus_problem(n=n, K=K, T=T, seed=2, penalties=[pen])
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    dist = np.linalg.norm(result.states - c, axis=1)
    assert dist.min() >= r - 1e-6
    assert np.linalg.norm(ref.states - c, axis=1).min() < 0.1  # the free optimum did go through it
    assert result.penalty <= 1e-8
    assert result.cost > ref.cost * 1.01
    assert result.manifold_error <= 1e-8
    assert np.allclose(torus_angles(result.states[-1]), torus_angles(ref.states[-1]), atol=1e-7)


def test_unsatisfiable_penalty_ends_with_omega_max():
    pen = FunctionPenalty(lambda x: np.array([1.0 + 0.0 * x[0]]), num_rows=1, name="always violated")
    problem, _, _ = torus_problem(seed=4, penalties=[pen])
    result = solve(problem, GustoParameters(omega_max=1e3))
    assert result.status is Status.OMEGA_MAX_EXCEEDED
    assert result.omega > 1e3
    assert result.penalty > 0
