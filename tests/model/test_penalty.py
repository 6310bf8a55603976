"""Penalised state constraints (the G_b hook obstacles use): avoided when possible, omega_max otherwise."""

from escp_drake import GustoParameters
import numpy as np

from escp_drake import FunctionPenalty, EscpParameters, Status, solve
from escp_drake.model.manifolds import torus_angles, torus_embed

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
    result = solve(problem, EscpParameters(gusto=GustoParameters(omega_max=1e3)))
    assert result.status is Status.OMEGA_MAX_EXCEEDED
    assert result.omega > 1e3
    assert result.penalty > 0


def test_a_penalty_with_only_evaluate_gets_the_declared_defaults_and_the_same_answer():
    """A user's penalty without PenaltyBase (num_rows, name, evaluate) runs the same as the same
    rows as a FunctionPenalty: the capabilities it lacks come from escp_drake.model.penalty.as_penalty."""
    import numpy as np

    import escp_drake as ed
    from escp_drake.robots.collision import SignedDistancePenalty
    from escp_drake.model.penalty import LinearPenalty, PenaltyBase, as_penalty

    class Plain:
        name, num_rows = "plain wall", 1

        def __init__(self, f):
            self.f = f

        def evaluate(self, X):
            return self.f.evaluate(X)

    system = ed.EmbeddedSystem(
        "point",
        2,
        2,
        lambda x, u: u,
        lambda X: np.zeros(np.shape(X)[:-1] + (0,)),
        ed.ControlSet(dim=2, lower=[-3.0, -3.0], upper=[3.0, 3.0]),
    )
    f = ed.FunctionPenalty(lambda x: np.array([0.3**2 - (x[0] - 0.5) ** 2 - x[1] ** 2]), 1, "disc")
    goal = ed.PointwiseConstraint(1.0, matrix=np.eye(2), offset=[1.0, 0.05], name="goal")
    runs = [solve(ed.Problem(system, 1.0, 11, np.zeros(2), [goal], penalties=[p])) for p in (f, Plain(f))]
    assert all(r.converged for r in runs)
    assert np.array_equal(runs[0].states, runs[1].states) and runs[0].cost == runs[1].cost
    wrapped = as_penalty(Plain(f))
    assert isinstance(wrapped, PenaltyBase) and wrapped.between_knots == 0 and not wrapped.has_pair_queries
    G, J, labels = wrapped.evaluate_labelled(np.zeros((3, 2)))
    assert labels == [[0]] * 3 and G.shape == (3, 1)
    assert SignedDistancePenalty.has_pair_queries and SignedDistancePenalty.has_pair_hessians
    assert not LinearPenalty.has_pair_queries and as_penalty(f) is f
