"""Torus T^n without obstacles: the optimum is the geodesic (constant joint speeds)."""

from escp_drake import GustoParameters, ConvexSolverParameters
import numpy as np
import pytest

from escp_drake import EscpParameters, Status, solve
from escp_drake.model.manifolds import torus_angles, wrap_angle

from conftest import torus_problem


@pytest.mark.parametrize("scheme", ["midpoint", "trapezoidal"])
def test_geodesic_cost_and_manifold(scheme):
    n, K, T = 4, 120, 30.0
    problem, q0, qf = torus_problem(n=n, K=K, T=T, seed=3, discretization=scheme)
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    dq = qf - q0
    analytic = float(np.sum(dq**2) / T)
    assert abs(result.cost / analytic - 1.0) < 1e-3
    # Both rules hold u over the interval, so each step is a Cayley rotation by 2 atan(h u / 2):
    # the discrete optimum has constant u = (2/h) tan(dq / (2 (K-1))).
    h = T / (K - 1)
    u_discrete = 2.0 / h * np.tan(dq / (2 * (K - 1)))
    assert np.allclose(result.controls, u_discrete[None, :], rtol=1e-6, atol=1e-9)
    assert abs(result.cost / ((K - 1) * h * np.sum(u_discrete**2)) - 1.0) < 1e-8
    assert result.manifold_error <= 1e-8
    assert result.dynamics_error <= 1e-10
    assert np.max(np.abs(wrap_angle(torus_angles(result.states[-1]) - qf))) < 1e-8
    assert np.allclose(result.states[0], problem.x0)


def test_history_is_recorded(torus):
    problem, _, _ = torus
    result = solve(problem, EscpParameters(finishes=()))  # SCP's own history, to its step tolerance
    assert result.iterations == len(result.history) >= 2
    accepted = [r for r in result.history if r.accepted]
    assert accepted and accepted[-1].step <= EscpParameters().gusto.step_tolerance
    for rec in result.history:
        assert rec.time_solve > 0 and rec.time_update > 0 and rec.time_linearize > 0
        assert rec.delta > 0 and rec.omega >= 1
    # the iterates approach the manifold: the last accepted one is far closer than the first
    assert accepted[-1].manifold_error < 1e-3 * max(accepted[0].manifold_error, 1e-6)
    phases = result.phase_times()
    assert set(phases) == {"linearize", "constraints", "update", "solve"}


@pytest.mark.parametrize("trust_region", ["penalty", "hard", "quadratic"])
def test_trust_region_modes_agree(trust_region):
    problem, _, _ = torus_problem(seed=5)
    ref = solve(problem)
    # the quadratic region's Delta is a proximal weight 1/Delta, not a radius: it wants a larger delta0
    res = solve(
        problem,
        EscpParameters(
            gusto=GustoParameters(trust_region=trust_region, delta0=10.0 if trust_region == "quadratic" else 0.5)
        ),
    )
    assert res.status is Status.CONVERGED
    assert np.allclose(res.controls, ref.controls, atol=1e-6)


def test_osqp_and_clarabel_give_the_same_solution():
    problem, _, _ = torus_problem(seed=7)
    a = solve(
        problem,
        EscpParameters(
            gusto=GustoParameters(trust_region="quadratic", delta0=10.0), convex=ConvexSolverParameters(name="clarabel")
        ),
    )
    b = solve(
        problem,
        EscpParameters(
            gusto=GustoParameters(trust_region="quadratic", delta0=10.0), convex=ConvexSolverParameters(name="osqp")
        ),
    )
    assert a.status is b.status is Status.CONVERGED
    assert np.allclose(a.states, b.states, atol=1e-6)
    assert np.allclose(a.controls, b.controls, atol=1e-6)
    assert b.manifold_error <= 1e-8


def test_user_can_extend_the_program():
    """Constraints added to solver.prog are honoured: joint 0 waits for the first quarter."""
    from escp_drake import EscpSolver

    problem, q0, qf = torus_problem(seed=1)
    free = solve(problem)
    quarter = (problem.num_knots - 1) // 4
    solver = EscpSolver(problem)
    solver.prog.AddBoundingBoxConstraint(0.0, 0.0, solver.builder.U[:quarter, 0])
    waited = solver.solve()
    assert waited.status is Status.CONVERGED
    assert np.max(np.abs(waited.controls[:quarter, 0])) <= 1e-8
    assert waited.cost > free.cost * (1 + 1e-3)
    assert waited.manifold_error <= 1e-8
