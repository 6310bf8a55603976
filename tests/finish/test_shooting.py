"""The shooting method of Section IV: analytic optima and costates, the PMP on a spacecraft, fallback to SCP."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from escp_drake import NewtonParameters
from escp_drake import EscpParameters, Problem, Status, euclidean_rows, linear_constraint, solve
from escp_drake.finish.shooting import ControlLaw, Shooter, ShootingParameters, StateCostateFlow, shoot
from escp_drake.systems import double_integrator
from escp_drake.robots.spacecraft import spacecraft_problem
from escp_drake.sim.validation import validate

from conftest import torus_problem

M, T, K = 7.0, 10.0, 60


def _rest(d):
    return np.concatenate([d, np.zeros(3)])


METHODS = ["multiple", "single"]
CONTINUOUS = {m: ShootingParameters(method=m, control="continuous") for m in METHODS}


@pytest.mark.parametrize("method", METHODS)
def test_double_integrator_matches_the_analytic_optimum_and_costates(method):
    d = np.array([1.5, -0.7, 0.4])
    problem = Problem(
        double_integrator(3, mass=M), T, K, np.zeros(6), [linear_constraint(T, euclidean_rows(_rest(d), 6))]
    )
    scp = solve(problem)
    rep = shoot(problem, scp.duals, scp.states, scp.omega, CONTINUOUS[method])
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
    problem = Problem(
        double_integrator(3, mass=M),
        T,
        K + 1,
        np.zeros(6),
        [linear_constraint(T / 2, euclidean_rows(_rest(d1), 6)), linear_constraint(T, euclidean_rows(_rest(d2), 6))],
    )
    scp = solve(problem)
    rep = shoot(problem, scp.duals, scp.states, scp.omega, CONTINUOUS[method])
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
    rep = shoot(
        problem, scp.duals, scp.states, scp.omega, ShootingParameters(substeps=4, method=method, control="continuous")
    )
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


def test_held_controls_match_the_exact_sampled_data_optimum():
    """With one control per interval (the default), the optimum is that of the exact zero-order-hold
    discretisation: a least-norm problem, solved here in closed form."""
    d = np.array([1.5, -0.7, 0.4])
    problem = Problem(
        double_integrator(3, mass=M), T, K, np.zeros(6), [linear_constraint(T, euclidean_rows(_rest(d), 6))]
    )
    scp = solve(problem)
    rep = shoot(problem, scp.duals, scp.states, scp.omega, ShootingParameters(), U=scp.controls)
    assert rep.success, rep.message
    h = T / (K - 1)
    # x_K = sum_k Phi^{K-1-k} Gamma u_k, Phi = [[I, hI], [0, I]], Gamma = [[h^2/2 I], [h I]] / m
    G = np.hstack([np.vstack([(h**2 / 2 + h * h * (K - 2 - k)) * np.eye(3), h * np.eye(3)]) / M for k in range(K - 1)])
    u = np.linalg.lstsq(G, _rest(d), rcond=None)[0].reshape(K - 1, 3)  # least norm
    assert np.abs(rep.controls - u).max() < 1e-8 * np.abs(u).max()
    assert abs(h * float(np.sum(u * u)) / rep.continuous_cost - 1.0) < 1e-8
    # the costate's scale is the PMP's (u = R^-1 mean(B'p) / 2): the duals predict it to O(h^2)
    assert rep.dual_agreement < 1e-2


@pytest.fixture(scope="module", params=[("multiple", "held"), ("single", "continuous")])
def spacecraft_shooting(request):
    problem, flyer = spacecraft_problem(seed=1)
    sp = ShootingParameters(method=request.param[0], control=request.param[1])
    result = solve(problem, EscpParameters(finishes=(sp,)))
    return problem, flyer, result, sp.control


def test_spacecraft_shooting_finishes_the_solve_and_validates(spacecraft_shooting):
    problem, flyer, result, _ = spacecraft_shooting
    assert result.status is Status.CONVERGED and result.finished_by == "shooting", result.message
    rep = [s for s in result.attempts("shooting") if s.success][0]
    scp = solve(problem, EscpParameters(finishes=()))
    assert result.iterations < scp.iterations
    assert result.cost <= scp.cost * (1 + 1e-7)  # the paper's observation: shooting lands at least as low
    assert rep.contacts and all(
        0 < c.nu <= result.omega * problem.knot_weights[c.knot] for c in rep.contacts if c.nu > 0
    )
    report = validate(problem, result, flyer)
    assert report.passed, report.failures
    assert report.min_signed_distance >= 0.0
    assert result.manifold_error < 1e-6


def test_spacecraft_shooting_satisfies_the_pmp(spacecraft_shooting):
    """Adjoint equation (against an independent RK45 integration), maximality, transversality.

    Tolerances: the shooting integrates with fixed-step RK4 at h = T/(K-1) ~ 0.5 s, so over one
    interval the adjoint agrees with a 1e-12-tolerance RK45 to ~1e-8 relative; maximality is
    checked against 50 random controls in U per sampled interval (held controls: of the
    interval-mean Hamiltonian); transversality to the Gauss-Newton tolerance.
    """
    problem, _, result, control = spacecraft_shooting
    rep = [s for s in result.attempts("shooting") if s.success][0]
    held = control == "held"
    flow = StateCostateFlow(problem)
    law = ControlLaw(problem)
    N, m = problem.system.state_dim, problem.system.control_dim
    cs = problem.system.control_set
    rng = np.random.default_rng(0)

    def sample_in_U():
        u = rng.normal(size=m) * 0.05
        for ball in cs.balls:
            idx = list(ball.indices)
            n = np.linalg.norm(u[idx])
            if n > ball.radius:
                u[idx] *= ball.radius / n
        return u

    worst = 0.0
    for k in range(0, problem.num_knots - 1, 9):
        z0 = np.concatenate([rep.states[k], rep.costates[k, 1], np.zeros(m)])
        uk = rep.controls[k]

        def rhs(_, z):
            if held:
                F, Pd, bb, _ = flow.rhs_held(z[None, :N], z[None, N : 2 * N], uk[None])
            else:
                F, Pd, u, _ = flow.rhs(z[None, :N], z[None, N : 2 * N])
                bb = u  # unused
            return np.concatenate([F[0], Pd[0], bb[0]])

        h = problem.times[k + 1] - problem.times[k]
        sol = solve_ivp(rhs, (problem.times[k], problem.times[k + 1]), z0, method="RK45", rtol=1e-12, atol=1e-14)
        z1 = np.concatenate([rep.states[k + 1], rep.costates[k + 1, 0]])
        worst = max(worst, float(np.abs(sol.y[: 2 * N, -1] - z1).max() / max(1.0, np.abs(z1).max())))
        if held:
            # u_k maximises the interval's mean Hamiltonian b_k . u - u'Ru over U
            b = sol.y[2 * N :, -1] / h
            Hbar = lambda u: float(b @ u - u @ problem.cost_R @ u)
            assert np.allclose(uk, law(b[None])[0], atol=1e-9)
        else:
            x, p = rep.states[k], rep.costates[k, 1]
            B = problem.system.input_matrices(x[None])[0]
            uk = law((B.T @ p)[None])[0]
            Hbar = lambda u: float(p @ (B @ u) - u @ problem.cost_R @ u)
        for _ in range(50):
            assert Hbar(sample_in_U()) <= Hbar(uk) + 1e-15
    assert worst < 1e-7

    # transversality: p(T+) lies in the row space of the goal Jacobian
    _, J = problem.constraints[-1].evaluate(rep.states[-1])
    pT = rep.costates[-1, 1]
    resid = pT - J.T @ np.linalg.lstsq(J.T, pT, rcond=None)[0]
    assert np.abs(resid).max() < 1e-8 * (1 + np.abs(pT).max())


def test_a_failing_shooting_falls_back_to_scp():
    # tried at the first accepted iteration, far from the solution, with one Gauss-Newton step
    problem, _ = spacecraft_problem(seed=1)
    sp = ShootingParameters(trigger_step=1.0, max_newton=1, max_attempts=2)
    result = solve(problem, EscpParameters(finishes=(sp,)))
    assert result.status is Status.CONVERGED and result.finished_by == "scp"
    assert len(result.attempts("shooting")) == 2 and not any(s.success for s in result.attempts("shooting"))
    scp = solve(problem, EscpParameters(finishes=()))
    assert abs(result.cost - scp.cost) < 1e-9 * scp.cost


def test_shooting_bad_input_is_rejected_before_any_work():
    with pytest.raises(ValueError, match="shooting.substeps"):
        ShootingParameters(substeps=0)
    with pytest.raises(ValueError, match="shooting.tolerance"):
        ShootingParameters(tolerance=float("nan"))
    with pytest.raises(ValueError, match="shooting.method"):
        ShootingParameters(method="double")
    with pytest.raises(ValueError, match="needs shooting.method = 'multiple'"):
        ShootingParameters(method="single", control="held")
    with pytest.raises(ValueError, match=r"parameters.finishes\[1\]"):
        EscpParameters(finishes=(NewtonParameters(), "yes"))
    problem = Problem(
        double_integrator(3, mass=M),
        T,
        K,
        np.zeros(6),
        [linear_constraint(T, euclidean_rows(_rest(np.ones(3)), 6))],
        cost=__import__("escp_drake").Cost(R=np.array([[1.0, 0.5, 0], [0.5, 1.0, 0], [0, 0, 1.0]])),
    )
    # an unbounded U needs no projection: any R works
    Shooter(problem, 10.0)
    from escp_drake.systems import double_integrator as di

    boxed = Problem(
        di(3, mass=M, force_limit=1.0),
        T,
        K,
        np.zeros(6),
        [linear_constraint(T, euclidean_rows(_rest(np.ones(3)), 6))],
        cost=problem.cost,
    )
    with pytest.raises(ValueError, match="multiple of the identity on the ball inputs"):
        Shooter(boxed, 10.0)
