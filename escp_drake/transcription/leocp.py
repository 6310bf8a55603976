"""(LEOCP)_k, the linearised embedded optimal control problem, as one Drake MathematicalProgram.

Built once per solve; every SCP iteration writes new coefficients into the same bindings
(``Binding.evaluator().UpdateCoefficients``) instead of making a new program.

Decision variables: states X (K, N), controls U (K-1, m) held over each interval, slacks S
of the penalised constraint rows that can matter (escp_drake/transcription/penalty_rows.py screens the
K x P rows, exactly), and (penalty trust region) a slack T_k of the trust-region hinge at each
knot k >= 1 whose cone has been in the program (``LeocpBuilder.T``, made with the cone).

    minimise   sum_k h_k (u_k' R u_k + linearised u_k . F0u(x_k))
             + sum_k w_k (linearised G_a(x_k) + omega sum_j S_kj)          (ref:Cost_k)
             + trust-region term
    subject to x_0 = x0,
               linearised discrete dynamics of every interval, hard           (ref:AffineDynamics_k)
               linearised G^i(x(t_i)) = 0, hard
               S_kj >= 0,  S_kj >= g_j(x_k^-) + dg_j/dx (x_k - x_k^-)
               u_k in U (box bounds; Lorentz cones for balls)

The trust-region term (parameters.gusto.trust_region) is
- "penalty": omega_tr sum_k w_k T_k with T_k >= 0 and ||x_k - x_k^-||^2 <= Delta + T_k (a rotated
  Lorentz cone): exactly omega h(||x - x_k^-||^2 - Delta) with h = max(0, .);
- "hard": ||x_k - x_k^-||^2 <= Delta;
- "quadratic": sum_k (w_k / Delta) ||x_k - x_k^-||^2 (a QP, so OSQP can solve it).
Elastic mode (``set_elastic``): far from a solution the linearisation can make the hard rows
infeasible (a car linearised about zero speed cannot move sideways). There the dynamics and the
pointwise rows get virtual controls, A z - b + V+ - V- = 0 with V+, V- >= 0 at cost
``weight`` (V+ + V-), an exact l1 penalty: the LEOCP is feasible from any reference, and its
slack is zero wherever the hard program is feasible and the weight exceeds its multipliers. The
SCP engine turns it on only when a hard LEOCP fails, and off again (the slack variables leave
the rows) once an accepted step needs none, so that the dynamics hold hard at convergence.
Users may add their own Drake costs and constraints to ``builder.prog``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram

from ..model.control_set import add_screened_control_set
from .discrete_problem import Linearized
from .discretization import Linearization
from .between_knots import IntervalRows
from .penalty_rows import PenaltyRowPool, row_states
from ..model.problem import Problem
from .solvers import ConvexSolver, failure_message


@dataclass
class LeocpSolution:
    success: bool
    message: str
    X: np.ndarray
    U: np.ndarray
    cost: float
    result: object
    # elastic mode (LeocpBuilder.set_elastic): the virtual controls v = V+ - V- of the dynamics rows
    # (K-1, N) and of the pointwise constraints' rows, so that linearised residual = -v
    dynamics_slack: Optional[np.ndarray] = None
    constraint_slack: Optional[list] = None

    @property
    def slack(self) -> float:
        """max |v| over every elastic row: 0 when the program was hard."""
        parts = [] if self.dynamics_slack is None else [self.dynamics_slack.reshape(-1), *self.constraint_slack]
        return float(max((np.max(np.abs(p), initial=0.0) for p in parts), default=0.0))


class _BlockSparse:
    """A sparse matrix of fixed structure whose values are refreshed from dense blocks.

    The structure is decided once (from the blocks' structural non-zeros), and the CSC
    permutation of the values is computed once, so an update is one fancy-index gather.
    """

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]):
        order = sp.csc_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape)
        order.sort_indices()
        self.perm = order.data.astype(np.int64) - 1
        self.indices = order.indices.copy()
        self.indptr = order.indptr.copy()
        self.shape = shape

    def matrix(self, values: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((values[self.perm], self.indices, self.indptr), shape=self.shape)


class DynamicsRows:
    """The linearised dynamics of all intervals as one sparse matrix over [vec(X), vec(U)].

    ``rows(lin, X, U)`` gives (A, b) with A z = b the rows r_k + J (z - z_ref) = 0. The
    structural non-zeros of the Jacobian blocks are decided at the first call and widened
    (``changed`` becomes True) if a later linearisation has a non-zero outside them.
    """

    def __init__(self, K: int, N: int, m: int):
        self.K, self.N, self.m = K, N, m
        self._pattern_A: np.ndarray | None = None
        self._pattern_B: np.ndarray | None = None
        self.changed = False

    def _structure(self, lin: Linearization) -> None:
        eye = np.eye(self.N, dtype=bool)
        patA = eye | (np.abs(lin.jac_x0) > 0).any(axis=0) | (np.abs(lin.jac_x1) > 0).any(axis=0)
        patB = (np.abs(lin.jac_u) > 0).any(axis=0)
        self.changed = False
        if self._pattern_A is not None and not (patA & ~self._pattern_A).any() and not (patB & ~self._pattern_B).any():
            return
        if self._pattern_A is not None:
            patA |= self._pattern_A
            patB |= self._pattern_B
        self._pattern_A, self._pattern_B = patA, patB
        K, N, m = self.K, self.N, self.m
        ar, ac = np.nonzero(patA)
        br, bc = np.nonzero(patB)
        self._ar, self._ac, self._br, self._bc = ar, ac, br, bc
        k = np.arange(K - 1)[:, None]
        rows = np.concatenate([(k * N + ar).reshape(-1), (k * N + ar).reshape(-1), (k * N + br).reshape(-1)])
        cols = np.concatenate(
            [(k * N + ac).reshape(-1), ((k + 1) * N + ac).reshape(-1), (K * N + k * m + bc).reshape(-1)]
        )
        self.sparse = _BlockSparse(rows, cols, ((K - 1) * N, K * N + (K - 1) * m))
        self.changed = True

    def rows(self, lin: Linearization, X: np.ndarray, U: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
        self._structure(lin)
        vals = np.concatenate(
            [
                lin.jac_x0[:, self._ar, self._ac].reshape(-1),
                lin.jac_x1[:, self._ar, self._ac].reshape(-1),
                lin.jac_u[:, self._br, self._bc].reshape(-1),
            ]
        )
        rhs = (
            np.einsum("kij,kj->ki", lin.jac_x0, X[:-1])
            + np.einsum("kij,kj->ki", lin.jac_x1, X[1:])
            + np.einsum("kij,kj->ki", lin.jac_u, U)
            - lin.residual
        )
        return self.sparse.matrix(vals), rhs.reshape(-1)


class LeocpBuilder:
    """Builds (LEOCP)_k once for ``problem`` and updates it in place around each new reference."""

    def __init__(
        self,
        problem: Problem,
        trust_region: str,
        solver: ConvexSolver,
        intervals: Optional[IntervalRows] = None,
        screen_controls: bool = True,
        screen_trust_region: bool = True,
    ):
        if not solver.supports_cones:
            if trust_region != "quadratic":
                raise ValueError(
                    f"parameters.gusto.trust_region = {trust_region!r} needs a conic solver; "
                    f"parameters.convex.name = {solver.name!r} solves QPs only "
                    "(use GustoParameters(trust_region='quadratic') or ConvexSolverParameters(name='clarabel'))"
                )
            if problem.system.control_set.needs_conic_solver:
                raise ValueError(
                    f"system.control_set has Euclidean balls, which parameters.convex.name = {solver.name!r} "
                    "cannot handle; use 'clarabel'"
                )
        self.problem = problem
        self.trust_region = trust_region
        self.solve_count = 0  # convex solves, screening re-solves included
        # the reference of the last update and the last solution's step per knot, which screen
        # the penalty rows and the trust-region cones (see solve)
        self._lin: Optional[Linearized] = None
        self._omega = 0.0
        self._last_step: Optional[np.ndarray] = None
        self._last_U: Optional[np.ndarray] = None
        self._deferred = None  # (result, its penalty multipliers as a memoised call): see deferred_duals
        self.solver = solver
        sys = problem.system
        K, N, m = problem.num_knots, sys.state_dim, sys.control_dim
        self.K, self.N, self.m = K, N, m
        self.h = problem.steps
        self.w = problem.knot_weights
        self.P = int(sum(int(p.num_rows) for p in problem.penalties))
        # the rows between the knots, shared with the DiscreteProblem that evaluates them
        self.intervals = intervals if intervals is not None else IntervalRows(problem.penalties, N)
        self.Q = self.intervals.num_rows

        prog = MathematicalProgram()
        self.prog = prog
        self.X = prog.NewContinuousVariables(K, N, "x")
        self.U = prog.NewContinuousVariables(K - 1, m, "u")
        # the trust-region slacks, made with their knot's first cone: a slack without its cone is
        # zero at every solution, but in the program it costs Clarabel interior-point iterations
        self.T: dict = {}  # k -> (T_k, its linear cost binding)
        self._tr_weight = 0.0
        self.all_vars = np.concatenate([self.X.reshape(-1), self.U.reshape(-1)])
        idx = prog.FindDecisionVariableIndices(self.all_vars)
        nx, nu = K * N, (K - 1) * m
        self._ix, self._iu = np.asarray(idx[:nx]), np.asarray(idx[nx : nx + nu])

        self.initial = prog.AddLinearEqualityConstraint(np.eye(N), problem.x0, self.X[0])
        self.dynamics_rows = DynamicsRows(K, N, m)
        self.dynamics = None
        self.constraints = []
        self.elastic = False
        self._elastic_vars = None  # (V+, V-), made at the first set_elastic(True)
        self._elastic_cost = None
        self._elastic_weight = 0.0
        self._last_AJ = None  # the last dynamics (A, b) and constraint (J, rhs), to rebind on a change of mode
        self._constraint_rows = []
        for c, k in zip(problem.constraints, problem.constraint_knots):
            g, J = c.evaluate(problem.x0)
            self._constraint_rows.append(g.size)
            self.constraints.append(prog.AddLinearEqualityConstraint(J, J @ problem.x0 - g, self.X[k]))
        self.control_box, self.control_balls = add_screened_control_set(prog, self.U, problem.system.control_set)
        self.screen_controls = screen_controls  # False keeps every bound and ball of U in
        self._add_costs()
        self.curvature_costs: list = []  # the second-order term's, one per interval (set_curvature)
        self.control_curvature = None  # or its reduced form's, on U (set_control_curvature)
        self._add_penalty_rows()
        self._add_trust_region(screen_trust_region)

    @property
    def row_screen(self) -> Optional[float]:
        """How far below its kink a knot's penalty row is kept in the LEOCP (PenaltyRowPool.screen);
        None without penalty rows."""
        return None if self.penalty_rows is None else self.penalty_rows.screen

    def retime(self, problem: Problem) -> None:
        """Take ``problem``, the same one but for its horizon, start and guess (a replan's), in place:
        the coefficients that hold the steps h_k and the knot weights w_k are updated, and nothing
        is rebuilt."""
        if problem.num_knots != self.K or problem.system is not self.problem.system:
            raise ValueError("retime: the problem must have the same system and number of knots")
        self.problem = problem
        self.h, self.w = problem.steps, problem.knot_weights
        R = problem.cost_R
        for k, cost in enumerate(self.control_costs):
            cost.evaluator().UpdateCoefficients(2.0 * self.h[k] * R, np.zeros(self.m))
        if self.penalty_rows is not None:
            self.penalty_rows.w = self.w
        if self.interval_rows is not None:
            self.interval_rows.w = self.h
        self.initial.evaluator().UpdateCoefficients(np.eye(self.N), problem.x0)

    # -- construction -----------------------------------------------------------------------
    def _add_costs(self) -> None:
        R = self.problem.cost_R
        self.control_costs = [
            self.prog.AddQuadraticCost(2.0 * self.h[k] * R, np.zeros(self.m), self.U[k], is_convex=True)
            for k in range(self.K - 1)
        ]
        self.linear_cost = self.prog.AddLinearCost(np.zeros(self.all_vars.size), 0.0, self.all_vars)

    def _add_penalty_rows(self) -> None:
        self.penalty_rows = PenaltyRowPool(self.prog, self.X, self.P, self.w) if self.P else None
        # the rows between the knots, weighted h_k in the penalty integral (between_knots.py)
        self.interval_rows = PenaltyRowPool(self.prog, self.X, self.Q, self.h, pairs=True) if self.Q else None

    def _add_trust_region(self, screen: bool) -> None:
        """The trust region's cones, one per knot after the first, each added only while its knot
        can reach the region's edge (see ``solve``): a cone costs Clarabel as much where it
        cannot bind as where it does."""
        N = self.N
        self.tr_bindings: dict = {}
        self.screen_trust_region = screen  # False keeps every cone in
        self._tr_delta = 1.0
        if self.trust_region in ("penalty", "hard"):
            penalty = self.trust_region == "penalty"
            A = np.zeros((N + 2, N + 1 if penalty else N))
            if penalty:
                A[0, 0] = 1.0
            A[2:, -N:] = np.eye(N)
            self._tr_A = np.asfortranarray(A)
            # no cones before the first update, which adds those it needs (all of them at a first
            # iteration, none after a coarse start: see assume_steps); built here, every one was
            # removed again at once after a coarse start
        else:
            self.tr_bindings = {
                k: self.prog.AddQuadraticCost(np.eye(N), np.zeros(N), self.X[k], is_convex=True)
                for k in range(1, self.K)
            }

    def _slack(self, k: int):
        """T_k >= 0 with the cost tr_weight w_k T_k, made at its cone's first use and kept."""
        if k not in self.T:
            t = self.prog.NewContinuousVariables(1, f"t{k}")[0]
            self.prog.AddBoundingBoxConstraint(0.0, np.inf, t)
            self.T[k] = (t, self.prog.AddLinearCost([self._tr_weight * self.w[k]], 0.0, [t]))
        return self.T[k][0]

    def _set_cones(self, knots, Xr: np.ndarray, delta: float) -> None:
        """The trust-region cones ||x_k - Xr_k||^2 <= delta (+ T_k) at exactly ``knots``."""
        knots = set(int(k) for k in knots)
        for k in [k for k in self.tr_bindings if k not in knots]:
            self.prog.RemoveConstraint(self.tr_bindings.pop(k))
        b = np.zeros(self.N + 2)
        b[0], b[1] = delta, 1.0
        for k in sorted(knots):
            b[2:] = -Xr[k]
            if k in self.tr_bindings:
                self.tr_bindings[k].evaluator().UpdateCoefficients(self._tr_A, b)
            else:
                v = np.concatenate([[self._slack(k)], self.X[k]]) if self.trust_region == "penalty" else self.X[k]
                self.tr_bindings[k] = self.prog.AddRotatedLorentzConeConstraint(self._tr_A, b.copy(), v)

    # -- per-iteration update ---------------------------------------------------------------
    # -- elastic mode -----------------------------------------------------------------------
    def _slack_split(self):
        """(V+, V-) of the dynamics rows and of each pointwise constraint's rows."""
        vp, vn = self._elastic_vars
        nd = (self.K - 1) * self.N
        out, row = [], nd
        for n in self._constraint_rows:
            out.append((vp[row : row + n], vn[row : row + n]))
            row += n
        return (vp[:nd], vn[:nd]), out

    def _bind_dynamics(self, A: sp.csc_matrix, b: np.ndarray) -> None:
        if self.dynamics is not None:
            self.prog.RemoveConstraint(self.dynamics)
        z = np.concatenate([self.X.reshape(-1), self.U.reshape(-1)])
        if self.elastic:
            (dp, dn), _ = self._slack_split()
            eye = sp.identity(A.shape[0], format="csc")
            self.dynamics = self.prog.AddLinearEqualityConstraint(
                sp.hstack([A, eye, -eye], format="csc"), b, np.concatenate([z, dp, dn])
            )
        else:
            self.dynamics = self.prog.AddLinearEqualityConstraint(A, b, z)

    def _bind_constraints(self, coefficients: list) -> None:
        _, parts = self._slack_split() if self.elastic else (None, [None] * len(self.constraints))
        for i, ((J, rhs), k) in enumerate(zip(coefficients, self.problem.constraint_knots)):
            self.prog.RemoveConstraint(self.constraints[i])
            if self.elastic:
                vp, vn = parts[i]
                eye = np.eye(J.shape[0])
                self.constraints[i] = self.prog.AddLinearEqualityConstraint(
                    np.hstack([J, eye, -eye]), rhs, np.concatenate([self.X[k], vp, vn])
                )
            else:
                self.constraints[i] = self.prog.AddLinearEqualityConstraint(J, rhs, self.X[k])

    def set_elastic(self, on: bool, weight: float = 0.0) -> None:
        """Virtual controls on the dynamics and pointwise rows (on) or none (off), at cost ``weight``
        per unit of |v|; takes effect at once on the program's last coefficients."""
        if on and self._elastic_vars is None:
            n = (self.K - 1) * self.N + sum(self._constraint_rows)
            vp = self.prog.NewContinuousVariables(n, "vp")
            vn = self.prog.NewContinuousVariables(n, "vn")
            self.prog.AddBoundingBoxConstraint(0.0, np.inf, vp)
            self.prog.AddBoundingBoxConstraint(0.0, np.inf, vn)
            self._elastic_vars = (vp, vn)
            # a unit cost pins the slacks at 0 while they are in no row
            self._elastic_cost = self.prog.AddLinearCost(np.ones(2 * n), 0.0, np.concatenate([vp, vn]))
        if on:
            self._elastic_weight = float(weight)
            self._elastic_cost.evaluator().UpdateCoefficients(np.full(self._elastic_cost.variables().size, weight), 0.0)
        elif self._elastic_cost is not None:
            self._elastic_cost.evaluator().UpdateCoefficients(np.ones(self._elastic_cost.variables().size), 0.0)
        if on == self.elastic:
            return
        self.elastic = on
        if self._last_AJ is not None:
            (A, b), coefficients = self._last_AJ
            self._bind_dynamics(A, b)
            self._bind_constraints(coefficients)

    def update(self, lin: Linearized, delta: float, omega: float, tr_weight: float) -> None:
        """Write the linearisation at ``lin`` with trust region ``delta``, penalty weight ``omega``
        and trust-region penalty weight ``tr_weight``."""
        K, N = self.K, self.N
        A, b = self.dynamics_rows.rows(lin.dynamics, lin.X, lin.U)
        Xr, Ur = lin.X, lin.U
        coefficients = [
            (J, J @ Xr[k] - g)
            for k, g, J in zip(self.problem.constraint_knots, lin.constraint_values, lin.constraint_jacobians)
        ]
        self._last_AJ = ((A, b), coefficients)
        if self.elastic:  # the slack columns ride along: rebinding is as cheap as a sparse update
            self._bind_dynamics(A, b)
            self._bind_constraints(coefficients)
        else:
            if self.dynamics_rows.changed:
                self._bind_dynamics(A, b)
            else:
                self.dynamics.evaluator().UpdateCoefficients(A, b)
            for binding, (J, rhs) in zip(self.constraints, coefficients):
                binding.evaluator().UpdateCoefficients(J, rhs)

        self._lin, self._omega = lin, omega  # the reference the screened terms are checked against
        if self.P:
            pool = self.penalty_rows
            reach = None if self._last_step is None else 2.0 * self._last_step
            required, optional = pool.select(lin.penalty_values, lin.penalty_jacobians, reach)
            pool.write(lin.penalty_values, lin.penalty_jacobians, Xr, omega, required, optional)
        if self.Q:
            pool = self.interval_rows
            reach = None if self._last_step is None else 2.0 * np.maximum(self._last_step[:-1], self._last_step[1:])
            required, optional = pool.select(lin.interval_values, lin.interval_jacobians, reach)
            pool.write(lin.interval_values, lin.interval_jacobians, row_states(Xr, True), omega, required, optional)

        c = np.zeros(self.all_vars.size)
        cx = self.w[:, None] * lin.state_cost_grad
        cx[:-1] += self.h[:, None] * np.einsum("kmn,km->kn", lin.f0u_jac[:-1], Ur)
        c[: K * N] = cx.reshape(-1)
        c[K * N :] = (self.h[:, None] * lin.f0u[:-1]).reshape(-1)
        self.linear_cost.evaluator().UpdateCoefficients(c)
        if tr_weight != self._tr_weight:
            self._tr_weight = tr_weight
            for k, (_, cost) in self.T.items():
                cost.evaluator().UpdateCoefficients([tr_weight * self.w[k]])

        self._update_trust_region(Xr, delta)
        for part in (self.control_box, self.control_balls):
            if part is not None:
                if self.screen_controls:
                    part.select(Ur, self._last_U)  # a rejected step's bounds stay for the retry
                else:
                    part.everything()

    def set_curvature(self, blocks: Optional[np.ndarray], linear: Optional[np.ndarray], lin: Linearized) -> None:
        """The second-order term 1/2 dz' Q_k dz + b_k' dz of every interval, dz = (x_k, x_{k+1}, u_k) less
        the reference ``lin``'s (transcription/lagrangian_hessian.py), or none (``blocks`` None): a
        quadratic cost per interval, made at the first call and updated in place after."""
        K, N = self.K, self.N
        if blocks is None:
            n = 2 * N + self.m
            for cost in self.curvature_costs:
                cost.evaluator().UpdateCoefficients(np.zeros((n, n)), np.zeros(n), 0.0, True)
            return
        Zr = np.concatenate([lin.X[:-1], lin.X[1:], lin.U], axis=1)  # (K-1, 2N + m)
        b = linear - np.einsum("kij,kj->ki", blocks, Zr)
        c = 0.5 * np.einsum("ki,kij,kj->k", Zr, blocks, Zr) - np.einsum("ki,ki->k", linear, Zr)
        if not self.curvature_costs:
            self.curvature_costs = [
                self.prog.AddQuadraticCost(
                    blocks[k], b[k], c[k], np.concatenate([self.X[k], self.X[k + 1], self.U[k]]), is_convex=True
                )
                for k in range(K - 1)
            ]
            return
        for k, cost in enumerate(self.curvature_costs):
            cost.evaluator().UpdateCoefficients(blocks[k], b[k], c[k], True)

    def set_control_curvature(self, Q: Optional[np.ndarray], b: Optional[np.ndarray], lin: Linearized) -> None:
        """The reduced second-order term 1/2 du' Q du + b' du over du = vec(U) less the reference
        ``lin``'s (transcription/condensed_curvature.py), or none (``Q`` None): one quadratic cost
        on every control, made at the first call and updated in place after."""
        n = (self.K - 1) * self.m
        if Q is None:
            if self.control_curvature is not None:
                self.control_curvature.evaluator().UpdateCoefficients(np.zeros((n, n)), np.zeros(n), 0.0, True)
            return
        ur = lin.U.reshape(-1)
        args = (Q, b - Q @ ur, 0.5 * float(ur @ Q @ ur) - float(b @ ur))
        if self.control_curvature is None:
            self.control_curvature = self.prog.AddQuadraticCost(*args, self.U.reshape(-1), is_convex=True)
        else:
            self.control_curvature.evaluator().UpdateCoefficients(*args, True)

    def _update_trust_region(self, Xr: np.ndarray, delta: float) -> None:
        N = self.N
        if self.trust_region in ("penalty", "hard"):
            # cones at the knots whose last step reached 0.9 Delta in ||x - x_k^-||^2 (all of them at
            # the first iteration): few knots reach the region's edge, and a cone elsewhere
            # changes no solution
            if self._last_step is None or not self.screen_trust_region:
                knots = range(1, self.K)
            else:
                knots = np.flatnonzero(self._last_step**2 >= 0.9 * delta)
                knots = knots[knots >= 1]
            self._tr_delta = delta
            self._set_cones(knots, Xr, delta)
        else:
            eye = np.eye(N)
            for k, binding in self.tr_bindings.items():
                c = self.w[k] / delta
                binding.evaluator().UpdateCoefficients(2.0 * c * eye, -2.0 * c * Xr[k], c * float(Xr[k] @ Xr[k]), True)

    def solve(self) -> LeocpSolution:
        """Solve the LEOCP, screened and exact.

        The penalty rows (penalty_rows.py), the trust-region cones, and the bounds and balls of U
        (control_set.ControlBox, ControlBalls) are in the program only where they can matter.
        After a solve, any left-out row that is not strictly negative at the solution, any
        left-out knot that is not strictly inside the region, and any left-out bound or ball that
        the solution does not keep strictly, joins the program, and the LEOCP is solved again,
        until none is left. Each left-out term is then
        zero at the solution, with zero subgradient, and non-negative (or, for a hard region,
        inactive) everywhere, so the solution is the one with every term.
        """
        K, N, m = self.K, self.N, self.m
        pool, lin = self.penalty_rows, self._lin
        cones = self.trust_region in ("penalty", "hard") and lin is not None  # the region is centred at lin.X
        full = False
        for screening_round in range(5):
            self.solver.prepare(self.prog)
            result = self.solver.solver.Solve(self.prog, None, self.solver.options)
            self.solve_count += 1
            if not result.is_success() and not full:
                # a screened LEOCP the solver failed on (a NumericalError): once more with every
                # term in, which is the same program without the screening's near-degenerate rows
                full = True
                if pool is not None and lin is not None:
                    pool.write(lin.penalty_values, lin.penalty_jacobians, lin.X, self._omega, np.arange(K * self.P))
                if self.interval_rows is not None and lin is not None:
                    self.interval_rows.write(
                        lin.interval_values,
                        lin.interval_jacobians,
                        row_states(lin.X, True),
                        self._omega,
                        np.arange((K - 1) * self.Q),
                    )
                if cones:
                    self._set_cones(range(1, K), lin.X, self._tr_delta)
                for part in (self.control_box, self.control_balls):
                    if part is not None:
                        part.everything()
                continue
            if not result.is_success():
                return LeocpSolution(
                    False, failure_message(result), np.empty((K, N)), np.empty((K - 1, m)), np.nan, result
                )
            z = result.get_x_val()
            X = z[self._ix].reshape(K, N)
            U = z[self._iu].reshape(K - 1, m)
            if not (np.isfinite(X).all() and np.isfinite(U).all()):
                return LeocpSolution(False, "solver returned non-finite values", X, U, np.nan, result)
            last = screening_round == 2  # after three rounds every term goes in, which ends the loop for certain
            again = False
            if pool is not None and lin is not None:
                again = pool.refill(lin.penalty_values, lin.penalty_jacobians, lin.X, X, self._omega, everything=last)
            if self.interval_rows is not None and lin is not None:
                if self.interval_rows.refill(
                    lin.interval_values,
                    lin.interval_jacobians,
                    row_states(lin.X, True),
                    row_states(X, True),
                    self._omega,
                    everything=last,
                ):
                    again = True
            if cones:
                step_sq = np.sum((X - lin.X) ** 2, axis=1)
                out = [
                    k for k in range(1, K) if k not in self.tr_bindings and step_sq[k] >= self._tr_delta * (1.0 - 1e-6)
                ]
                if out:
                    self._set_cones(range(1, K) if last else list(self.tr_bindings) + out, lin.X, self._tr_delta)
                    again = True
            for part in (self.control_box, self.control_balls):
                if part is not None and part.refill(U, everything=last):
                    again = True
            if not again:
                break
        if lin is not None:
            self._last_step = np.linalg.norm(X - lin.X, axis=1)  # for the next screening of rows and cones
        self._last_U = U
        sol = LeocpSolution(True, "", X, U, float(result.get_optimal_cost()), result)
        if self.elastic:
            (dp, dn), parts = self._slack_split()
            sol.dynamics_slack = (result.GetSolution(dp) - result.GetSolution(dn)).reshape(K - 1, N)
            sol.constraint_slack = [result.GetSolution(vp) - result.GetSolution(vn) for vp, vn in parts]
        return sol

    def assume_steps(self, steps: np.ndarray) -> None:
        """Screen the next LEOCP's penalty rows and trust-region cones as if the last solve had
        moved knot k by ``steps[k]`` (K,): for a first iterate known to lie near the solution (the
        coarse start's), where screening as at a first iteration would put in every cone and
        every row within the pool's reach. The screening stays exact: a left-out term that the
        solution touches goes in, and the LEOCP is solved again (see solve)."""
        steps = np.asarray(steps, dtype=float)
        if steps.shape != (self.K,) or not np.isfinite(steps).all() or np.any(steps < 0):
            raise ValueError(f"steps must be {self.K} finite non-negative numbers, got shape {steps.shape}")
        self._last_step = steps.copy()

    def duals(self, result) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray, np.ndarray]:
        """(dynamics, initial, constraints, penalties, intervals): the duals of ``result``, the last solve."""
        return self.deferred_duals(result)()

    def deferred_duals(
        self, result
    ) -> Callable[[], tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray, np.ndarray]]:
        """The duals of ``result`` as a call for later: the bindings of this solve are kept, so the
        call stays right after the program has changed (a re-added dynamics binding, a grown pool).
        Reading the dynamics' duals is a pass over every binding, and the SCP needs them only when
        it hands an iterate to a finish, or returns it."""
        dynamics, initial, constraints = self.dynamics, self.initial, list(self.constraints)
        pool, ipool = self.penalty_rows, self.interval_rows
        pool_state = pool.snapshot() if pool is not None else None
        ipool_state = ipool.snapshot() if ipool is not None else None
        K, N = self.K, self.N
        memo: dict = {}

        def penalties():
            # read once: the SCP reads them for the contact set as soon as the iterate is accepted
            if "pen" not in memo:
                memo["pen"] = pool.multipliers(result, pool_state) if pool is not None else np.zeros((K, 0))
                memo["int"] = ipool.multipliers(result, ipool_state) if ipool is not None else np.zeros((K - 1, 0))
            return memo["pen"], memo["int"]

        def materialise():
            dyn = np.asarray(result.GetDualSolution(dynamics)).reshape(K - 1, N)
            ini = np.asarray(result.GetDualSolution(initial)).reshape(-1)
            cons = [np.asarray(result.GetDualSolution(b)).reshape(-1) for b in constraints]
            return (dyn, ini, cons, *penalties())

        self._deferred = (result, penalties)
        return materialise

    def penalty_multipliers(self, result) -> tuple[np.ndarray, np.ndarray]:
        """((K, P), (K-1, Q)): the hinge multipliers of ``result``, the last solve, of the knots'
        rows and of the rows between the knots (see PenaltyRowPool.multipliers)."""
        if self._deferred is not None and self._deferred[0] is result:
            return self._deferred[1]()
        pen = self.penalty_rows.multipliers(result) if self.P else np.zeros((self.K, 0))
        ints = self.interval_rows.multipliers(result) if self.Q else np.zeros((self.K - 1, 0))
        return pen, ints
