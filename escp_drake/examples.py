"""Built-in example problems, seeded: used by ``escp-drake demo`` and the benchmark script."""

from __future__ import annotations

import numpy as np

from .model.manifolds import quat_from_axis_angle, quat_slerp, torus_embed
from .model.pointwise import euclidean_rows, linear_constraint, quaternion_rows, torus_rows
from .model.problem import Problem
from .systems import double_integrator, rigid_body_attitude, torus_kinematics


def torus_arm(seed: int = 0, n: int = 7, num_knots: int = 120, horizon: float = 30.0, **kwargs) -> Problem:
    """The paper's arm-sized kinematic problem without obstacles: T^7 in R^14, 120 knots, 30 s.

    Start and goal joint angles uniform in [-2, 2] rad; straight-line initialisation in angles.
    """
    rng = np.random.default_rng(seed)
    q0, qf = rng.uniform(-2.0, 2.0, n), rng.uniform(-2.0, 2.0, n)
    s = np.linspace(0.0, 1.0, num_knots)[:, None]
    guess = (torus_embed(q0 + s * (qf - q0)), np.zeros((num_knots - 1, n)))
    return Problem(
        torus_kinematics(n, velocity_limit=1.0),
        horizon,
        num_knots,
        torus_embed(q0),
        [linear_constraint(horizon, torus_rows(qf, 2 * n))],
        initial_guess=guess,
        **kwargs,
    )


def attitude_slew(seed: int = 0, num_knots: int = 100, horizon: float = 50.0, **kwargs) -> Problem:
    """A rest-to-rest slew of an Astrobee-like body (J = 0.1083 I) to a random attitude."""
    rng = np.random.default_rng(seed)
    axis = rng.standard_normal(3)
    qf = quat_from_axis_angle(axis, rng.uniform(1.0, 3.0))
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    s = np.linspace(0.0, 1.0, num_knots)
    X = np.zeros((num_knots, 7))
    X[:, :4] = quat_slerp(q0, qf, s)
    guess = (X, np.zeros((num_knots - 1, 3)))
    system = rigid_body_attitude(0.1083, torque_limit=0.1083 * np.deg2rad(50.0))
    goal = linear_constraint(horizon, quaternion_rows(qf, 7, 0), euclidean_rows(np.zeros(3), 7, 4))
    return Problem(system, horizon, num_knots, X[0], [goal], initial_guess=guess, **kwargs)


def point_mass(seed: int = 0, num_knots: int = 50, horizon: float = 10.0, **kwargs) -> Problem:
    """A 7 kg point mass moved rest to rest by a random displacement in R^3."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(-2.0, 2.0, 3)
    goal = linear_constraint(horizon, euclidean_rows(np.concatenate([d, np.zeros(3)]), 6, 0))
    return Problem(double_integrator(3, mass=7.0), horizon, num_knots, np.zeros(6), [goal], **kwargs)


EXAMPLES = {"torus": torus_arm, "attitude": attitude_slew, "double-integrator": point_mass}
