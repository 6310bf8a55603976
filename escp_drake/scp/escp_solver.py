"""E-SCP, the whole solve: the phases around GuSTO's runs, in one place.

Usage, in the manner of Drake's ``Solve(prog)``::

    solver = EscpSolver(problem, EscpParameters())
    solver.AddCost(...)                   # optional: Drake costs and constraints of your own
    result = solver.solve()

or simply ``result = solve(problem)``.

One ``solve()`` is, in order:

1. the stationary guess: a guess that is already a KKT point (scp/stationarity.py) is the
   answer, with no iteration;
2. the coarse start (scp/coarse_start.py): the problem on a coarser grid, by GuSTO alone; its
   answer carried to the fine grid is the first iterate (or the guess, if it did not converge);
3. GuSTO on the problem's own program (:class:`escp_drake.scp.gusto.Gusto`), with its finishes;
4. the UNSAFE refinement: an answer that fails the finer check between the knots is taken up
   again from itself with more rows between the knots (each such penalty's n to 2n + 1), at most
   ``REFINEMENTS`` times; the history runs on.

Each phase is a run of a :class:`Gusto` loop, which the orchestrator makes; no loop makes another.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
import time
from typing import Callable, Optional

import numpy as np

from ..model.drake_lock import DRAKE_LOCK
from ..model.problem import Problem
from ..transcription import discretization
from ..transcription.between_knots import declared_samples
from ..transcription.discrete_problem import DiscreteProblem, Linearized
from .coarse_start import coarse_grid, coarse_problem, refine
from .gusto import Gusto
from .parameters import EscpParameters
from .result import IterationRecord, ScpResult, Status
from .stationarity import FEASIBILITY, guess_is_stationary

REFINEMENTS = 2  # times an UNSAFE answer is taken up again with more rows between the knots


class EscpSolver:
    """E-SCP with GuSTO as the inner SCP procedure (Algorithm 1 of the paper), and the phases
    around it (this module's docstring).

    The program is built in the constructor, so bad input (problem, parameters, solver
    name or availability) raises ``ValueError`` before any iteration.
    """

    def __init__(self, problem: Problem, parameters: Optional[EscpParameters] = None):
        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be a Problem, got {type(problem).__name__}")
        self.params = parameters if parameters is not None else EscpParameters()
        if not isinstance(self.params, EscpParameters):
            raise ValueError(f"parameters must be EscpParameters, got {type(self.params).__name__}")
        self.loop = Gusto(DiscreteProblem(problem), self.params)
        self._user_bindings: list = []  # what AddCost / AddConstraint added
        # the program's own terms: terms a user adds to ``prog`` directly show as more than these
        self._own_terms = self._term_count()
        self._warm_start = False  # replan(): the guess is the last plan, shifted

    @property
    def problem(self) -> Problem:
        return self.loop.problem

    @property
    def builder(self):
        """The LEOCP's builder (transcription/leocp.py), whose program every iteration updates."""
        return self.loop.builder

    @property
    def prog(self):
        """The Drake MathematicalProgram of the LEOCP (read it; add to it with AddCost and AddConstraint)."""
        return self.loop.builder.prog

    # -- a user's own terms ---------------------------------------------------------------------
    def AddCost(self, *args, **kwargs):
        """``prog.AddCost(...)``: a Drake cost in every LEOCP of the solve; returns its binding.

        The coarse start and the finishes are built from the ``Problem`` alone and cannot see it:
        a solve with terms of the user's runs without them, and its message says so."""
        return self._users(self.prog.AddCost, args, kwargs)

    def AddConstraint(self, *args, **kwargs):
        """``prog.AddConstraint(...)``: a Drake constraint in every LEOCP of the solve; returns its
        binding (see AddCost for what cannot see it)."""
        return self._users(self.prog.AddConstraint, args, kwargs)

    def _users(self, add: Callable, args: tuple, kwargs: dict):
        """``add(*args, **kwargs)`` on the program, its binding recorded as the user's; whatever it
        put in the program (a term, any variables Drake made for it) is not counted again as a
        direct addition to ``prog``."""
        before = self._term_count()
        try:
            binding = add(*args, **kwargs)
        except SystemExit as exc:  # pydrake's failed DRAKE_DEMAND (a mis-shaped term) is a SystemExit
            name = getattr(add, "__name__", "the term")
            raise ValueError(f"{name}: Drake refused the term: {exc}") from None
        self._own_terms += self._term_count() - before
        self._user_bindings.append(binding)
        return binding

    def _term_count(self) -> int:
        p = self.prog
        return len(p.GetAllCosts()) + len(p.GetAllConstraints()) + p.num_vars()

    def user_terms(self) -> int:
        """How many costs and constraints the user has added (AddCost, AddConstraint), and any
        terms or variables added to ``prog`` directly (0 if none)."""
        return len(self._user_bindings) + max(self._term_count() - self._own_terms, 0)

    def true_cost(self, X: np.ndarray, U: np.ndarray) -> float:
        """sum_k h_k (u_k' R u_k + u_k . F0u(x_k)) + sum_k w_k G_a(x_k): the cost without G_b."""
        return self.loop.discrete.cost(X, U)

    # -- the solve ------------------------------------------------------------------------------
    def solve(self, callback: Optional[Callable[[IterationRecord], None]] = None) -> ScpResult:
        """Solve to one of the outcomes of Corollary 1 (this module's docstring for the phases)."""
        with DRAKE_LOCK:  # model/drake_lock.py: one solve at a time per process
            before = self._term_count()
            try:
                return self._solve(callback)
            finally:
                # what the solve itself added (trust-region cones, control balls as they bind) is the
                # program's own: a later solve or replan must not take it for a user's terms
                self._own_terms += self._term_count() - before

    def _solve(self, callback) -> ScpResult:
        params, added = self.params, self.user_terms()
        if added and (params.coarse_start is not None or params.finishes):
            # the phases built from the Problem alone would drop the user's terms: off for this solve
            # (its own parameters only: self.params stays the user's)
            result = self._run(self.loop, replace(params, coarse_start=None, finishes=()), self._warm_start, callback)
            self.loop.params = params
            result.message += (
                f"; the program has {added} terms added by the user, which the coarse start, the finishes and the "
                f"refinement of an UNSAFE answer cannot see: they were off (result.cost is the problem's cost, "
                f"without the user's costs)"
            )
            return result
        result = self._run(self.loop, params, self._warm_start, callback)
        return self._refined(result, callback)

    def _run(self, loop: Gusto, params: EscpParameters, warm: bool, callback) -> ScpResult:
        """One phase: the stationary guess, the first iterate (the coarse start's, as ``params``
        have it), and GuSTO's run on ``loop``."""
        start = time.perf_counter()
        loop.params = params
        loop.reset()
        early = None if warm else self._stationary_guess(loop)
        if early is not None:
            X, U, lin, message = early
            return loop.run(X, U, lin, start, stationary=message, callback=callback)
        X, U, coarse = self._first_iterate(loop.problem, params, start)
        if params.time_limit is not None and (
            time.perf_counter() - start + self._fine_linearization_estimate(loop.problem, coarse) > params.time_limit
        ):
            # the coarse start spent the budget: no fine linearisation (on a swing-up it costs as
            # much as several coarse iterations) to run past it
            return loop.out_of_time(X, U, coarse, start)
        # the first iterate is near the solution: the coarse start's, or a replan's warm start
        near = (coarse is not None and coarse.converged) or warm
        lin = loop.first_linearization(X, U, near)
        return loop.run(X, U, lin, start, near=near, coarse=coarse, callback=callback)

    @staticmethod
    def _stationary_guess(loop: Gusto) -> Optional[tuple[np.ndarray, np.ndarray, Linearized, str]]:
        """The problem's guess, its linearisation and a message, when it is already a KKT point
        (scp/stationarity.py): the solve then takes no iteration. None otherwise."""
        p = loop.problem
        X, U = p.default_guess()
        try:
            r = loop.discrete.residual(X, U)
        except discretization.StageEquationsDiverged:
            return None
        if not np.all(np.isfinite(r)) or float(np.max(np.abs(r), initial=0.0)) > FEASIBILITY:
            return None
        lin, _, _ = loop.linearize(X, U)
        if not lin.finite():
            return None
        stationary, message = guess_is_stationary(p, lin)
        return (X, U, lin, message) if stationary else None

    def _first_iterate(
        self, p: Problem, params: EscpParameters, start: float
    ) -> tuple[np.ndarray, np.ndarray, Optional[ScpResult]]:
        """The problem's guess, or the coarse start's trajectory (scp/coarse_start.py) with its
        result; the coarse solve shares the time limit."""
        cs = params.coarse_start
        knots = coarse_grid(p, cs) if cs is not None else None
        if knots is None:
            return (*p.default_guess(), None)
        limit = None if params.time_limit is None else max(params.time_limit - (time.perf_counter() - start), 1e-3)
        coarse_params = replace(
            params,
            gusto=replace(params.gusto, step_tolerance=cs.step_tolerance, max_iterations=cs.max_iterations),
            finishes=(),
            coarse_start=None,
            time_limit=limit,
            verbose=False,
        )
        # its answer only starts the fine solve, which is checked between the knots
        loop = Gusto(DiscreteProblem(coarse_problem(p, knots, cs)), coarse_params, check_between_knots=False)
        coarse = self._run(loop, coarse_params, False, None)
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

    @staticmethod
    def _fine_linearization_estimate(problem: Problem, coarse: Optional[ScpResult]) -> float:
        """Seconds the first linearisation on this grid will take, from the coarse solve's (each knot's
        share alike); 0 without a coarse solve."""
        if coarse is None or not coarse.history:
            return 0.0
        per_knot = max(r.time_linearize + r.time_constraints for r in coarse.history) / len(coarse.times)
        return per_knot * problem.num_knots

    def _refined(self, result: ScpResult, callback) -> ScpResult:
        """An UNSAFE ``result`` taken up again from itself with more rows between the knots (each
        such penalty's n to 2n + 1), at most REFINEMENTS times; the history runs on."""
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
            params = replace(self.params, coarse_start=None, time_limit=left)
            again = self._run(Gusto(DiscreteProblem(problem), params), params, False, callback)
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
        # EscpParameters checks the limit, before the problem or the program is touched
        params = replace(saved, time_limit=limit) if cold else replace(saved, coarse_start=None, time_limit=limit)
        problem = self.problem.retimed(
            self.problem.horizon if horizon is None else horizon,
            x0=np.asarray(x0, dtype=float),
            initial_guess=initial_guess,
        )
        self.loop.retime(problem)
        self.params = params
        self._warm_start = not cold
        try:
            return self.solve(callback)
        finally:
            self.params, self._warm_start = saved, False
            self.loop.params = saved


def solve(problem: Problem, parameters: Optional[EscpParameters] = None, callback=None) -> ScpResult:
    """Solve ``problem`` by E-SCP; see :class:`EscpSolver`."""
    return EscpSolver(problem, parameters).solve(callback)
