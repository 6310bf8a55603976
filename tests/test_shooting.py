"""The shooting method of Section IV: analytic optima and costates, the PMP on a spacecraft, fallback to SCP."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from escp_drake import GustoParameters, Problem, Status, euclidean_rows, linear_constraint, solve
from escp_drake.shooting import ControlLaw, Shooter, ShootingParameters, StateCostateFlow, costate_from_duals, shoot
from escp_drake.systems import double_integrator
from escp_drake.systems.spacecraft import spacecraft_problem
from escp_drake.validation import validate

from conftest import torus_problem

M, T, K = 7.0, 10.0, 60


def _rest(d):
    return np.concatenate([d, np.zeros(3)])


METHODS = ["multiple", "single"]


@pytest.mark.parametrize("method", METHODS)
def test_double_integrator_matches_the_analytic_optimum_and_costates(method):
    d = np.array([1.5, -0.7, 0.4])
    problem = Problem(double_integrator(3, mass=M), T, K, np.zeros(6), [linear_constraint(T, euclidean_rows(_rest(d), 6))])
    scp = solve(problem)
    rep = shoot(problem, scp.duals, scp.states, scp.omega, ShootingParameters(method=method))
    assert rep.success, rep.message
    analytic = 12.0 * M**2 * float(d @ d) / T**3
    assert abs(rep.continuous_cost / analytic - 1.0) < 1e-8
    t = problem.times[:, None]
    r = d * (3 * (t / T) ** 2 - 2 * (t / T) ** 3)  # the minimum-energy rest-to-rest path
    assert np.abs(rep.states[:, :3] - r).max() < 1e-8 * np.abs(d).max()
    # PMP costates (H = p.F - |u|^2): p_r = 24 m^2 d / T^3 constant, p_v = 12 m^2 d / T^2 (1 - 2t/T)
    p_r = 24 * M**2 * d / T**3
    p_v = 12 * M**2 * d / T**2 * (1 - 2 * t / T)
    P = rep.costates[:, 0]
    assert np.abs(P[:, :3] - p_r).max() < 1e-8 * np.abs(p_r).max()
    assert np.abs(P[:, 3:] - p_v).max() < 1e-8 * np.abs(p_v).max()
    # the duals predicted p(0) to the discretisation's O(h^2)
    assert rep.dual_agreement < 1e-2


@pytest.mark.parametrize("method", METHODS)
def test_waypoint_jump_gives_two_independent_minimum_energy_legs(method):
    d1, d2 = np.array([1.0, 0.5, -0.3]), np.array([0.2, -0.6, 0.9])
    problem = Problem(double_integrator(3, mass=M), T, K + 1, np.zeros(6),
                      [linear_constraint(T / 2, euclidean_rows(_rest(d1), 6)), linear_constraint(T, euclidean_rows(_rest(d2), 6))])
    scp = solve(problem)
    rep = shoot(problem, scp.duals, scp.states, scp.omega, ShootingParameters(method=method))
    assert rep.success, rep.message
    tau = T / 2
    analytic = 12.0 * M**2 * (float(d1 @ d1) + float((d2 - d1) @ (d2 - d1))) / tau**3
    assert abs(rep.continuous_cost / analytic - 1.0) < 1e-8
    # the costate jumps at the waypoint: p_r is 24 m^2 d / tau^3 on each leg
    k = K // 2
    assert np.allclose(rep.costates[k - 1, 1, :3], 24 * M**2 * d1 / tau**3, rtol=1e-8)
    assert np.allclose(rep.costates[k + 1, 0, :3], 24 * M**2 * (d2 - d1) / tau**3, rtol=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_torus_matches_constant_speed_geodesics_and_their_costates(method):
    problem, q0, qf = torus_problem(n=3, K=40, T=10.0, seed=0)
    scp = solve(problem)
    rep = shoot(problem, scp.duals, scp.states, scp.omega, ShootingParameters(substeps=4, method=method))
    assert rep.success, rep.message
    u = (qf - q0) / problem.horizon
    assert abs(rep.continuous_cost / (problem.horizon * float(u @ u)) - 1.0) < 1e-8
    theta = q0 + np.outer(problem.times, u)
    ang = np.arctan2(rep.states[:, 1::2], rep.states[:, 0::2])
    assert np.abs(np.angle(np.exp(1j * (ang - theta)))).max() < 1e-8
    # p = 2 u (-sin, cos) + (a multiple of the normal (cos, sin), left free by the embedding: 0 here)
    P = rep.costates[:, 0]
    tangential = -P[:, 0::2] * np.sin(theta) + P[:, 1::2] * np.cos(theta)
    assert np.abs(tangential - 2 * u).max() < 1e-7 * np.abs(2 * u).max()
    assert np.abs(rep.controls - u).max() < 1e-8


@pytest.fixture(scope="module", params=METHODS)
def spacecraft_shooting(request):
    problem, flyer = spacecraft_problem(seed=1)
    result = solve(problem, GustoParameters(shooting=ShootingParameters(method=request.param)))
    return problem, flyer, result


def test_spacecraft_shooting_finishes_the_solve_and_validates(spacecraft_shooting):
    problem, flyer, result = spacecraft_shooting
    assert result.status is Status.CONVERGED and result.finished_by == "shooting", result.message
    rep = [s for s in result.shooting if s.success][0]
    scp = solve(problem)
    assert result.iterations < scp.iterations
    assert result.cost <= scp.cost  # the paper's observation: shooting lands at least as low
    assert rep.contacts and all(0 < c.nu <= result.omega * problem.knot_weights[c.knot] for c in rep.contacts if c.nu > 0)
    report = validate(problem, result, flyer)
    assert report.passed, report.failures
    assert report.min_signed_distance >= 0.0
    assert result.manifold_error < 1e-6


def test_spacecraft_shooting_satisfies_the_pmp(spacecraft_shooting):
    """Adjoint equation (against an independent RK45 integration), maximality, transversality.

    Tolerances: the shooting integrates with fixed-step RK4 at h = T/(K-1) ~ 0.5 s, so over one
    interval the adjoint agrees with a 1e-12-tolerance RK45 to ~1e-8 relative; maximality is
    exact at the knots (the control law is the projection); transversality to the Gauss-Newton
    tolerance.
    """
    problem, _, result = spacecraft_shooting
    rep = [s for s in result.shooting if s.success][0]
    flow = StateCostateFlow(problem)
    N = problem.system.state_dim

    def rhs(_, z):
        F, Pd, _, _ = flow.rhs(z[None, :N], z[None, N:])
        return np.concatenate([F[0], Pd[0]])

    worst = 0.0
    for k in range(0, problem.num_knots - 1, 9):
        z0 = np.concatenate([rep.states[k], rep.costates[k, 1]])
        sol = solve_ivp(rhs, (problem.times[k], problem.times[k + 1]), z0, method="RK45", rtol=1e-12, atol=1e-14)
        z1 = np.concatenate([rep.states[k + 1], rep.costates[k + 1, 0]])
        worst = max(worst, float(np.abs(sol.y[:, -1] - z1).max() / max(1.0, np.abs(z1).max())))
    assert worst < 1e-7

    # maximality: the control at each knot maximises H = p.F - u'Ru over U (sampled inside U)
    law = ControlLaw(problem)
    rng = np.random.default_rng(0)
    cs = problem.system.control_set
    for k in range(0, problem.num_knots - 1, 11):
        x, p = rep.states[k], rep.costates[k, 1]
        B = problem.system.input_matrices(x[None])[0]
        u_star = law((B.T @ p)[None])[0]
        H = lambda u: float(p @ (B @ u) - u @ problem.cost_R @ u)
        for _ in range(50):
            u = rng.normal(size=6) * 0.05
            for ball in cs.balls:
                idx = list(ball.indices)
                n = np.linalg.norm(u[idx])
                if n > ball.radius:
                    u[idx] *= ball.radius / n
            assert H(u) <= H(u_star) + 1e-15

    # transversality: p(T+) lies in the row space of the goal Jacobian
    _, J = problem.constraints[-1].evaluate(rep.states[-1])
    pT = rep.costates[-1, 1]
    resid = pT - J.T @ np.linalg.lstsq(J.T, pT, rcond=None)[0]
    assert np.abs(resid).max() < 1e-8 * (1 + np.abs(pT).max())


def test_a_failing_shooting_falls_back_to_scp():
    # tried at the first accepted iteration, far from the solution, with one Gauss-Newton step
    problem, _ = spacecraft_problem(seed=1)
    sp = ShootingParameters(trigger_step=1.0, max_newton=1, max_attempts=2)
    result = solve(problem, GustoParameters(shooting=sp))
    assert result.status is Status.CONVERGED and result.finished_by == "scp"
    assert len(result.shooting) == 2 and not any(s.success for s in result.shooting)
    scp = solve(problem)
    assert abs(result.cost - scp.cost) < 1e-9 * scp.cost


def test_shooting_bad_input_is_rejected_before_any_work():
    with pytest.raises(ValueError, match="shooting.substeps"):
        ShootingParameters(substeps=0)
    with pytest.raises(ValueError, match="shooting.tolerance"):
        ShootingParameters(tolerance=float("nan"))
    with pytest.raises(ValueError, match="shooting.method"):
        ShootingParameters(method="double")
    with pytest.raises(ValueError, match="parameters.shooting"):
        GustoParameters(shooting="yes")
    problem = Problem(double_integrator(3, mass=M), T, K, np.zeros(6),
                      [linear_constraint(T, euclidean_rows(_rest(np.ones(3)), 6))],
                      cost=__import__("escp_drake").Cost(R=np.array([[1.0, 0.5, 0], [0.5, 1.0, 0], [0, 0, 1.0]])))
    # an unbounded U needs no projection: any R works
    Shooter(problem, 10.0)
    from escp_drake.systems import double_integrator as di
    boxed = Problem(di(3, mass=M, force_limit=1.0), T, K, np.zeros(6), [linear_constraint(T, euclidean_rows(_rest(np.ones(3)), 6))],
                    cost=problem.cost)
    with pytest.raises(ValueError, match="multiple of the identity on the ball inputs"):
        Shooter(boxed, 10.0)
