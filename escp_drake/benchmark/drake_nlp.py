"""What a Drake user would do without this project: one nonlinear program for SNOPT or IPOPT.

The same discretised dynamics as E-SCP as nonlinear equality constraints (one per interval,
the system's own function evaluated on AutoDiffXd; for the Gauss step, its condensed residual
with the gradient of discretization.linearize), the manifold imposed explicitly as
equality constraints (|x_g|^2 = 1 for every unit-norm group at every knot), the same goal
rows, the control set, and the same obstacle penalty in the cost (omega times the hinge sum,
written as a Python cost with its gradient), all from the same straight-line initial guess.
"""

from __future__ import annotations

import time
import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import MathematicalProgram

from ..model.control_set import add_control_set
from ..model.problem import Problem
from ..transcription.solvers import failure_message
from .nlp_solver import solve_program
from .output import MethodOutput

OMEGA = 1e3  # the obstacle penalty's weight (E-SCP ends at omega 10..250 on these instances)


def _midpoint_residual(system, h):
    def residual(z):
        N = system.state_dim
        x0, x1, u = z[:N], z[N : 2 * N], z[2 * N :]
        return x1 - x0 - h * np.asarray(system.dynamics(0.5 * (x0 + x1), u))

    return residual


def _trapezoidal_residual(system, h):
    def residual(z):
        N = system.state_dim
        x0, x1, u = z[:N], z[N : 2 * N], z[2 * N :]
        return x1 - x0 - 0.5 * h * (np.asarray(system.dynamics(x0, u)) + np.asarray(system.dynamics(x1, u)))

    return residual


def _gauss2_residual(system, h, substeps=1):
    """The condensed Gauss step's residual x_{k+1} - Phi(x_k, u_k), its gradient from
    discretization.linearize (the stage equations are solved inside, as E-SCP does)."""
    from ..transcription import discretization

    def residual(z):
        N, ad = system.state_dim, z.dtype == object
        v = ExtractValue(z).reshape(-1) if ad else np.asarray(z, dtype=float)
        X, U = np.vstack([v[:N], v[N : 2 * N]]), v[None, 2 * N :]
        if not ad:
            return discretization.residual(system, "gauss2", X, U, np.array([h]), substeps)[0]
        lin = discretization.linearize(system, "gauss2", X, U, np.array([h]), substeps)
        J = np.hstack([lin.jac_x0[0], lin.jac_x1[0], lin.jac_u[0]])
        return InitializeAutoDiff(lin.residual[0], J @ ExtractGradient(z))[:, 0]

    return residual


def solve_nlp(problem: Problem, solver_name: str, manifold_groups, time_limit: float = 60.0) -> MethodOutput:
    sys = problem.system
    K, N, m = problem.num_knots, sys.state_dim, sys.control_dim
    prog = MathematicalProgram()
    X = prog.NewContinuousVariables(K, N, "x")
    U = prog.NewContinuousVariables(K - 1, m, "u")
    make = {
        "midpoint": _midpoint_residual,
        "trapezoidal": _trapezoidal_residual,
        "gauss2": lambda system, h: _gauss2_residual(system, h, problem.substeps),
    }[problem.discretization]
    for k in range(K - 1):
        prog.AddConstraint(
            make(sys, float(problem.steps[k])), np.zeros(N), np.zeros(N), np.concatenate([X[k], X[k + 1], U[k]])
        )
    prog.AddBoundingBoxConstraint(problem.x0, problem.x0, X[0])
    for c, k in zip(problem.constraints, problem.constraint_knots):
        if c.matrix is None:
            raise NotImplementedError("drake-nlp takes linear pointwise constraints only")
        prog.AddLinearEqualityConstraint(c.matrix, c.offset, X[k])
    for k in range(1, K):
        for g in manifold_groups:
            v = X[k, g]
            prog.AddConstraint(sum(vi * vi for vi in v) == 1.0)
    add_control_set(prog, U, sys.control_set)
    for k in range(K - 1):
        prog.AddQuadraticCost(2.0 * problem.steps[k] * problem.cost_R, np.zeros(m), U[k], is_convex=True)
    w = problem.knot_weights
    if problem.penalties:

        def obstacle_cost(z):
            ad = z.dtype == object
            x = ExtractValue(z).reshape(K, N) if ad else np.asarray(z).reshape(K, N)
            val, grad = 0.0, np.zeros((K, N))
            for pen in problem.penalties:
                G, J = pen.evaluate(x)
                act = G > 0
                val += float(w @ np.where(act, G, 0.0).sum(axis=1))
                grad += w[:, None] * np.einsum("kp,kpn->kn", act.astype(float), J)
            val, grad = OMEGA * val, OMEGA * grad.reshape(-1)
            if not ad:
                return val
            return AutoDiffXd(val, grad @ ExtractGradient(z))

        prog.AddCost(obstacle_cost, X.reshape(-1))
    Xg, Ug = problem.default_guess()
    prog.SetInitialGuess(X, Xg)
    prog.SetInitialGuess(U, Ug)
    start = time.perf_counter()
    res = solve_program(prog, solver_name, time_limit, iteration_limit=3000)
    wall = time.perf_counter() - start
    Xs, Us_ = res.GetSolution(X), res.GetSolution(U)
    from ..transcription import discretization

    r = discretization.residual(sys, problem.discretization, Xs, Us_, problem.steps, problem.substeps)
    status = "converged" if res.is_success() else str(res.get_solution_result()).split(".")[-1]
    message = str(res.get_solution_result()) if res.is_success() else failure_message(res)
    return MethodOutput(
        status, bool(res.is_success()), -1, problem.times, Xs, Us_, wall, float(np.max(np.abs(r))), message
    )
