"""The convex solver's program-dependent options: Clarabel's iterative refinement is off for a QP
and on for a program with cones, and either way the answer is the analytic optimum."""

from __future__ import annotations

import numpy as np
from pydrake.solvers import MathematicalProgram

from escp_drake.transcription.solvers import make_solver


def _qp(rng: np.random.Generator, n: int = 12, m: int = 4):
    """min 1/2 x'Hx + c'x s.t. Ax = b, and its optimum from the KKT system."""
    M = rng.normal(size=(n, n))
    H = M @ M.T + n * np.eye(n)
    c, A, b = rng.normal(size=n), rng.normal(size=(m, n)), rng.normal(size=m)
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(n, "x")
    prog.AddQuadraticCost(H, c, x, is_convex=True)
    prog.AddLinearEqualityConstraint(A, b, x)
    kkt = np.block([[H, A.T], [A, np.zeros((m, m))]])
    optimum = np.linalg.solve(kkt, np.concatenate([-c, b]))[:n]
    return prog, x, optimum


def _refinement(solver) -> int:
    return solver.options.options["Clarabel"].get("iterative_refinement_enable")


def test_qp_without_refinement_reaches_the_kkt_optimum() -> None:
    solver = make_solver("clarabel")
    prog, x, optimum = _qp(np.random.default_rng(3))
    solver.prepare(prog)
    assert _refinement(solver) == 0
    result = solver.solver.Solve(prog, None, solver.options)
    assert result.is_success()
    assert np.allclose(result.GetSolution(x), optimum, atol=1e-9)


def test_a_cone_turns_refinement_back_on_and_the_answer_holds() -> None:
    solver = make_solver("clarabel")
    prog, x, optimum = _qp(np.random.default_rng(4))
    solver.prepare(prog)
    # a cone the optimum keeps strictly: ||x|| <= 2 ||x*||
    r = 2.0 * float(np.linalg.norm(optimum))
    A = np.vstack([np.zeros(x.size), np.eye(x.size)])
    b = np.concatenate([[r], np.zeros(x.size)])
    prog.AddLorentzConeConstraint(A, b, x)
    solver.prepare(prog)
    assert _refinement(solver) == 1
    result = solver.solver.Solve(prog, None, solver.options)
    assert result.is_success()
    assert np.allclose(result.GetSolution(x), optimum, atol=1e-7)


def test_a_users_setting_is_kept() -> None:
    solver = make_solver("clarabel", {"iterative_refinement_enable": True})
    prog, _, _ = _qp(np.random.default_rng(5))
    solver.prepare(prog)
    assert _refinement(solver) == 1
