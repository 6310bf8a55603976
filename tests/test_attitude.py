"""A quaternion in R^4 with a time-varying angular velocity: the discretisation sets the manifold error."""

import numpy as np

from escp_drake import Status, solve
from escp_drake.examples import attitude_slew
from escp_drake.manifolds import quat_angle_between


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
    from escp_drake import GustoSolver

    solver = GustoSolver(problem)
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
