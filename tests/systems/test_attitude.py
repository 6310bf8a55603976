"""A quaternion in R^4 with a time-varying angular velocity: the discretisation sets the manifold error."""

import numpy as np

from escp_drake import Status, solve
from escp_drake.examples import attitude_slew
from escp_drake.model.manifolds import quat_angle_between


def _goal_attitude(problem):
    C = problem.constraints[-1].matrix[:, :4]
    # the goal rows are vec(conj(q_g) * q); q_g spans their null space
    _, _, vt = np.linalg.svd(C)
    return vt[-1]


def test_midpoint_keeps_the_unit_quaternion_exactly():
    problem = attitude_slew(seed=2)
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    w = result.states[:, 4:7]
    assert np.ptp(np.linalg.norm(w, axis=1)) > 0.01  # the angular velocity does vary
    assert result.manifold_error <= 1e-10
    assert quat_angle_between(result.states[-1, :4], _goal_attitude(problem)) < 1e-7
    assert np.max(np.abs(w[-1])) < 1e-9
    # nothing in the program constrains |q|: besides the trust region (on the step x - x_k),
    # every conic binding is on controls only
    from escp_drake import ConvexSolverParameters, EscpParameters, EscpSolver

    # every screened term in (the cones are added by the first update), then the program as solved
    solver = EscpSolver(
        problem, EscpParameters(convex=ConvexSolverParameters(screen_controls=False, screen_trust_region=False))
    )
    assert solver.solve().status is Status.CONVERGED
    prog = solver.prog
    q_vars = {v.get_id() for v in solver.builder.X[:, :4].reshape(-1)}
    # the rotated cones are the trust region's, one per knot after the first
    assert len(prog.rotated_lorentz_cone_constraints()) == len(solver.builder.tr_bindings) == problem.num_knots - 1
    cones = prog.lorentz_cone_constraints()
    assert len(cones) == problem.num_knots - 1  # the torque ball
    for binding in cones:
        assert not q_vars & {v.get_id() for v in binding.variables()}
    assert not prog.generic_constraints() and not prog.quadratic_constraints()


def test_trapezoidal_drift_matches_the_estimate():
    problem = attitude_slew(seed=2, discretization="trapezoidal")
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    h = problem.steps[0]
    wmax = float(np.max(np.linalg.norm(result.states[:, 4:7], axis=1)))
    estimate = h**2 * wmax**2 / 16.0
    drift = float(np.max(np.abs(np.sum(result.states[:, :4] ** 2, axis=1) - 1.0)))
    print(f"trapezoidal |q|^2 drift {drift:.3e}, estimate h^2 |w|^2 / 16 = {estimate:.3e}")
    # the equations hold to round-off, yet |q| drifts, by the estimate's order of magnitude
    assert result.dynamics_error < 1e-10
    assert 0.5 * estimate < drift < 1.5 * estimate


def test_gauss2_keeps_the_unit_quaternion_and_is_fourth_order():
    from escp_drake.transcription import discretization

    problem = attitude_slew(seed=2, discretization="gauss2")
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    assert result.manifold_error <= 1e-10 and result.dynamics_error < 1e-12
    # one step from a state with |w| = 0.8 rad/s against a fine RK4 reference: the local error
    # falls as h^5 (32 times per halving), the midpoint rule's as h^3 (8 times)
    system = problem.system
    x = np.concatenate([[1.0, 0.0, 0.0, 0.0], [0.5, -0.4, 0.5]])[None]
    u = np.array([[0.01, 0.02, -0.01]])

    def exact(H, n=4000):
        y, dt = x.copy(), H / n
        for _ in range(n):
            k1 = system.f(y, u)
            k2 = system.f(y + dt / 2 * k1, u)
            k3 = system.f(y + dt / 2 * k2, u)
            k4 = system.f(y + dt * k3, u)
            y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y

    errors = []
    for H in (0.5, 0.25):
        st = discretization.gauss2_stages(system, x, u, np.array([H]))
        step = x + H / 2 * st.slopes.sum(axis=1)
        errors.append(float(np.abs(step - exact(H)).max()))
        assert abs(np.linalg.norm(step[0, :4]) - 1.0) < 1e-15
    assert 25.0 < errors[0] / errors[1] < 40.0, errors


def test_mrp_chart_flow_is_the_quaternion_flow():
    """The free flyer in MRPs (the benchmark's scp-chart) integrates to the same attitude as in quaternions."""
    from scipy.integrate import solve_ivp

    from escp_drake.robots.spacecraft import free_flyer
    from escp_drake.benchmark.spacecraft_mrp import free_flyer_mrp, to_mrp_states, to_quaternion_states

    fq, fm = free_flyer(), free_flyer_mrp()
    rng = np.random.default_rng(0)
    q0 = rng.standard_normal(4)
    x0 = np.concatenate([rng.standard_normal(6), q0 / np.linalg.norm(q0), 0.3 * rng.standard_normal(3)])
    u = lambda t: np.array([0.1 * np.sin(t), 0.2, -0.1, 0.01 * np.cos(t), 0.02, -0.01])
    xq = solve_ivp(lambda t, x: fq.dynamics(x, u(t)), (0, 5), x0, rtol=1e-12, atol=1e-12).y[:, -1]
    ym = solve_ivp(lambda t, y: fm.dynamics(y, u(t)), (0, 5), to_mrp_states(x0[None])[0], rtol=1e-12, atol=1e-12).y[
        :, -1
    ]
    back = to_quaternion_states(ym[None])[0]
    assert min(np.abs(xq[6:10] - back[6:10]).max(), np.abs(xq[6:10] + back[6:10]).max()) < 1e-9
    assert np.abs(np.delete(xq - back, range(6, 10))).max() < 1e-9
    X, U = rng.standard_normal((5, 12)), rng.standard_normal((5, 6))
    assert fm.jacobian_mismatch(X, U) < 1e-12
