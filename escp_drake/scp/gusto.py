"""GuSTO on one problem's program: (LEOCP)_k iterated until one of the outcomes of Corollary 1.

One :class:`Gusto` owns one LEOCP (one Drake ``MathematicalProgram``, built once, its
coefficients rewritten each iteration) for one :class:`DiscreteProblem`. ``run`` iterates from a
first iterate in named steps, each reading and writing the loop's :class:`Workspace`:

1. ``_iterate``: write the linearisation into the program and solve it (virtual controls when
   the hard program is infeasible);
2. ``_assess``: the candidate's linearisation, acceptance ratio rho, step and tests;
3. ``_decide``: accept or reject it, updating (Delta, omega) (trust_region.py);
4. ``_advance``: the record, and on acceptance the new iterate shown to the finishes;
5. ``_finish``: the first ready finish whose attempt succeeds ends the solve;
6. ``_result``: the end state (the finer check between the knots of a stationary answer) and
   the :class:`ScpResult`.

What comes before and after one run (the coarse start, the stationary guess, the UNSAFE
refinement) is the orchestrator's, :class:`escp_drake.scp.escp_solver.EscpSolver`.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Optional

import numpy as np

from ..finish.base import HingeMultipliers, Iterate
from ..model.penalty import as_penalty
from ..transcription import discretization
from ..transcription.between_knots import declared_samples
from ..transcription.discrete_problem import DiscreteProblem, Linearized
from ..transcription.condensed_curvature import reduced_curvature
from ..transcription.lagrangian_hessian import BandedTest, convexify, hard_rows_gram, point_rows
from ..transcription.leocp import LeocpBuilder, LeocpSolution
from ..transcription.penalty_rows import row_states
from ..transcription.solvers import make_solver
from . import merit
from . import rollout as rollout_module
from .parameters import EscpParameters
from .result import Duals, FinishAttempt, IterationRecord, ScpResult, Status
from .trust_region import TrustRegionState, acceptance_ratio

# interior points per interval at which a stationary answer's rows between the knots are checked:
# finer than the rows of SignedDistancePenalty (1) and twice as fine as the Simulator's validation (4 per interval)
CHECK_SAMPLES = 7


def _with_intervals(knots: np.ndarray, intervals: Optional[np.ndarray]) -> np.ndarray:
    """The knots' rows (K, P) with the rows of interval k (K-1, Q) beside those of knot k, for the
    acceptance ratio and the violation tests, which compare and test rows knot by knot."""
    if intervals is None or not intervals.size:
        return knots
    pad = np.full((1,) + intervals.shape[1:], -1.0)
    return np.concatenate([knots, np.concatenate([intervals, pad], axis=0)], axis=1)


def _relative_change(new: np.ndarray, ref: np.ndarray) -> float:
    if new.size == 0:
        return 0.0
    return float(np.max(np.abs(new - ref)) / max(1.0, float(np.max(np.abs(ref)))))


@dataclasses.dataclass
class Candidate:
    """One LEOCP answer assessed against the iterate (:meth:`Gusto._assess`)."""

    lin: Optional[Linearized]
    finite: bool
    rho: float
    step: float  # relative, in x and u
    step_sq: float  # max_k ||x_k - x_k^-||^2
    tr_violated: bool  # left the penalty trust region
    tr_binding: bool  # the trust region held the step back
    linear_rows_violated: bool  # the linearised penalised rows violated (the LEOCP chose to)
    rows_violated: bool  # the nonlinear penalised rows violated at the candidate
    stationary: bool
    cycling: bool
    dynamics_error: float
    time_linearize: float
    time_constraints: float
    note: str = ""  # what the assessment found that the decision's note does not say
    merit: float = np.nan  # the second-order step's actual / predicted decrease of the l1 merit (merit.py)


def _linearized_rows(lin: Linearized, dX: np.ndarray) -> tuple[np.ndarray, Optional[np.ndarray]]:
    """The penalty rows of the knots (K, P) and between them (K-1, Q; None without any), linearised
    at ``lin`` and taken a step dX."""
    knots = lin.penalty_values + np.einsum("kpn,kn->kp", lin.penalty_jacobians, dX)
    if lin.interval_values is None:
        return knots, None
    return knots, lin.interval_values + np.einsum("kqn,kn->kq", lin.interval_jacobians, row_states(dX, True))


def _read_once(read: Callable) -> Callable:
    """``read`` whose first answer is kept: the rollout, the merit and the next iterate's curvature
    each ask for the same LEOCP's duals, and a read is a pass over the program's bindings."""
    memo: list = []

    def once():
        if not memo:
            memo.append(read())
        return memo[0]

    return once


def _cycling(X_prev: Optional[np.ndarray], X: np.ndarray, X_new: np.ndarray) -> bool:
    """The candidate X_new returns next to the iterate before the current one, X_prev, with a step
    as long as the last: a cycle. GuSTO's rho alone accepted steps that went back and forth between
    two iterates for ever; an oscillation that contracts is left alone."""
    if X_prev is None:
        return False
    step_abs = float(np.max(np.abs(X_new - X)))
    return float(np.max(np.abs(X_new - X_prev))) < 0.1 * step_abs and step_abs >= 0.9 * float(
        np.max(np.abs(X - X_prev))
    )


def _diverged(step: float, step_sq: float, tr_violated: bool) -> Candidate:
    """The candidate where the Gauss stage equations diverged: rejected, as a non-finite one is."""
    return Candidate(
        lin=None,
        finite=False,
        rho=np.inf,
        step=step,
        step_sq=step_sq,
        # a step out of the penalty trust region raises its weight here too: otherwise Delta
        # shrinks below a step the soft region never holds back, and the same candidate returns
        tr_violated=tr_violated,
        tr_binding=True,
        linear_rows_violated=False,
        rows_violated=False,
        stationary=False,
        cycling=False,
        dynamics_error=np.inf,
        time_linearize=0.0,
        time_constraints=0.0,
        note="; the Gauss stage equations diverged at the candidate",
    )


class LazyDuals:
    """The accepted iterate's LEOCP duals, read from the solve only when asked for (a pass over
    the bindings), or set by a finish."""

    def __init__(self) -> None:
        self._duals: Optional[Duals] = None
        self._read: Optional[Callable] = None

    def pending(self, read: Callable) -> None:
        self._duals, self._read = None, read

    def set(self, duals: Duals) -> None:
        self._duals, self._read = duals, None

    def get(self) -> Optional[Duals]:
        if self._read is not None:
            self._duals, self._read = Duals(*self._read()), None
        return self._duals


@dataclasses.dataclass
class Workspace:
    """The state of one run: the iterate and its linearisation, (Delta, omega), the history, the
    finishes, and the end state as far as it is known.

    Invariant: ``lin`` is the linearisation at (``X``, ``U``); ``X_prev`` is the iterate before it
    (None before the first acceptance)."""

    X: np.ndarray
    U: np.ndarray
    lin: Linearized
    state: TrustRegionState
    start: float  # perf_counter at the start of the whole solve (the time limit's origin)
    near: bool  # the first iterate is near a solution (a coarse start's answer, a replan's warm start)
    coarse: Optional[ScpResult]
    finishes: list
    X_prev: Optional[np.ndarray] = None
    history: list = dataclasses.field(default_factory=list)
    duals: LazyDuals = dataclasses.field(default_factory=LazyDuals)
    attempts: list = dataclasses.field(default_factory=list)  # every finish's attempts, in order
    status: Status = Status.ITERATION_LIMIT
    message: str = ""
    last_accepted: int = 0  # the last iteration whose candidate was accepted
    forced: int = 0  # consecutive rejections whose step the hard rows pushed out of the trust region
    last_step: float = np.inf  # the last accepted iteration's relative step
    last_iteration: float = 0.0  # wall time of the last iteration, finishes included
    finished_by: str = "scp"
    iterate: Optional[Iterate] = None  # the last accepted iterate as the finishes saw it
    callback: Optional[Callable[[IterationRecord], None]] = None  # called with each iteration's record
    # the second-order term of the LEOCPs about X (None: first order): a Convexified or a ReducedCurvature
    curvature: Optional[object] = None
    curvature_for: Optional[np.ndarray] = None  # the iterate it was made at
    time_curvature: float = 0.0  # its making's wall time, charged to the iteration that made it
    nu: float = 0.0  # the l1 merit's weight on the rows' residuals (merit.py), never lowered in a run
    gains: Optional[np.ndarray] = None  # the rollout's feedback about X (scp/rollout.py)
    gains_for: Optional[np.ndarray] = None


@dataclasses.dataclass
class _Solved:
    """One LEOCP solved (``Gusto._iterate``): its answer, its duals' reader and its phase times."""

    sol: LeocpSolution
    duals: Callable
    delta: float  # the Delta and omega the LEOCP had
    omega: float
    time_update: float
    time_solve: float


class Gusto:
    """GuSTO (Algorithm 1 of the paper) on the program of one :class:`DiscreteProblem`.

    ``check_between_knots``: a stationary answer is checked on a grid finer than its rows between
    the knots (off for a coarse start's run, whose answer only starts the fine solve, which is
    checked). Bad parameters or solver names raise ``ValueError`` here, before any iteration.
    """

    def __init__(self, discrete: DiscreteProblem, params: EscpParameters, check_between_knots: bool = True):
        self.discrete = discrete
        self.params = params
        self.check_between_knots = check_between_knots
        self.convex_solver = make_solver(params.convex.name, params.convex.options)
        self.builder = LeocpBuilder(
            discrete.problem,
            params.gusto.trust_region,
            self.convex_solver,
            intervals=discrete.intervals,
            screen_controls=params.convex.screen_controls,
            screen_trust_region=params.convex.screen_trust_region,
        )
        self._gradient_bound = 0.0  # the largest penalty-row gradient norm seen in this run
        self._banded: Optional[BandedTest] = None  # the finsler form's test of definiteness, made at its first use

    @property
    def problem(self):
        return self.discrete.problem

    def reset(self) -> None:
        """Forget the row gradients of an earlier run (a new solve on the same program)."""
        self._gradient_bound = 0.0

    def retime(self, problem) -> None:
        """Take ``problem``, a retiming of this one (``Problem.retimed``), in place."""
        self.discrete = self.discrete.retimed(problem)
        self.builder.retime(problem)
        if self.builder.elastic:
            self.builder.set_elastic(False)

    # -- nonlinear evaluations --------------------------------------------------------------
    def _penalty_within(self, X_new: np.ndarray, X_ref: np.ndarray) -> Optional[np.ndarray]:
        """How far below its kink a penalty row at each knot of the candidate X_new can matter to
        the next LEOCP, linearised there: the row pool's screen, plus the reach it gives its
        optional rows (twice this step, PenaltyRowPool.select) times 1.5 x the largest row
        gradient seen (for the gradients' change along the step). Rows deeper than that are left
        out of the LEOCP either way; their hinge is zero. None (every row) before any gradient."""
        screen = self.builder.row_screen
        if screen is None or self._gradient_bound <= 0.0:
            return None
        step = np.linalg.norm(X_new - X_ref, axis=1)
        return screen + 2.0 * step * 1.5 * self._gradient_bound

    def linearize(
        self, X: np.ndarray, U: np.ndarray, within: Optional[np.ndarray] = None
    ) -> tuple[Linearized, float, float]:
        """The linearisation at (X, U) (DiscreteProblem.linearize); its row gradients raise the
        bound that ``_penalty_within`` reads."""
        lin, t_dyn, t_rows = self.discrete.linearize(X, U, within)
        self._gradient_bound = max(self._gradient_bound, lin.gradient_norm())
        return lin, t_dyn, t_rows

    def first_linearization(self, X: np.ndarray, U: np.ndarray, near: bool) -> Linearized:
        """The linearisation at the first iterate; ValueError where the guess cannot be linearised.
        ``near``: the first step is small, so it is screened as a late iteration's: the first
        LEOCP has no trust-region cones and only the rows within the pool's screen, and the
        signed distances are queried only that deep (a deeper row the first step reaches shows at
        the candidate, which is evaluated to the step's reach)."""
        p, builder = self.problem, self.builder
        if near:
            builder.assume_steps(np.zeros(p.num_knots))
        within = None
        if near and builder.row_screen is not None:
            within = np.full(p.num_knots, builder.row_screen)
        try:
            lin, _, _ = self.linearize(X, U, within)
        except discretization.StageEquationsDiverged as exc:
            raise ValueError(
                f"problem.initial_guess: {exc} at the initial guess (h = {float(np.max(p.steps)):.3g} s is too long a "
                f"step for these dynamics there: more knots, or problem.discretization = 'midpoint')"
            ) from None
        if not lin.finite():
            raise ValueError(
                "problem.initial_guess: the dynamics, constraints or cost are not finite at the initial guess"
            )
        return lin

    # -- one run ------------------------------------------------------------------------------
    def run(
        self,
        X: np.ndarray,
        U: np.ndarray,
        lin: Linearized,
        start: float,
        near: bool = False,
        coarse: Optional[ScpResult] = None,
        stationary: Optional[str] = None,
        callback: Optional[Callable[[IterationRecord], None]] = None,
    ) -> ScpResult:
        """Iterate from (X, U), linearised in ``lin``, to one of the outcomes of Corollary 1.
        ``stationary``: the message of a first iterate that is already a KKT point (no iteration is
        taken). ``start``: the solve's start (perf_counter), from which the time limit counts."""
        g = self.params.gusto
        ws = Workspace(
            X=X,
            U=U,
            lin=lin,
            state=TrustRegionState(g.delta0, g.omega0, g.omega0),
            start=start,
            near=near,
            coarse=coarse,
            finishes=[f.create() for f in self.params.finishes],
            message=f"still moving after {g.max_iterations} iterations",
            callback=callback,
        )
        if stationary is not None:
            ws.status, ws.message = Status.CONVERGED, stationary
        iterations = 0 if stationary is not None else g.max_iterations
        for it in range(1, iterations + 1):
            began = time.perf_counter()
            # an iteration that would end past the budget is not started: the limit is kept, not
            # overshot by the length of one iteration
            limit = self.params.time_limit
            if limit is not None and began - start + ws.last_iteration > limit:
                ws.status, ws.message = Status.TIME_LIMIT, f"wall-time budget of {limit} s used"
                break
            solved = self._iterate(ws, it)
            if solved is None:
                break
            rolled = self._rollout(ws, solved) if self.params.rollout else ""
            c = self._assess(ws, solved.sol)
            if ws.curvature is not None and c.finite:
                c.merit = self._merit(ws, solved, c.lin)
            accepted, note = self._decide(ws, solved.sol, c)
            if self._advance(ws, it, solved, c, accepted, note + rolled):
                break
            ws.last_iteration = time.perf_counter() - began
        return self._result(ws)

    def _iterate(self, ws: Workspace, it: int) -> Optional[_Solved]:
        """Write ``ws.lin`` into the LEOCP and solve it; None (and the record and end state of a
        solver failure) when it fails with virtual controls too."""
        g, convex, builder, state = self.params.gusto, self.params.convex, self.builder, ws.state
        # far from a solution the answer only sets the next linearisation point
        if convex.loose_tolerance is not None:
            self.convex_solver.loosen_tolerances(convex.loose_tolerance if ws.last_step > convex.loose_step else None)
        self._curvature(ws)
        t0 = time.perf_counter()
        builder.update(ws.lin, state.delta, state.omega, state.tr_weight)
        t1 = time.perf_counter()
        if builder.elastic:
            builder.set_elastic(True, g.virtual_weight * state.omega)
        sol = builder.solve()
        if not sol.success and not builder.elastic and g.virtual_control:
            # the linearisation about this iterate is infeasible: virtual controls make it feasible
            builder.set_elastic(True, g.virtual_weight * state.omega)
            sol = builder.solve()
        t2 = time.perf_counter()
        if not sol.success:
            nan = np.nan
            ws.history.append(
                IterationRecord(
                    iteration=it,
                    accepted=False,
                    cost=nan,
                    penalty=nan,
                    leocp_cost=nan,
                    delta=state.delta,
                    omega=state.omega,
                    rho=nan,
                    step=nan,
                    dynamics_error=nan,
                    manifold_error=nan,
                    time_linearize=0.0,
                    time_constraints=0.0,
                    time_update=t1 - t0,
                    time_solve=t2 - t1,
                    note=f"solver failed: {sol.message}",
                )
            )
            ws.status, ws.message = Status.SOLVER_FAILURE, f"iteration {it}: {sol.message}"
            return None
        # the duals' bindings are this solve's: read before any change of mode rebinds the rows
        return _Solved(sol, _read_once(builder.deferred_duals(sol.result)), state.delta, state.omega, t1 - t0, t2 - t1)

    def _rollout(self, ws: Workspace, solved: _Solved) -> str:
        """The LEOCP's answer rolled out through the nonlinear dynamics under the feedback of its
        linear model (scp/rollout.py); the rollout replaces it where its l1 merit is lower. Returns
        what the record's note says of it. Not in elastic mode, whose answer is not a step of the
        hard rows."""
        sol, p, d = solved.sol, self.problem, self.discrete
        if self.builder.elastic:
            return ""
        if ws.gains_for is not ws.X:
            rows = [(k, J) for k, J in zip(p.constraint_knots, ws.lin.constraint_jacobians)]
            ws.gains, ws.gains_for = rollout_module.feedback_gains(ws.lin.dynamics, p, rows), ws.X
        rolled = rollout_module.rollout(p, sol.X, sol.U, ws.gains)
        if rolled is None:
            return "; rollout failed (a transition did not solve)"
        nu = max(1.0, 2.0 * merit.multiplier_bound(Duals(*solved.duals())))

        def phi(X, U):
            return merit.l1_merit(
                d.cost(X, U),
                solved.omega,
                d.penalty_integral(X),
                merit.infeasibility(d.residual(X, U), d.constraint_values(X)),
                nu,
            )

        try:
            planned, through = phi(sol.X, sol.U), phi(*rolled)
        except discretization.StageEquationsDiverged:
            return "; the plan's own dynamics diverge: kept"
        if not through < planned:
            return f"; rollout not kept (merit {through:.4g} >= the plan's {planned:.4g})"
        sol.X, sol.U = rolled
        return f"; rolled out (merit {through:.4g} < the plan's {planned:.4g})"

    def _curvature(self, ws: Workspace) -> None:
        """The LEOCP's second-order term about the iterate (transcription/lagrangian_hessian.py), made
        once per iterate from the multipliers of the LEOCP that produced it; none before any
        multipliers (the first iteration is GuSTO's) or with ``params.second_order`` None."""
        so = self.params.second_order
        if so is None or ws.curvature_for is ws.X:
            ws.time_curvature = 0.0
            return
        t0 = time.perf_counter()
        ws.curvature_for, ws.curvature = ws.X, None
        duals = ws.duals.get()
        if duals is not None:
            p, lin = self.problem, ws.lin
            N, m = p.system.state_dim, p.system.control_dim
            H = self.discrete.dynamics_hessian(ws.X, ws.U, -np.asarray(duals.dynamics), so.fd_step)
            goal_rows = [
                (k, J, g) for k, g, J in zip(p.constraint_knots, lin.constraint_values, lin.constraint_jacobians)
            ]
            if so.form == "reduced":
                cost_u = np.kron(np.diag(2.0 * p.steps), p.cost_R)
                ws.curvature = reduced_curvature(H, lin.dynamics, p.x0 - ws.X[0], cost_u, goal_rows)
            else:
                if self._banded is None:
                    self._banded = BandedTest(p.num_knots, N, m)
                cost, gram, gram_linear = hard_rows_gram(lin.dynamics, p.steps, p.cost_R, N, m)
                G, g = point_rows(p.num_knots, N, m, [(0, np.eye(N), ws.X[0] - p.x0)] + goal_rows)
                ws.curvature = convexify(H, cost, gram + G, gram_linear + g, self._banded, N)
        if so.form == "reduced":
            c = ws.curvature
            self.builder.set_control_curvature(None if c is None else c.Q, None if c is None else c.b, ws.lin)
        elif ws.curvature is None:
            self.builder.set_curvature(None, None, ws.lin)
        else:
            self.builder.set_curvature(ws.curvature.blocks, ws.curvature.linear, ws.lin)
        ws.time_curvature = time.perf_counter() - t0

    def _assess(self, ws: Workspace, sol: LeocpSolution) -> Candidate:
        """The LEOCP's answer ``sol`` as a candidate against the iterate: its linearisation,
        acceptance ratio, step and the tests GuSTO's decision needs."""
        g, X, U, lin, state = self.params.gusto, ws.X, ws.U, ws.lin, ws.state
        within = self._penalty_within(sol.X, X)
        dX = sol.X - X
        step = max(_relative_change(sol.X, X), _relative_change(sol.U, U))
        step_sq = float(np.max(np.sum(dX**2, axis=1)))  # max_k ||x_k - x_k^-||^2, the trust region's measure
        tr_excess = step_sq - state.delta
        tr_violated = g.trust_region == "penalty" and tr_excess > g.trust_region_tolerance * max(state.delta, 1.0)
        try:
            cand, t_lin, t_con = self.linearize(sol.X, sol.U, within)
        except discretization.StageEquationsDiverged:
            # the discrete dynamics cannot be evaluated there: a candidate as bad as a non-finite one
            return _diverged(step, step_sq, tr_violated)
        finite = cand.finite()
        pen_lin = _with_intervals(*_linearized_rows(lin, dX))
        pen_new = _with_intervals(cand.penalty_values, cand.interval_values)
        # the linearised residual is -v in elastic mode: the model's error is r + v
        dyn_model_error = (
            cand.dynamics.residual if sol.dynamics_slack is None else cand.dynamics.residual + sol.dynamics_slack
        )
        rho = acceptance_ratio(dyn_model_error, sol.X, pen_new, pen_lin) if finite else np.inf
        # omega rises only when the subproblem itself chose to violate the linearised rows
        # (its slacks are non-zero): omega was too weak. A violation of the nonlinear rows
        # with zero slacks is linearisation error, which the next iterations remove.
        lin_violated = bool(pen_lin.size) and float(np.max(pen_lin)) > g.constraint_tolerance
        pen_violated = bool(pen_new.size) and float(np.max(pen_new)) > g.constraint_tolerance
        return Candidate(
            lin=cand,
            finite=finite,
            rho=rho,
            step=step,
            step_sq=step_sq,
            tr_violated=tr_violated,
            tr_binding=tr_excess > -0.01 * state.delta,
            linear_rows_violated=lin_violated,
            rows_violated=pen_violated,
            # (a loosely solved LEOCP holds the linearised dynamics only to its tolerance: not an end)
            stationary=finite and step <= g.step_tolerance and not tr_violated and self.convex_solver.loose is None,
            cycling=_cycling(ws.X_prev, X, sol.X),
            dynamics_error=float(np.max(np.abs(cand.dynamics.residual), initial=0.0)) if finite else np.inf,
            time_linearize=t_lin,
            time_constraints=t_con,
        )

    def _merit(self, ws: Workspace, solved: _Solved, cand: Linearized) -> float:
        """The second-order step's ratio of actual to predicted decrease of the merit (merit.py):
        l1 with a Lagrangian term, y the candidate LEOCP's multipliers, nu raised to 2x the largest
        multiplier of the iterate's and the candidate's LEOCPs."""
        sol, lin, d, omega = solved.sol, ws.lin, self.discrete, solved.omega
        new_duals = Duals(*solved.duals())
        ws.nu = max(ws.nu, 2.0 * merit.multiplier_bound(ws.duals.get(), new_duals), 1.0)
        y_dyn, y_con = -np.asarray(new_duals.dynamics), [-np.asarray(c) for c in new_duals.constraints]

        def phi(X, U, at: Linearized) -> float:
            return merit.l1_merit(
                d.cost(X, U),
                omega,
                d.linearized_penalty_total(at),
                merit.infeasibility(at.dynamics.residual, at.constraint_values),
                ws.nu,
            ) + merit.lagrangian_term(y_dyn, y_con, at.dynamics.residual, at.constraint_values)

        before, after = phi(ws.X, ws.U, lin), phi(sol.X, sol.U, cand)
        dX, dU = sol.X - ws.X, sol.U - ws.U
        pen_lin, int_lin = _linearized_rows(lin, dX)
        # the linearised rows at the answer: r + J d = -v (v the virtual controls, 0 when hard)
        v_dyn = np.zeros_like(y_dyn) if sol.dynamics_slack is None else -sol.dynamics_slack
        v_con = [np.zeros_like(y) for y in y_con]
        if sol.constraint_slack is not None:
            v_con = [-v for v in sol.constraint_slack]
        model = (
            d.cost(sol.X, sol.U)
            + merit.curvature_value(ws.curvature.hessian, merit.interval_steps(dX, dU))
            + merit.raise_value(getattr(ws.curvature, "raise_matrix", None), dU)
            + omega * d.penalty_total(pen_lin, int_lin)
            + ws.nu * merit.infeasibility(v_dyn, v_con)
            + merit.lagrangian_term(y_dyn, y_con, v_dyn, v_con)
        )
        return merit.merit_ratio(before - after, before - model, before)

    def _decide(self, ws: Workspace, sol: LeocpSolution, c: Candidate) -> tuple[bool, str]:
        """Accept or reject the candidate, updating (Delta, omega, omega_tr): a stationary
        candidate is accepted, with omega raised if it violates the rows or needs virtual controls;
        any other by GuSTO's rule (TrustRegionState.decide)."""
        g, state = self.params.gusto, ws.state
        if c.stationary:
            note = "stationary"
            if c.rows_violated:
                state.omega *= g.gamma_fail
                note += ", penalised constraints violated: omega raised"
            elif sol.slack > g.slack_tolerance:
                state.omega *= g.gamma_fail
                note += ", virtual controls non-zero: omega raised"
            return True, note
        rho = c.rho
        if not np.isnan(c.merit):
            # the merit rejects; GuSTO's own test, that the linearisation still holds there, rejects too
            # and decides the region's growth (the merit's ratio stays below 1 near a solution, where
            # the new residual of a step weighs nu, which the model does not see)
            rho = np.inf if c.merit < merit.ACCEPT else c.rho
        # with the step held back by the trust region, omega is not what keeps the rows violated
        accepted, note = state.decide(
            g, rho, c.tr_violated, c.linear_rows_violated and not c.tr_binding, c.cycling, c.step_sq
        )
        if not np.isnan(c.merit):
            note = f"merit ratio {c.merit:.3g}: " + note.replace(f"rho {rho:.3g} > rho1: ", "")
        return accepted, note

    def _record(self, ws: Workspace, it: int, solved: _Solved, c: Candidate, accepted: bool, note: str):
        """The iteration's :class:`IterationRecord`, in the history, printed and handed to the callback."""
        sol = solved.sol
        rec = IterationRecord(
            iteration=it,
            accepted=accepted,
            cost=self.discrete.cost(sol.X, sol.U),
            penalty=self.discrete.linearized_penalty_total(c.lin) if c.finite else np.inf,
            leocp_cost=sol.cost,
            delta=solved.delta,
            omega=solved.omega,
            rho=c.rho,
            step=c.step,
            dynamics_error=c.dynamics_error,
            manifold_error=self.problem.system.manifold_error(sol.X),
            time_linearize=c.time_linearize,
            time_constraints=c.time_constraints,
            time_update=solved.time_update,
            time_solve=solved.time_solve,
            note=note + c.note + (f"; elastic, slack {sol.slack:.1e}" if self.builder.elastic else ""),
            slack=sol.slack,
            hessian_rho=np.nan if ws.curvature is None else ws.curvature.rho,
            hessian_shift=np.nan if ws.curvature is None else ws.curvature.delta,
            time_curvature=ws.time_curvature,
        )
        ws.history.append(rec)
        if self.params.verbose:
            print(
                f"[escp] it {it:3d} {'acc' if accepted else 'rej'} cost {rec.cost:.6g} pen {rec.penalty:.2e} "
                f"Delta {rec.delta:.2e} omega {rec.omega:.1e} rho {rec.rho:.2e} step {rec.step:.2e} "
                f"dyn {rec.dynamics_error:.1e} man {rec.manifold_error:.1e} "
                f"solve {rec.time_solve * 1e3:.0f} ms"
                + (f" H rho {rec.hessian_rho:.1e} shift {rec.hessian_shift:.1e}" if ws.curvature is not None else "")
                + f"  {note}",
                flush=True,
            )
        if ws.callback is not None:
            ws.callback(rec)
        return rec

    def _advance(self, ws: Workspace, it: int, solved: _Solved, c: Candidate, accepted: bool, note: str) -> bool:
        """The iteration's record; on acceptance the new iterate, shown to the finishes. True when
        the run ends here (omega past its bound, convergence, or a finish's success)."""
        g, builder, sol, state = self.params.gusto, self.builder, solved.sol, ws.state
        slack_left = sol.slack > g.slack_tolerance
        rec = self._record(ws, it, solved, c, accepted, note)
        if not accepted and c.tr_violated and g.virtual_control and not builder.elastic:
            # the hard rows force a step out of the trust region (a guess far from the dynamics):
            # twice in a row, and the rows go elastic, so that a step may stay inside it
            ws.forced += 1
            if ws.forced >= 2:
                builder.set_elastic(True, g.virtual_weight * state.omega)
                rec.note += "; rows made elastic (the hard rows left the trust region)"
        elif accepted:
            ws.forced = 0
        if accepted and builder.elastic and not slack_left:
            builder.set_elastic(False)  # the dynamics hard again from the next LEOCP on
        if accepted:
            self._accept(ws, it, solved, c)
        if state.omega > g.omega_max:
            ws.status, ws.message = (
                Status.OMEGA_MAX_EXCEEDED,
                f"omega {state.omega:.3g} > omega_max {g.omega_max:.3g}: only soft state constraints hold",
            )
            if slack_left:
                ws.message = (
                    f"omega {state.omega:.3g} > omega_max {g.omega_max:.3g} with the virtual controls at "
                    f"{sol.slack:.1e}: the linearised dynamics and goal rows could not be met"
                )
            return True
        # converged only on a hard LEOCP: no virtual control in the rows at all
        if c.stationary and not c.rows_violated and sol.dynamics_slack is None:
            ws.status, ws.message = Status.CONVERGED, f"relative step {c.step:.2e} <= {g.step_tolerance:.1e}"
            return True
        return accepted and self._finish(ws, it)

    def _accept(self, ws: Workspace, it: int, solved: _Solved, c: Candidate) -> None:
        """The candidate becomes the iterate, and every finish observes it."""
        builder, sol = self.builder, solved.sol
        ws.last_accepted, ws.last_step = it, c.step
        ws.X_prev = ws.X
        ws.X, ws.U, ws.lin = sol.X, sol.U, c.lin
        ws.duals.pending(solved.duals)
        knots_and_intervals = builder.penalty_multipliers
        ws.iterate = Iterate(
            problem=self.problem,
            iteration=it,
            states=ws.X,
            controls=ws.U,
            step=c.step,
            omega=ws.state.omega,
            rows_violated=c.rows_violated,
            hard_dynamics=not builder.elastic,
            near_start=ws.near,
            cost=self.discrete.cost(ws.X, ws.U),
            duals=ws.duals.get,
            penalty_multipliers=lambda result=sol.result, weight=solved.omega: HingeMultipliers(
                *knots_and_intervals(result), weight
            ),
        )
        for finish in ws.finishes:
            finish.observe(ws.iterate)

    def _finish(self, ws: Workspace, it: int) -> bool:
        """Each ready finish attempts from the accepted iterate in turn; the first whose report has
        ``success`` ends the run with its trajectory (True). Every attempt goes to ``ws.attempts``."""
        iterate = ws.iterate
        for finish in ws.finishes:
            if not finish.ready(iterate):
                continue
            report = finish.attempt(iterate)
            ws.attempts.append(FinishAttempt(finish.name, iterate.iteration, report))
            if self.params.verbose:
                print(
                    f"[escp] {finish.name} after iteration {iterate.iteration}: {report.message} "
                    f"({report.wall_time * 1e3:.0f} ms)",
                    flush=True,
                )
            if not report.success:
                continue
            ws.X, ws.U = report.states, report.controls
            if getattr(report, "duals", None) is not None:
                ws.duals.set(report.duals)
            # for the figures: every row above its kink
            ws.lin = self.linearize(ws.X, ws.U, np.zeros(self.problem.num_knots))[0]
            ws.finished_by = finish.name
            ws.status, ws.message = Status.CONVERGED, f"{finish.name} finish after SCP iteration {it}: {report.message}"
            return True
        return False

    def _check_between_knots(self, ws: Workspace) -> None:
        """A stationary X checked on a grid finer than its rows between the knots (CHECK_SAMPLES
        per interval): a row above its penalty's ``violation_slack`` (the margin, for signed
        distances) there makes the answer UNSAFE, never CONVERGED."""
        pens = self.problem.penalties
        slack = [float(as_penalty(pen).violation_slack) for pen in pens]
        # always finer than the rows themselves, whose samples it would otherwise only repeat
        rows = max(declared_samples(pen) for pen in pens)
        worst, k, s = self.discrete.intervals.max_violation(ws.X, max(CHECK_SAMPLES, 2 * rows + 1), slack)
        if worst > self.params.gusto.constraint_tolerance:
            t = self.problem.times
            ws.status, ws.message = (
                Status.UNSAFE,
                (
                    f"{ws.message}, but a penalised row is violated by {worst:.3g} between knots {k} and "
                    f"{k + 1} (t = {t[k] + s * (t[k + 1] - t[k]):.3f} s) on the finer check"
                ),
            )

    def _result(self, ws: Workspace) -> ScpResult:
        """The run's end state, with the reason in its message, and its :class:`ScpResult`."""
        p, X, U, lin = self.problem, ws.X, ws.U, ws.lin
        dyn_err = float(np.max(np.abs(lin.dynamics.residual), initial=0.0))
        if ws.status is Status.CONVERGED and self.discrete.num_interval_rows and self.check_between_knots:
            self._check_between_knots(ws)
        elif ws.status is not Status.CONVERGED:
            if ws.last_accepted == 0 and ws.status is Status.ITERATION_LIMIT:
                ws.status = Status.STALLED
                ws.message = (
                    f"no step accepted in {len(ws.history)} iterations: the returned trajectory is the initial guess"
                )
            elif ws.last_accepted == 0 and ws.history:
                ws.message += "; no step was accepted: the returned trajectory is the initial guess"
            elif ws.status is Status.ITERATION_LIMIT:
                ws.message += f" (the last step accepted at iteration {ws.last_accepted})"
            ws.message += f"; the returned iterate's dynamics residual is {dyn_err:.1e}"
        return ScpResult(
            status=ws.status,
            message=ws.message,
            times=p.times,
            states=X,
            controls=U,
            iterations=len(ws.history),
            cost=self.discrete.cost(X, U),
            penalty=self.discrete.linearized_penalty_total(lin),
            dynamics_error=dyn_err,
            manifold_error=p.system.manifold_error(X),
            constraint_errors=[float(np.max(np.abs(g))) for g in lin.constraint_values],
            history=ws.history,
            duals=ws.duals.get(),
            wall_time=time.perf_counter() - ws.start,
            omega=ws.state.omega,
            delta=ws.state.delta,
            finished_by=ws.finished_by,
            finishes=ws.attempts,
            coarse=ws.coarse,
        )

    def out_of_time(self, X: np.ndarray, U: np.ndarray, coarse: Optional[ScpResult], start: float) -> ScpResult:
        """The TIME_LIMIT result at the first iterate, when the coarse start used the whole budget: its
        figures from the residual and the rows alone, without the dynamics' Jacobians."""
        p, g, d = self.problem, self.params.gusto, self.discrete
        dyn_err = d.dynamics_error(X, U)
        return ScpResult(
            status=Status.TIME_LIMIT,
            message=(
                f"wall-time budget of {self.params.time_limit} s used by the coarse start; the returned iterate "
                f"({'its answer' if coarse is not None and coarse.converged else 'the guess'}) has a dynamics "
                f"residual of {dyn_err:.1e}"
            ),
            times=p.times,
            states=X,
            controls=U,
            iterations=0,
            cost=d.cost(X, U),
            penalty=d.penalty_integral(X),
            dynamics_error=dyn_err,
            manifold_error=p.system.manifold_error(X),
            constraint_errors=[float(np.max(np.abs(v))) for v in d.constraint_values(X)],
            history=[],
            duals=None,
            wall_time=time.perf_counter() - start,
            omega=g.omega0,
            delta=g.delta0,
            coarse=coarse,
        )
