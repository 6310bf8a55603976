"""TrajOpt's method (Schulman et al. 2014) re-implemented on the project's LEOCP machinery.

Exact l1-penalty sequential quadratic programming: every constraint becomes a penalty, the
dynamics too (|r_lin| through slacks), with merit coefficient mu; a box trust region
|z - z_k| <= delta on every state and control; a step is accepted when the true merit
improvement is at least ``improve_ratio_threshold`` of the model's; the penalty rises by
``merit_coeff_increase_ratio`` in an outer loop until the constraints hold to
``cnt_tolerance``. Defaults are TrajOpt's (its sco solver's defaults).

``manifold_penalty=True`` is the paper's TrajOpt-P: the manifold rows E(x) = 0 penalised too.
The dynamics use the same discretisation (the problem's) as E-SCP, so errors compare.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram

from ..transcription.discrete_problem import DiscreteProblem
from ..model.control_set import add_control_set
from ..model.cost import control_energy
from ..transcription.leocp import DynamicsRows
from ..transcription.penalty_rows import PenaltyRowPool
from ..model.problem import Problem
from ..transcription.solvers import failure_message, make_solver
from .output import MethodOutput


@dataclass
class TrajOptParameters:
    improve_ratio_threshold: float = 0.25
    trust_box_size: float = 0.1
    trust_shrink_ratio: float = 0.1
    trust_expand_ratio: float = 1.5
    min_trust_box_size: float = 1e-4
    min_approx_improve: float = 1e-4
    initial_merit_coeff: float = 10.0
    merit_coeff_increase_ratio: float = 10.0
    max_merit_coeff_increases: int = 5
    cnt_tolerance: float = 1e-4
    max_iter: int = 100
    time_limit: float = 60.0


class TrajOpt:
    def __init__(self, problem: Problem, manifold_groups=None, params: TrajOptParameters | None = None):
        self.p = problem
        self.discrete = DiscreteProblem(problem)
        self.params = params or TrajOptParameters()
        self.groups = list(manifold_groups or [])
        sys = problem.system
        K, N, m = problem.num_knots, sys.state_dim, sys.control_dim
        self.K, self.N, self.m = K, N, m
        self.solver = make_solver("clarabel")
        prog = MathematicalProgram()
        self.prog = prog
        self.X = prog.NewContinuousVariables(K, N, "x")
        self.U = prog.NewContinuousVariables(K - 1, m, "u")
        self.z = np.concatenate([self.X.reshape(-1), self.U.reshape(-1)])
        self.Td = prog.NewContinuousVariables((K - 1) * N, "td")
        self.G_rows = [c.num_rows(problem.x0) for c in problem.constraints]
        self.Tg = prog.NewContinuousVariables(int(sum(self.G_rows)), "tg")
        self.P = int(sum(int(q.num_rows) for q in problem.penalties))
        # the penalised rows screened exactly, as for E-SCP (penalty_rows.py; TrajOpt itself only
        # takes the collision pairs within a contact distance), each at cost mu
        self.pool = PenaltyRowPool(prog, self.X, self.P, np.ones(K)) if self.P else None
        self.Tm = prog.NewContinuousVariables(K * len(self.groups), "tm") if self.groups else np.zeros(0, dtype=object)
        slacks = np.concatenate([self.Td, self.Tg, self.Tm])
        prog.AddBoundingBoxConstraint(0.0, np.inf, slacks)
        self.slack_cost = prog.AddLinearCost(np.ones(slacks.size), 0.0, slacks)
        R = problem.cost_R
        for k in range(K - 1):
            prog.AddQuadraticCost(2.0 * problem.steps[k] * R, np.zeros(m), self.U[k], is_convex=True)
        prog.AddBoundingBoxConstraint(problem.x0, problem.x0, self.X[0])
        add_control_set(prog, self.U, sys.control_set)
        self.box = prog.AddBoundingBoxConstraint(-np.inf, np.inf, self.z)
        self.dyn_rows = DynamicsRows(K, N, m)
        self.bindings = []

    # -- the nonlinear problem -------------------------------------------------------------
    def violations(self, X, U):
        """(dynamics |r|_1, goal |G|_1, hinge sum, manifold |E|_1) at (X, U)."""
        r = self.discrete.residual(X, U)
        g = sum(float(np.abs(v).sum()) for v in self.discrete.constraint_values(X))
        h = self.discrete.hinge_sum(X)
        e = sum(float(np.abs(np.sum(X[:, gi] ** 2, axis=1) - 1.0).sum()) for gi in self.groups)
        return float(np.abs(r).sum()), g, h, e

    def cost(self, U):
        return control_energy(self.p.steps, U, self.p.cost_R)

    def merit(self, X, U, mu):
        return self.cost(U) + mu * sum(self.violations(X, U))

    # -- one convex subproblem -------------------------------------------------------------
    def _write(self, X, U, delta, mu):
        p, K = self.p, self.K
        for b in self.bindings:
            self.prog.RemoveConstraint(b)
        self.bindings = []
        lin = self.discrete.linearize_dynamics(X, U)
        A, b = self.dyn_rows.rows(lin, X, U)
        nd = A.shape[0]
        I = sp.identity(nd, format="csc")
        M = sp.vstack([sp.hstack([A, -I]), sp.hstack([A, I])], format="csc")
        self.bindings.append(
            self.prog.AddLinearConstraint(
                M,
                np.concatenate([np.full(nd, -np.inf), b]),
                np.concatenate([b, np.full(nd, np.inf)]),
                np.concatenate([self.z, self.Td]),
            )
        )
        off = 0
        for c, k, n in zip(p.constraints, p.constraint_knots, self.G_rows):
            g, J = c.evaluate(X[k])
            rhs = J @ X[k] - g
            t = self.Tg[off : off + n]
            off += n
            self.bindings.append(
                self.prog.AddLinearConstraint(
                    np.hstack([J, -np.eye(n)]), np.full(n, -np.inf), rhs, np.concatenate([self.X[k], t])
                )
            )
            self.bindings.append(
                self.prog.AddLinearConstraint(
                    np.hstack([J, np.eye(n)]), rhs, np.full(n, np.inf), np.concatenate([self.X[k], t])
                )
            )
        if self.P:
            vals, jacs = zip(*[q.evaluate(X) for q in p.penalties])
            self._G, self._J = np.concatenate(vals, axis=1), np.concatenate(jacs, axis=1)
            required, _ = self.pool.select(self._G, self._J)
            self.pool.write(self._G, self._J, X, mu, required)
        for gi_idx, gi in enumerate(self.groups):
            # E_lin = E + 2 x_ref . (x - x_ref) = 2 x_ref . x - (|x_ref|^2 + 1)
            t = self.Tm[gi_idx * K : (gi_idx + 1) * K]
            for k in range(K):
                a = 2.0 * X[k, gi]
                c0 = float(X[k, gi] @ X[k, gi]) + 1.0
                v = np.concatenate([self.X[k, gi], [t[k]]])
                self.bindings.append(
                    self.prog.AddLinearConstraint(np.concatenate([a, [-1.0]])[None, :], [-np.inf], [c0], v)
                )
                self.bindings.append(
                    self.prog.AddLinearConstraint(np.concatenate([a, [1.0]])[None, :], [c0], [np.inf], v)
                )
        zref = np.concatenate([X.reshape(-1), U.reshape(-1)])
        self.box.evaluator().set_bounds(zref - delta, zref + delta)
        self.slack_cost.evaluator().UpdateCoefficients(np.full(self.slack_cost.variables().size, mu))

    def solve(self) -> MethodOutput:
        prm, p = self.params, self.p
        start = time.perf_counter()
        X, U = p.default_guess()
        mu, delta, it = prm.initial_merit_coeff, prm.trust_box_size, 0
        status, message = "penalty_limit", ""
        idx = self.prog.FindDecisionVariableIndices(self.z)
        for _increase in range(prm.max_merit_coeff_increases + 1):
            while it < prm.max_iter:
                if time.perf_counter() - start > prm.time_limit:
                    status, message = "time_limit", f"{prm.time_limit} s used"
                    break
                it += 1
                self._write(X, U, delta, mu)
                for screening_round in range(4):
                    self.solver.prepare(self.prog)
                    res = self.solver.solver.Solve(self.prog, None, self.solver.options)
                    if not res.is_success():
                        return self._out("solver_failure", False, it, X, U, start, failure_message(res))
                    zval = res.get_x_val()[idx]
                    Xn, Un = (
                        zval[: self.K * self.N].reshape(self.K, self.N),
                        zval[self.K * self.N :].reshape(self.K - 1, self.m),
                    )
                    if self.pool is None or not self.pool.refill(
                        self._G, self._J, X, Xn, mu, everything=screening_round == 2
                    ):
                        break
                merit_ref = self.merit(X, U, mu)
                approx = merit_ref - float(res.get_optimal_cost())
                if approx < prm.min_approx_improve:
                    break
                exact = merit_ref - self.merit(Xn, Un, mu)
                if exact / approx > prm.improve_ratio_threshold:
                    X, U = Xn, Un
                    delta *= prm.trust_expand_ratio
                else:
                    delta *= prm.trust_shrink_ratio
                    if delta < prm.min_trust_box_size:
                        break
            if status == "time_limit":
                break
            if max(self.violations(X, U)) <= prm.cnt_tolerance:
                status = "converged"
                break
            if it >= prm.max_iter:
                status, message = "iteration_limit", f"{prm.max_iter} iterations"
                break
            mu *= prm.merit_coeff_increase_ratio
            delta = max(delta, prm.min_trust_box_size / prm.trust_shrink_ratio)
        return self._out(status, status == "converged", it, X, U, start, message)

    def _out(self, status, ok, it, X, U, start, message):
        r = self.discrete.residual(X, U)
        return MethodOutput(
            status, ok, it, self.p.times, X, U, time.perf_counter() - start, float(np.max(np.abs(r))), message
        )
