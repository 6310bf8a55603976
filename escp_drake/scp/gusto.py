"""The SCP engine: GuSTO iterating (LEOCP)_k until one of the outcomes of Corollary 1.

Usage, in the manner of Drake's ``Solve(prog)``::

    solver = GustoSolver(problem, GustoParameters())
    solver.prog.AddLinearCost(...)        # optional: the program is yours to extend
    result = solver.solve()

or simply ``result = solve(problem)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
import time
from typing import Callable, Optional

import numpy as np

from ..transcription import discretization
from ..transcription.between_knots import declared_samples
from .coarse_start import coarse_grid, coarse_problem, refine
from ..finish.base import Iterate
from ..transcription.leocp import LeocpBuilder, Linearized
from .parameters import GustoParameters
from ..model.cost import control_energy
from ..model.drake_lock import DRAKE_LOCK
from ..model.penalty import as_penalty, hinge_total
from ..transcription.penalty_rows import row_states
from ..model.problem import Problem
from .stationarity import FEASIBILITY, guess_is_stationary
from .result import Duals, FinishAttempt, IterationRecord, ScpResult, Status
from ..transcription.solvers import make_solver
from .trust_region import TrustRegionState, acceptance_ratio


def _with_intervals(knots: np.ndarray, intervals: Optional[np.ndarray]) -> np.ndarray:
    """The knots' rows (K, P) with the rows of interval k (K-1, Q) beside those of knot k, for the
    acceptance ratio and the violation tests, which compare and test rows knot by knot."""
    if intervals is None or not intervals.size:
        return knots
    pad = np.full((1,) + intervals.shape[1:], -1.0)
    return np.concatenate([knots, np.concatenate([intervals, pad], axis=0)], axis=1)


def _checked_rows(j: int, pen, rows, X: np.ndarray):
    """A penalty's (values (K, P), Jacobians (K, P, N)) at the K knots X, or a ValueError naming the
    penalty (``pen``, as the problem has it) and what it returned: a wrong shape fails here, not in
    an einsum deep in the LEOCP."""
    K, N = X.shape
    P = int(pen.num_rows)
    try:
        g, J = rows
        g, J = np.asarray(g, dtype=float), np.asarray(J, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"problem.penalties[{j}] ({type(pen).__name__}).evaluate must return (values, jacobians), got {rows!r:.80}"
        ) from None
    if g.shape != (K, P) or J.shape != (K, P, N):
        raise ValueError(
            f"problem.penalties[{j}] ({type(pen).__name__}, num_rows = {P}) returned values of shape {g.shape} and "
            f"Jacobians of shape {J.shape} at {K} knots; expected ({K}, {P}) and ({K}, {P}, {N})"
        )
    return g, J


def _relative_change(new: np.ndarray, ref: np.ndarray) -> float:
    if new.size == 0:
        return 0.0
    return float(np.max(np.abs(new - ref)) / max(1.0, float(np.max(np.abs(ref)))))


# interior points per interval at which a stationary answer's rows between the knots are checked:
# finer than the rows of SignedDistancePenalty (1) and twice as fine as the Simulator's validation (4 per interval)
CHECK_SAMPLES = 7
REFINEMENTS = 2  # times an UNSAFE answer is taken up again with more rows between the knots (GustoSolver.solve)


class GustoSolver:
    """E-SCP with GuSTO as the inner SCP procedure (Algorithm 1 of the paper).

    The program is built in the constructor, so bad input (problem, parameters, solver
    name or availability) raises ``ValueError`` before any iteration.
    """

    def __init__(self, problem: Problem, parameters: Optional[GustoParameters] = None):
        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be a Problem, got {type(problem).__name__}")
        self.problem = problem
        self.params = parameters if parameters is not None else GustoParameters()
        if not isinstance(self.params, GustoParameters):
            raise ValueError(f"parameters must be GustoParameters, got {type(self.params).__name__}")
        self.convex_solver = make_solver(self.params.convex.name, self.params.convex.options)
        self.builder = LeocpBuilder(problem, self.params.scp.trust_region, self.convex_solver)
        # the program's own terms: any a user adds to ``prog`` before solve() shows as more than these
        self._own_terms = self._term_count()
        self._gradient_bound = 0.0  # the largest penalty-row gradient norm seen in this solve (reset by solve)
        self.check_between_knots = True  # the finer check of a stationary answer (off for a coarse start's solve)
        self._warm_start = False  # replan(): the guess is the last plan, shifted

    @property
    def prog(self):
        """The Drake MathematicalProgram of the LEOCP, to add costs and constraints to.

        Terms added here are in every LEOCP of the solve. The coarse start and the KKT Newton and
        shooting finishes are built from the ``Problem`` alone and cannot see them: a solve whose
        program has such terms runs without them, and its message says so."""
        return self.builder.prog

    def _term_count(self) -> int:
        p = self.builder.prog
        return len(p.GetAllCosts()) + len(p.GetAllConstraints()) + p.num_vars()

    def user_terms(self) -> int:
        """How many costs, constraints and variables a user has added to ``prog`` (0 if none)."""
        return max(self._term_count() - self._own_terms, 0)

    # -- nonlinear evaluations --------------------------------------------------------------
    def _penalty_within(self, X_new: np.ndarray, X_ref: np.ndarray) -> Optional[np.ndarray]:
        """How far below its kink a penalty row at each knot of the candidate X_new can matter to
        the next LEOCP, linearised there: the row pool's screen, plus the reach it gives its
        optional rows (twice this step, PenaltyRowPool.select) times 1.5 x the largest row
        gradient seen (for the gradients' change along the step). Rows deeper than that are left
        out of the LEOCP either way; their hinge is zero. None (every row) before any gradient."""
        pool = self.builder.penalty_rows
        if pool is None or self._gradient_bound <= 0.0:
            return None
        step = np.linalg.norm(X_new - X_ref, axis=1)
        return pool.screen + 2.0 * step * 1.5 * self._gradient_bound

    def _evaluate(
        self, X: np.ndarray, U: np.ndarray, within: Optional[np.ndarray] = None
    ) -> tuple[Linearized, float, float]:
        """The linearisation at (X, U); ``within`` (per knot) lets penalties leave out the rows
        deeper than that below their kink (see _penalty_within and StateConstraintPenalty)."""
        p = self.problem
        t0 = time.perf_counter()
        dyn = discretization.linearize(p.system, p.discretization, X, U, p.steps, p.substeps)
        t1 = time.perf_counter()
        gvals, gjacs = [], []
        for c, k in zip(p.constraints, p.constraint_knots):
            g, J = c.evaluate(X[k])
            gvals.append(g)
            gjacs.append(J)
        if p.penalties:
            parts = [
                _checked_rows(j, given, pen.evaluate_within(X, within) if within is not None else pen.evaluate(X), X)
                for j, (given, pen) in enumerate(zip(p.penalties, map(as_penalty, p.penalties)))
            ]
            pv = np.concatenate([q[0] for q in parts], axis=1)
            pj = np.concatenate([q[1] for q in parts], axis=1)
            if pj.size:
                self._gradient_bound = max(self._gradient_bound, float(np.max(np.linalg.norm(pj, axis=2))))
        else:
            pv, pj = np.zeros((p.num_knots, 0)), np.zeros((p.num_knots, 0, p.system.state_dim))
        iv = ij = None
        if self.builder.Q:
            iv, ij = self.builder.intervals.evaluate(X, within)
            if ij.size:
                self._gradient_bound = max(self._gradient_bound, float(np.max(np.linalg.norm(ij, axis=2))))
        _, ga_grad = p.cost.state_terms(X)
        f0u, f0u_jac = p.cost.control_linear_terms(X, p.system.control_dim)
        t2 = time.perf_counter()
        lin = Linearized(X, U, dyn, gvals, gjacs, pv, pj, ga_grad, f0u, f0u_jac, iv, ij)
        return lin, t1 - t0, t2 - t1

    def _penalty_total(self, lin: Linearized) -> float:
        """The integral of G_b at lin: the knots' rows weighted w_k, the rows between them h_k."""
        total = hinge_total(lin.penalty_values, self.problem.knot_weights)
        if lin.interval_values is not None:
            total += hinge_total(lin.interval_values, self.problem.steps)
        return total

    def _check_between_knots(self, X: np.ndarray, status: Status, message: str) -> tuple[Status, str]:
        """A stationary X checked on a grid finer than its rows between the knots (CHECK_SAMPLES
        per interval): a row above its penalty's ``violation_slack`` (the margin, for signed
        distances) there makes the answer UNSAFE, never CONVERGED."""
        pens = self.problem.penalties
        slack = [float(as_penalty(pen).violation_slack) for pen in pens]
        # always finer than the rows themselves, whose samples it would otherwise only repeat
        rows = max(declared_samples(pen) for pen in pens)
        worst, k, s = self.builder.intervals.max_violation(X, max(CHECK_SAMPLES, 2 * rows + 1), slack)
        if worst > self.params.scp.constraint_tolerance:
            t = self.problem.times
            return Status.UNSAFE, (
                f"{message}, but a penalised row is violated by {worst:.3g} between knots {k} and "
                f"{k + 1} (t = {t[k] + s * (t[k + 1] - t[k]):.3f} s) on the finer check"
            )
        return status, message

    def true_cost(self, X: np.ndarray, U: np.ndarray) -> float:
        """sum_k h_k (u_k' R u_k + u_k . F0u(x_k)) + sum_k w_k G_a(x_k): the cost without G_b."""
        p = self.problem
        h = p.steps
        cost = control_energy(h, U, p.cost_R)
        if p.cost.control_linear is not None:
            f0u, _ = p.cost.control_linear_terms(X[:-1], p.system.control_dim)
            cost += float(np.einsum("k,km,km->", h, U, f0u))
        if p.cost.state_cost is not None:
            ga, _ = p.cost.state_terms(X)
            cost += float(p.knot_weights @ ga)
        return cost

    @staticmethod
    def _finite(lin: Linearized) -> bool:
        d = lin.dynamics
        arrays = [
            d.residual,
            d.jac_x0,
            d.jac_x1,
            d.jac_u,
            lin.penalty_values,
            lin.penalty_jacobians,
            lin.state_cost_grad,
            lin.f0u,
            lin.f0u_jac,
            *lin.constraint_values,
            *lin.constraint_jacobians,
        ]
        if lin.interval_values is not None:
            arrays += [lin.interval_values, lin.interval_jacobians]
        return all(np.isfinite(a).all() for a in arrays)

    def _first_iterate(self, start: float) -> tuple[np.ndarray, np.ndarray, Optional[ScpResult]]:
        """The problem's guess, or the coarse start's trajectory (escp_drake/scp/coarse_start.py) with
        its result; the coarse solve shares the time limit."""
        p, params = self.problem, self.params
        cs = params.coarse_start
        knots = coarse_grid(p, cs) if cs is not None else None
        if knots is None:
            return (*p.default_guess(), None)
        limit = None if params.time_limit is None else max(params.time_limit - (time.perf_counter() - start), 1e-3)
        coarse_params = replace(
            params,
            scp=replace(params.scp, step_tolerance=cs.step_tolerance, max_iterations=cs.max_iterations),
            finishes=(),
            coarse_start=None,
            time_limit=limit,
            verbose=False,
        )
        coarse_solver = GustoSolver(coarse_problem(p, knots, cs), coarse_params)
        coarse_solver.check_between_knots = False  # its answer only starts the fine solve, which is checked
        coarse = coarse_solver._solve_once()
        if params.verbose:
            print(
                f"[escp] coarse start on {knots} knots: {coarse.status.value} after {coarse.iterations} iterations "
                f"({coarse.wall_time * 1e3:.0f} ms)",
                flush=True,
            )
        if not coarse.converged:
            return (*p.default_guess(), coarse)
        X, U = refine(coarse.times, coarse.states, coarse.controls, p.times)
        return X, U, coarse

    def _stationary_guess(self) -> Optional[tuple[np.ndarray, np.ndarray, Linearized, str]]:
        """The problem's guess, its linearisation and a message, when it is already a KKT point
        (scp/stationarity.py): the solve then takes no iteration. None otherwise, or for a replan's
        warm start."""
        p = self.problem
        if self._warm_start:
            return None
        X, U = p.default_guess()
        try:
            r = discretization.residual(p.system, p.discretization, X, U, p.steps, p.substeps)
        except discretization.StageEquationsDiverged:
            return None
        if not np.all(np.isfinite(r)) or float(np.max(np.abs(r), initial=0.0)) > FEASIBILITY:
            return None
        lin, _, _ = self._evaluate(X, U)
        if not self._finite(lin):
            return None
        stationary, message = guess_is_stationary(p, lin)
        return (X, U, lin, message) if stationary else None

    # -- the loop ---------------------------------------------------------------------------
    def solve(self, callback: Optional[Callable[[IterationRecord], None]] = None) -> ScpResult:
        """Iterate to one of the outcomes of Corollary 1. An answer that fails the finer check
        between the knots (UNSAFE) is taken up again with more rows between the knots (each such
        penalty's n to 2n + 1, at most REFINEMENTS times), from itself; the history runs on."""
        with DRAKE_LOCK:  # model/drake_lock.py: one solve at a time per process
            return self._locked_solve(callback)

    def _locked_solve(self, callback: Optional[Callable[[IterationRecord], None]] = None) -> ScpResult:
        before = self._term_count()
        try:
            return self._solve(callback)
        finally:
            # what the solve itself added (trust-region cones, control balls as they bind) is the
            # program's own: a later solve or replan must not take it for a user's terms
            self._own_terms += self._term_count() - before

    def _solve(self, callback: Optional[Callable[[IterationRecord], None]] = None) -> ScpResult:
        added = self.user_terms()
        if added and (self.params.coarse_start is not None or self.params.finishes):
            # the phases built from the Problem alone would drop the user's terms: off for this solve
            self.params = replace(self.params, coarse_start=None, finishes=())
            result = self._solve_once(callback)
            result.message += (
                f"; the program has {added} terms added by the user, which the coarse start and the "
                f"finishes cannot see: they were off"
            )
            return result
        result = self._solve_once(callback)
        start, problem = time.perf_counter() - result.wall_time, self.problem
        for _ in range(REFINEMENTS):
            if result.status is not Status.UNSAFE:
                break
            finer = []
            for pen in problem.penalties:
                n = declared_samples(pen)
                finer.append(
                    dataclasses.replace(pen, between_knots=2 * n + 1) if n and dataclasses.is_dataclass(pen) else pen
                )
            problem = dataclasses.replace(problem, penalties=finer, initial_guess=(result.states, result.controls))
            left = (
                None
                if self.params.time_limit is None
                else max(self.params.time_limit - (time.perf_counter() - start), 1e-3)
            )
            again = GustoSolver(problem, replace(self.params, coarse_start=None, time_limit=left))._solve_once(callback)
            again.history = result.history + again.history
            again.iterations = len(again.history)
            again.finishes, again.coarse = result.finishes + again.finishes, result.coarse
            again.message += (
                f" (rows between the knots refined to {max(declared_samples(q) for q in finer)} per interval)"
            )
            again.wall_time = time.perf_counter() - start
            result = again
        return result

    def replan(
        self,
        x0: np.ndarray,
        initial_guess: Optional[tuple[np.ndarray, np.ndarray]],
        horizon: Optional[float] = None,
        time_limit: Optional[float] = None,
        callback: Optional[Callable[[IterationRecord], None]] = None,
        cold: bool = False,
    ) -> ScpResult:
        """Solve the same problem again from the initial state ``x0`` and the guess ``initial_guess``
        (a warm start: the last plan shifted in time), on the same program: its x_0 = x0 row, and with
        ``horizon`` (a shrinking horizon: the same knots over a shorter time, the goal still at the
        end: ``Problem.retimed``) the coefficients that hold the steps, are updated in place; nothing
        is rebuilt. A warm replan has no coarse start; ``cold`` solves as ``solve`` does (the coarse
        start as the parameters have it; ``initial_guess`` None: the problem's default).
        ``time_limit``: this solve's budget (None: the parameters'). Bad input raises ValueError (the
        Problem's checks)."""
        saved = self.params
        limit = time_limit if time_limit is not None else saved.time_limit
        # GustoParameters checks the limit, before the problem or the program is touched
        params = replace(saved, time_limit=limit) if cold else replace(saved, coarse_start=None, time_limit=limit)
        problem = self.problem.retimed(
            self.problem.horizon if horizon is None else horizon,
            x0=np.asarray(x0, dtype=float),
            initial_guess=initial_guess,
        )
        self.problem = problem
        self.builder.retime(problem)
        if self.builder.elastic:
            self.builder.set_elastic(False)
        self.params = params
        self._warm_start = not cold
        try:
            return self.solve(callback)
        finally:
            self.params, self._warm_start = saved, False

    def _first_linearization(self, X: np.ndarray, U: np.ndarray, coarse_started: bool) -> Linearized:
        """The linearisation at the first iterate; ValueError where the guess cannot be linearised."""
        p, builder = self.problem, self.builder
        if coarse_started:
            # the first fine step is small: screened as a late iteration's, the first LEOCP has no
            # trust-region cones and only the rows within the pool's screen
            builder.assume_steps(np.zeros(p.num_knots))
        lin_within: Optional[np.ndarray] = None  # the depth the penalties are evaluated to (None: every row)
        if coarse_started and builder.penalty_rows is not None:
            # that first LEOCP reads only the rows within the pool's screen: the signed distances are
            # queried only that deep. A row deeper that
            # the first step reaches shows at the candidate, which is evaluated to the step's reach.
            lin_within = np.full(p.num_knots, builder.penalty_rows.screen)
        try:
            lin, _, _ = self._evaluate(X, U, lin_within)
        except discretization.StageEquationsDiverged as exc:
            raise ValueError(
                f"problem.initial_guess: {exc} at the initial guess (h = {float(np.max(p.steps)):.3g} s is too long a "
                f"step for these dynamics there: more knots, or problem.discretization = 'midpoint')"
            ) from None
        if not self._finite(lin):
            raise ValueError(
                "problem.initial_guess: the dynamics, constraints or cost are not finite at the initial guess"
            )
        return lin

    def _solve_once(self, callback: Optional[Callable[[IterationRecord], None]] = None) -> ScpResult:
        p, params, builder = self.problem, self.params, self.builder
        start = time.perf_counter()
        self._gradient_bound = 0.0
        early = self._stationary_guess()
        if early is not None:
            X, U, lin, _ = early
            coarse, coarse_started = None, False
        else:
            X, U, coarse = self._first_iterate(start)
            if (
                params.time_limit is not None
                and time.perf_counter() - start + self._fine_linearization_estimate(coarse) > params.time_limit
            ):
                # the coarse start spent the budget: no fine linearisation (on a swing-up it costs as
                # much as several coarse iterations) to run past it
                return self._out_of_time(X, U, coarse, start)
            # the first iterate is near the solution: the coarse start's, or a replan's warm start
            coarse_started = (coarse is not None and coarse.converged) or self._warm_start
            lin = self._first_linearization(X, U, coarse_started)
        scp = params.scp
        state = TrustRegionState(scp.delta0, scp.omega0, scp.omega0)
        history: list[IterationRecord] = []
        duals = _LazyDuals()  # the accepted iterate's LEOCP duals
        finishes = [f.create() for f in params.finishes]
        attempts: list = []  # every finish's reports, in order
        X_prev: Optional[np.ndarray] = None
        status, message = Status.ITERATION_LIMIT, f"still moving after {scp.max_iterations} iterations"
        if early is not None:
            status, message = Status.CONVERGED, early[3]
        last_accepted = 0  # the last iteration whose candidate was accepted
        forced = 0  # consecutive rejections whose step the hard rows pushed out of the trust region
        last_step = np.inf  # the last accepted iteration's relative step
        finished_by = "scp"

        iterations = 0 if early is not None else scp.max_iterations  # a stationary guess is the answer
        last_iteration = 0.0  # wall time of the last iteration, finishes included
        for it in range(1, iterations + 1):
            began = time.perf_counter()
            # an iteration that would end past the budget is not started: the limit is kept, not
            # overshot by the length of one iteration
            if params.time_limit is not None and began - start + last_iteration > params.time_limit:
                status, message = Status.TIME_LIMIT, f"wall-time budget of {params.time_limit} s used"
                break
            # far from a solution the answer only sets the next linearisation point
            convex = params.convex
            if convex.loose_tolerance is not None:
                self.convex_solver.loosen_tolerances(convex.loose_tolerance if last_step > convex.loose_step else None)
            t0 = time.perf_counter()
            builder.update(lin, state.delta, state.omega, state.tr_weight)
            t1 = time.perf_counter()
            if builder.elastic:
                builder.set_elastic(True, scp.virtual_weight * state.omega)
            sol = builder.solve()
            if not sol.success and not builder.elastic and scp.virtual_control:
                # the linearisation about this iterate is infeasible: virtual controls make it feasible
                builder.set_elastic(True, scp.virtual_weight * state.omega)
                sol = builder.solve()
            t2 = time.perf_counter()
            delta_used, omega_used = state.delta, state.omega
            if not sol.success:
                history.append(
                    IterationRecord(
                        it,
                        False,
                        np.nan,
                        np.nan,
                        np.nan,
                        delta_used,
                        omega_used,
                        np.nan,
                        np.nan,
                        np.nan,
                        np.nan,
                        0.0,
                        0.0,
                        t1 - t0,
                        t2 - t1,
                        f"solver failed: {sol.message}",
                    )
                )
                status, message = Status.SOLVER_FAILURE, f"iteration {it}: {sol.message}"
                break

            # the duals' bindings are this solve's: read before any change of mode rebinds the rows
            sol_duals = builder.deferred_duals(sol.result)
            c = self._assess(sol, X, U, X_prev, lin, state)
            cand, finite, rho, step = c.lin, c.finite, c.rho, c.step
            pen_violated = c.rows_violated
            stationary, tr_violated, slack = c.stationary, c.tr_violated, sol.slack
            slack_left = slack > scp.slack_tolerance
            if stationary:
                accepted, note = True, "stationary"
                if pen_violated:
                    state.omega *= scp.gamma_fail
                    note += ", penalised constraints violated: omega raised"
                elif slack_left:
                    state.omega *= scp.gamma_fail
                    note += ", virtual controls non-zero: omega raised"
            else:
                # with the step held back by the trust region, omega is not what keeps the rows violated
                accepted, note = state.decide(
                    scp, rho, tr_violated, c.linear_rows_violated and not c.tr_binding, c.cycling, c.step_sq
                )

            dyn_err = c.dynamics_error
            rec = IterationRecord(
                it,
                accepted,
                self.true_cost(sol.X, sol.U),
                self._penalty_total(cand) if finite else np.inf,
                sol.cost,
                delta_used,
                omega_used,
                rho,
                step,
                dyn_err,
                p.system.manifold_error(sol.X),
                c.time_linearize,
                c.time_constraints,
                t1 - t0,
                t2 - t1,
                note + c.note + (f"; elastic, slack {slack:.1e}" if builder.elastic else ""),
                slack,
            )
            history.append(rec)
            if params.verbose:
                print(
                    f"[escp] it {it:3d} {'acc' if accepted else 'rej'} cost {rec.cost:.6g} pen {rec.penalty:.2e} "
                    f"Delta {delta_used:.2e} omega {omega_used:.1e} rho {rho:.2e} step {step:.2e} "
                    f"dyn {dyn_err:.1e} man {rec.manifold_error:.1e} solve {rec.time_solve * 1e3:.0f} ms  {note}",
                    flush=True,
                )
            if callback is not None:
                callback(rec)
            if not accepted and tr_violated and scp.virtual_control and not builder.elastic:
                # the hard rows force a step out of the trust region (a guess far from the dynamics):
                # twice in a row, and the rows go elastic, so that a step may stay inside it
                forced += 1
                if forced >= 2:
                    builder.set_elastic(True, scp.virtual_weight * state.omega)
                    rec.note += "; rows made elastic (the hard rows left the trust region)"
            elif accepted:
                forced = 0
            if accepted and builder.elastic and not slack_left:
                builder.set_elastic(False)  # the dynamics hard again from the next LEOCP on
            if accepted:
                last_accepted = it
                last_step = step
                X_prev = X
                X, U, lin = sol.X, sol.U, cand
                duals.pending(sol_duals)
                iterate = Iterate(
                    p,
                    it,
                    X,
                    U,
                    step,
                    state.omega,
                    omega_used,
                    pen_violated,
                    builder.elastic,
                    coarse_started,
                    self.true_cost(X, U),
                    duals.get,
                    lambda result=sol.result: builder.penalty_multipliers(result),
                )
                for finish in finishes:
                    finish.observe(iterate)
            if state.omega > scp.omega_max:
                status, message = (
                    Status.OMEGA_MAX_EXCEEDED,
                    f"omega {state.omega:.3g} > omega_max {scp.omega_max:.3g}: only soft state constraints hold",
                )
                if slack_left:
                    message = (
                        f"omega {state.omega:.3g} > omega_max {scp.omega_max:.3g} with the virtual controls at "
                        f"{slack:.1e}: the linearised dynamics and goal rows could not be met"
                    )
                break
            # converged only on a hard LEOCP: no virtual control in the rows at all
            if stationary and not pen_violated and sol.dynamics_slack is None:
                status, message = Status.CONVERGED, f"relative step {step:.2e} <= {scp.step_tolerance:.1e}"
                break
            done = self._try_finishes(finishes, iterate, attempts) if accepted else None
            if done is not None:
                report = done.report
                X, U = report.states, report.controls
                if getattr(report, "duals", None) is not None:
                    duals.set(report.duals)
                lin = self._evaluate(X, U, np.zeros(p.num_knots))[0]  # for the figures: every row above its kink
                finished_by = done.finish
                status, message = Status.CONVERGED, f"{done.finish} finish after SCP iteration {it}: {report.message}"
                break
            last_iteration = time.perf_counter() - began

        dyn_err = float(np.max(np.abs(lin.dynamics.residual), initial=0.0))
        if status is Status.CONVERGED and builder.Q and self.check_between_knots:
            status, message = self._check_between_knots(X, status, message)
        elif status is not Status.CONVERGED:
            if last_accepted == 0 and status is Status.ITERATION_LIMIT:
                status = Status.STALLED
                message = f"no step accepted in {len(history)} iterations: the returned trajectory is the initial guess"
            elif last_accepted == 0 and history:
                message += "; no step was accepted: the returned trajectory is the initial guess"
            elif status is Status.ITERATION_LIMIT:
                message += f" (the last step accepted at iteration {last_accepted})"
            message += f"; the returned iterate's dynamics residual is {dyn_err:.1e}"
        return ScpResult(
            status=status,
            message=message,
            times=p.times,
            states=X,
            controls=U,
            iterations=len(history),
            cost=self.true_cost(X, U),
            penalty=self._penalty_total(lin),
            dynamics_error=dyn_err,
            manifold_error=p.system.manifold_error(X),
            constraint_errors=[float(np.max(np.abs(g))) for g in lin.constraint_values],
            history=history,
            duals=duals.get(),
            wall_time=time.perf_counter() - start,
            omega=state.omega,
            delta=state.delta,
            finished_by=finished_by,
            finishes=attempts,
            coarse=coarse,
        )

    def _fine_linearization_estimate(self, coarse: Optional[ScpResult]) -> float:
        """Seconds the first linearisation on this grid will take, from the coarse solve's (each knot's
        share alike); 0 without a coarse solve."""
        if coarse is None or not coarse.history:
            return 0.0
        per_knot = max(r.time_linearize + r.time_constraints for r in coarse.history) / len(coarse.times)
        return per_knot * self.problem.num_knots

    def _out_of_time(self, X: np.ndarray, U: np.ndarray, coarse: Optional[ScpResult], start: float) -> ScpResult:
        """The TIME_LIMIT result at the first iterate, when the coarse start used the whole budget: its
        figures from the residual and the rows alone, without the dynamics' Jacobians."""
        p, params = self.problem, self.params
        try:
            r = discretization.residual(p.system, p.discretization, X, U, p.steps, p.substeps)
            dyn_err = float(np.max(np.abs(r), initial=0.0))
        except discretization.StageEquationsDiverged:
            dyn_err = np.inf
        gvals = [c.evaluate(X[k])[0] for c, k in zip(p.constraints, p.constraint_knots)]
        penalty = 0.0
        if p.penalties:
            G = np.concatenate([as_penalty(pen).evaluate(X)[0] for pen in p.penalties], axis=1)
            penalty = hinge_total(G, p.knot_weights)
        return ScpResult(
            status=Status.TIME_LIMIT,
            message=(
                f"wall-time budget of {params.time_limit} s used by the coarse start; the returned iterate "
                f"({'its answer' if coarse is not None and coarse.converged else 'the guess'}) has a dynamics "
                f"residual of {dyn_err:.1e}"
            ),
            times=p.times,
            states=X,
            controls=U,
            iterations=0,
            cost=self.true_cost(X, U),
            penalty=penalty,
            dynamics_error=dyn_err,
            manifold_error=p.system.manifold_error(X),
            constraint_errors=[float(np.max(np.abs(g))) for g in gvals],
            history=[],
            duals=None,
            wall_time=time.perf_counter() - start,
            omega=params.scp.omega0,
            delta=params.scp.delta0,
            coarse=coarse,
        )

    def _assess(self, sol, X, U, X_prev, lin: Linearized, state: TrustRegionState) -> "_Candidate":
        """The LEOCP's answer ``sol`` as a candidate against the iterate (X, U), linearised in ``lin``:
        its linearisation, acceptance ratio, step and the tests GuSTO's decision needs."""
        scp = self.params.scp
        within = self._penalty_within(sol.X, X)
        dX = sol.X - X
        step = max(_relative_change(sol.X, X), _relative_change(sol.U, U))
        step_sq = float(np.max(np.sum(dX**2, axis=1)))  # max_k ||x_k - x_k^-||^2, the trust region's measure
        tr_excess = step_sq - state.delta
        tr_violated = scp.trust_region == "penalty" and tr_excess > scp.trust_region_tolerance * max(state.delta, 1.0)
        try:
            cand, t_lin, t_con = self._evaluate(sol.X, sol.U, within)
        except discretization.StageEquationsDiverged:
            # the discrete dynamics cannot be evaluated there: a candidate as bad as a non-finite one
            return _Candidate(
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
        finite = self._finite(cand)
        pen_lin = lin.penalty_values + np.einsum("kpn,kn->kp", lin.penalty_jacobians, dX)
        if lin.interval_values is not None:
            int_lin = lin.interval_values + np.einsum("kqn,kn->kq", lin.interval_jacobians, row_states(dX, True))
            pen_lin = _with_intervals(pen_lin, int_lin)
        pen_new = _with_intervals(cand.penalty_values, cand.interval_values)
        # the linearised residual is -v in elastic mode: the model's error is r + v
        dyn_model_error = (
            cand.dynamics.residual if sol.dynamics_slack is None else cand.dynamics.residual + sol.dynamics_slack
        )
        rho = acceptance_ratio(dyn_model_error, sol.X, pen_new, pen_lin) if finite else np.inf
        # omega rises only when the subproblem itself chose to violate the linearised rows
        # (its slacks are non-zero): omega was too weak. A violation of the nonlinear rows
        # with zero slacks is linearisation error, which the next iterations remove.
        lin_violated = bool(pen_lin.size) and float(np.max(pen_lin)) > scp.constraint_tolerance
        pen_violated = bool(pen_new.size) and float(np.max(pen_new)) > scp.constraint_tolerance
        # GuSTO's rho alone accepted steps that went back and forth between two iterates for ever:
        # a candidate that returns next to the iterate before the current one, with a step as long
        # as the last, is a cycle and is rejected; an oscillation that contracts is left alone.
        step_abs = float(np.max(np.abs(dX)))
        cycling = X_prev is not None and (
            float(np.max(np.abs(sol.X - X_prev))) < 0.1 * step_abs
            and step_abs >= 0.9 * float(np.max(np.abs(X - X_prev)))
        )
        return _Candidate(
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
            stationary=finite and step <= scp.step_tolerance and not tr_violated and self.convex_solver.loose is None,
            cycling=cycling,
            dynamics_error=float(np.max(np.abs(cand.dynamics.residual), initial=0.0)) if finite else np.inf,
            time_linearize=t_lin,
            time_constraints=t_con,
        )

    def _try_finishes(self, finishes: list, iterate: Iterate, attempts: list) -> Optional[FinishAttempt]:
        """Each ready finish attempts from the accepted ``iterate`` in turn; the first attempt whose
        report has ``success``, or None. Every attempt goes to ``attempts``."""
        for finish in finishes:
            if not finish.ready(iterate):
                continue
            report = finish.attempt(iterate)
            attempts.append(FinishAttempt(finish.name, iterate.iteration, report))
            if self.params.verbose:
                print(
                    f"[escp] {finish.name} after iteration {iterate.iteration}: {report.message} "
                    f"({report.wall_time * 1e3:.0f} ms)",
                    flush=True,
                )
            if report.success:
                return attempts[-1]
        return None


@dataclasses.dataclass
class _Candidate:
    """One LEOCP answer assessed against the iterate (GustoSolver._assess)."""

    lin: Linearized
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


class _LazyDuals:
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


def solve(problem: Problem, parameters: Optional[GustoParameters] = None, callback=None) -> ScpResult:
    """Solve ``problem`` by E-SCP; see :class:`GustoSolver`."""
    return GustoSolver(problem, parameters).solve(callback)
