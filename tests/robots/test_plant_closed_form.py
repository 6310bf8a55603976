"""The closed-form plant dynamics (robots/plant_closed_form.py) against the AutoDiffXd route, and the
expression compiler behind them against pydrake's own evaluation."""

import numpy as np
import pytest
import pydrake.symbolic as sym

from escp_drake.robots.drake_models import example_model, example_problem
from escp_drake.robots.expression_compiler import UnsupportedExpression, compile_expressions
from escp_drake.robots.plant_closed_form import MAX_VELOCITIES, ClosedFormDynamics
from escp_drake.transcription import discretization


def test_compiled_expressions_match_pydrake_evaluate():
    x, y = sym.Variable("x"), sym.Variable("y")
    exprs = [
        2 * sym.sin(x) * sym.cos(y) + x**2 - 3 * y,
        x**3 / (1 + y * y) + sym.atan2(x, y) + sym.sqrt(sym.abs(x)) + sym.exp(-y),
        sym.tanh(x) * sym.pow(y, x) + sym.log(2 + sym.cos(x)),
        sym.Expression(1.5),  # a constant output is broadcast to every row
    ]
    f = compile_expressions(exprs, [x, y])
    rng = np.random.default_rng(0)
    Z = rng.uniform(0.2, 2.0, (7, 2))
    out = f(Z)
    want = np.array([[e.Evaluate({x: z[0], y: z[1]}) for e in exprs] for z in Z])
    np.testing.assert_allclose(out, want, rtol=1e-14, atol=1e-14)


def test_unsupported_node_is_refused():
    x = sym.Variable("x")
    with pytest.raises(UnsupportedExpression, match="Floor"):
        compile_expressions([sym.floor(x) + 1.0], [x])
    with pytest.raises(UnsupportedExpression, match="not an input"):
        compile_expressions([x + sym.Variable("w")], [x])


@pytest.mark.parametrize("name", ["pendulum", "acrobot", "cart-pole"])
def test_closed_form_equals_autodiff(name):
    dyn = example_model(name).dynamics
    assert dyn.closed_form is not None
    rng = np.random.default_rng(3)
    K = 9
    Q = rng.uniform(-3, 3, (K, dyn.nq))
    V = rng.uniform(-3, 3, (K, dyn.nv))
    U = rng.uniform(-5, 5, (K, dyn.nu))
    closed = dyn.closed_form.jacobians(Q, V, U)
    ad = dyn.autodiff_jacobians(Q, V, U)
    for c, a in zip(closed, ad):
        np.testing.assert_allclose(c, a, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))
    np.testing.assert_allclose(dyn.closed_form.input_matrices(Q), ad[3], atol=1e-13)
    np.testing.assert_allclose(dyn.closed_form.accelerations(Q, V, U), ad[0], atol=1e-12 * max(1, np.abs(ad[0]).max()))


@pytest.mark.parametrize("name", ["acrobot", "cart-pole"])
def test_gauss_linearisation_unchanged(name):
    """The torque plant's Gauss-step linearisation is today's (AutoDiffXd) to 1e-12."""
    problem, model = example_problem(name, seed=11)
    dyn = model.dynamics
    rng = np.random.default_rng(5)
    X = problem.initial_guess[0] + 0.2 * rng.standard_normal(problem.initial_guess[0].shape)
    U = rng.uniform(-2, 2, problem.initial_guess[1].shape)
    args = (problem.system, problem.discretization, X, U, problem.steps, problem.substeps)
    discretization.clear_stage_cache()
    fast = discretization.linearize(*args)
    try:
        dyn.use_closed_form = False
        discretization.clear_stage_cache()
        slow = discretization.linearize(*args)
    finally:
        dyn.use_closed_form = True
        discretization.clear_stage_cache()
    for name_, a, b in zip(
        ("r", "Jx0", "Jx1", "Ju"),
        (fast.residual, fast.jac_x0, fast.jac_x1, fast.jac_u),
        (slow.residual, slow.jac_x0, slow.jac_x1, slow.jac_u),
    ):
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.abs(b).max()), name_


def test_long_chains_keep_the_autodiff_route():
    class Plant:
        def num_velocities(self):
            return MAX_VELOCITIES + 1

    assert ClosedFormDynamics.build(Plant(), np.eye(1)) is None
