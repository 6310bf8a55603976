import numpy as np
import pytest

from escp_drake import Problem, linear_constraint, torus_rows
from escp_drake.model.manifolds import torus_embed
from escp_drake.systems import torus_kinematics


def newton_jacobian_check(problem, result):
    """(J_F v, (F(w + eps v) - F(w - eps v)) / 2 eps, the active set) of the KKT Newton finish at the
    SCP iterate ``result``, with every candidate's multiplier raised by 1e-3 so that each
    candidate's Hessian term is in play; v is a seeded random direction."""
    from escp_drake.finish.newton import KktSystem, NewtonParameters

    r = result
    kkt = KktSystem(problem, r.omega, NewtonParameters())
    act = kkt.initial_active_set(r.states, r.controls, r.duals)
    y, lam = kkt.initial_multipliers(r.duals, act)
    lam = lam + 1e-3
    z = kkt.pack(r.states, r.controls)
    J = kkt.jacobian(r.states, r.controls, y, lam, act)
    v = np.random.default_rng(0).standard_normal(J.shape[0])
    n, ny = z.size, y.size

    def F_at(w):
        X, U = kkt.unpack(z + w[:n])
        return kkt.residual(X, U, y + w[n : n + ny], lam + w[n + ny :], act)

    eps = 1e-6
    return J @ v, (F_at(eps * v) - F_at(-eps * v)) / (2 * eps), act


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
