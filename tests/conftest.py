import numpy as np
import pytest

from escp_drake import Problem, linear_constraint, torus_rows
from escp_drake.manifolds import torus_embed
from escp_drake.systems import torus_kinematics


def torus_problem(n=3, K=40, T=10.0, seed=0, **kwargs):
    """A torus rest-to-rest problem with a straight-line (in angles) initial guess."""
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-2.0, 2.0, n)
    qf = rng.uniform(-2.0, 2.0, n)
    system = kwargs.pop("system", torus_kinematics(n))
    s = np.linspace(0.0, 1.0, K)[:, None]
    guess = (torus_embed(q0 + s * (qf - q0)), np.zeros((K - 1, n)))
    problem = Problem(
        system,
        T,
        K,
        torus_embed(q0),
        [linear_constraint(T, torus_rows(qf, 2 * n))],
        initial_guess=kwargs.pop("initial_guess", guess),
        **kwargs,
    )
    return problem, q0, qf


@pytest.fixture
def torus():
    return torus_problem()
