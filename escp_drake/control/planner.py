"""E-SCP in a Drake diagram: a LeafSystem that replans from the measured state at a fixed rate.

Ports:
- input ``state``: the plant's state as the plant outputs it; ``state_map`` turns it into the
  embedded state x (for a MultibodyPlant: its positions embedded, robots/plant_embedding.py, and
  the velocities in the planner's convention), which is projected onto the manifold;
- output ``control``: the current plan's control, held over each of its intervals (u_k on
  [t_k, t_{k+1})), and after the plan's end the fallback's;
- output ``plan``: the current plan's knot states, flattened (K N), for Meshcat and logging;
- optional input ``obstacles`` (``obstacle_size`` > 0): what the sensors say of moving obstacles,
  handed with the replan's time and horizon to ``on_replan`` before each replan, which updates the
  problem's penalties (e.g. control/moving_discs.py: discs predicted at constant velocity).

A periodic unrestricted update every ``period`` seconds (the first at t = 0) replans:
- the problem's horizon shrinks to the time left until the mission's end (``end_time``), so the
  goal keeps its time; past ``end_time - min_horizon`` the horizon stays at ``min_horizon``
  (holding at the goal);
- the warm start is the last plan from the current time on, resampled on the same knots over the
  new horizon; the program is updated in place (``EscpSolver.replan``: nothing is rebuilt); a
  replan in a context with no plan yet (its first, or after every one so far failed) is cold,
  with the coarse start;
- a replan has ``budget`` seconds (the solve's time limit). When it fails or runs out, the
  fallback is taken: ``"last_plan"`` keeps following the last valid plan (its time origin kept),
  ``"brake"`` applies ``brake(x)`` until a replan succeeds (and after a plan's end either way).

A non-finite measured state is a failed replan (the fallback), never an exception out of the
Simulator.

Everything a replan depends on (the plan, whether there is one, its time origin) and the
statistics live in the context's abstract state: a second Simulator, a reset, or two contexts
advanced in turn each behave as if alone. The solver's program is a cache that every replan
rewrites; ``last_result``, the latest solve in any context, is only for inspection.
Wall times are measured, as a real planner's would be; the simulated time does not wait for them.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from ..model.guesses import project_to_manifold
from ..model.problem import Problem
from ..scp.escp_solver import EscpSolver
from ..scp.parameters import EscpParameters

FALLBACKS = ("last_plan", "brake")


@dataclass
class ReplanRecord:
    """One replan: when, how long it took, what it gave, and whether the fallback was taken."""

    time: float
    wall_time: float
    iterations: int
    status: str
    fallback: bool
    horizon: float


@dataclass
class PlanState:
    """The planner's abstract state: the plan in use (its time origin, times, states, controls) and
    the replans so far."""

    origin: float = 0.0
    times: Optional[np.ndarray] = None
    states: Optional[np.ndarray] = None
    controls: Optional[np.ndarray] = None
    braking: bool = False
    records: list = field(default_factory=list)


class EscpPlanner(LeafSystem):
    """Receding-horizon E-SCP (the module's docstring).

    Args:
        problem: the first problem: its x0 is replaced by the measured state at each replan, its
            horizon T by the time left (its goal constraint must be at T).
        state_size: the size of the input ``state`` vector.
        state_map: plant state -> embedded x (the problem's system's state).
        period: seconds between replans.
        end_time: the mission's end (the first plan's goal time); default the problem's horizon.
        min_horizon: the shortest horizon replanned over.
        budget: seconds per replan (the first, cold one gets ``first_budget``).
        fallback: "last_plan" or "brake".
        brake: x -> u, for "brake" and after a plan's end; default zero controls.
        params: the solver's parameters.
        obstacle_size, on_replan: the ``obstacles`` input's size, and on_replan(time, horizon,
            obstacles), called before each replan.
    """

    def __init__(
        self,
        problem: Problem,
        state_size: int,
        state_map: Callable[[np.ndarray], np.ndarray],
        period: float,
        end_time: Optional[float] = None,
        min_horizon: Optional[float] = None,
        budget: float = 0.5,
        first_budget: float = 30.0,
        fallback: str = "last_plan",
        brake: Optional[Callable[[np.ndarray], np.ndarray]] = None,
        params: Optional[EscpParameters] = None,
        obstacle_size: int = 0,
        on_replan: Optional[Callable[[float, float, np.ndarray], None]] = None,
    ):
        super().__init__()
        if fallback not in FALLBACKS:
            raise ValueError(f"fallback must be one of {FALLBACKS}, got {fallback!r}")
        for name, value in (("period", period), ("budget", budget), ("first_budget", first_budget)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        for name, value in (("end_time", end_time), ("min_horizon", min_horizon)):
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0 (or None), got {value!r}")
        if isinstance(state_size, bool) or not isinstance(state_size, (int, np.integer)) or state_size < 1:
            raise ValueError(f"state_size must be a whole number >= 1, got {state_size!r}")
        try:
            mapped = np.asarray(state_map(np.zeros(int(state_size))), dtype=float)
        except Exception as exc:  # a user's map: whatever it raises on a state of this size is the same mistake
            raise ValueError(f"state_map fails on a state of state_size = {state_size}: {exc}") from None
        if mapped.shape != (problem.system.state_dim,):
            raise ValueError(
                f"state_map maps a state of state_size = {state_size} to shape {mapped.shape}, not the problem's "
                f"embedded state ({problem.system.state_dim},)"
            )
        self.problem = problem
        self.state_map = state_map
        self.period = float(period)
        self.end_time = float(end_time if end_time is not None else problem.horizon)
        self.min_horizon = float(min_horizon if min_horizon is not None else 0.25 * problem.horizon)
        self.budget, self.first_budget = float(budget), float(first_budget)
        self.fallback = fallback
        m = problem.system.control_dim
        self.brake = brake if brake is not None else (lambda x: np.zeros(m))
        # the solver's program is a cache shared by every context: each replan writes all it depends
        # on (x0, the horizon, the guess) from the context's own PlanState, and a cold replan starts
        # from a new program (what the cache's history screened in cannot change its answer)
        self._params = params
        self.solver = EscpSolver(problem, params)
        self._solver_used = False
        self.last_result = None
        self.DeclareVectorInputPort("state", BasicVector(state_size))
        if obstacle_size and on_replan is None:
            raise ValueError("obstacle_size > 0 needs on_replan, which hands the obstacles to the problem")
        self.on_replan = on_replan
        self._obstacles = (
            self.DeclareVectorInputPort("obstacles", BasicVector(obstacle_size)) if obstacle_size else None
        )
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(PlanState()))
        self.DeclareVectorOutputPort("control", BasicVector(m), self._control)
        self.DeclareVectorOutputPort(
            "plan", BasicVector(problem.num_knots * problem.system.state_dim), self._plan_output
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, 0.0, self._replan)

    # -- outputs ------------------------------------------------------------------------------
    def _plan_state(self, context) -> PlanState:
        return context.get_abstract_state(self._state_index).get_value()

    def _control(self, context, output) -> None:
        s = self._plan_state(context)
        t = context.get_time()
        if s.times is None or s.braking or t - s.origin >= s.times[-1]:
            x = self.state_map(self.get_input_port(0).Eval(context))
            output.SetFromVector(self.brake(x))
            return
        k = int(np.clip(np.searchsorted(s.times, t - s.origin, side="right") - 1, 0, len(s.controls) - 1))
        output.SetFromVector(s.controls[k])

    def _plan_output(self, context, output) -> None:
        s = self._plan_state(context)
        N = self.problem.system.state_dim
        X = s.states if s.states is not None else np.zeros((self.problem.num_knots, N))
        output.SetFromVector(X.reshape(-1))

    # -- the replan ---------------------------------------------------------------------------
    def _guess(self, s: PlanState, now: float, horizon: float, x0: np.ndarray):
        """The last plan from ``now`` on, resampled over ``horizon`` on the problem's knots, held at its
        end where it ends sooner, projected onto the manifold, starting at the measured x0."""
        K = self.problem.num_knots
        tn = (now - s.origin) + np.linspace(0.0, horizon, K)
        tn = np.minimum(tn, s.times[-1])
        X = np.array([np.interp(tn, s.times, s.states[:, j]) for j in range(s.states.shape[1])]).T
        X = project_to_manifold(self.problem.system, X)
        X[0] = x0
        idx = np.clip(np.searchsorted(s.times, tn[:-1], side="right") - 1, 0, len(s.controls) - 1)
        U = s.controls[idx].copy()
        U[tn[:-1] >= s.times[-1]] = 0.0
        return X, U

    def _replan(self, context, state) -> EventStatus:
        s: PlanState = dataclasses.replace(self._plan_state(context))
        s.records = list(s.records)
        now = context.get_time()
        measured = np.asarray(self.state_map(self.get_input_port(0).Eval(context)), dtype=float)
        horizon = max(self.end_time - now, self.min_horizon)
        start = time.perf_counter()
        if self.on_replan is not None:
            seen = self._obstacles.Eval(context) if self._obstacles is not None else np.zeros(0)
            self.on_replan(now, horizon, np.asarray(seen, dtype=float))
        try:
            if not np.all(np.isfinite(measured)):  # a sensor's NaN: a fallback step, like any failed replan
                raise ValueError(f"the measured state is not finite: {measured.tolist()}")
            # a measured state is on the manifold only to the sensor's (or the integrator's) accuracy
            x0 = project_to_manifold(self.problem.system, measured[None])[0]
            if s.times is None:
                # no plan in this context (its first replan, or every one so far failed): cold, with the
                # coarse start, from the problem's own guess
                if self._solver_used:
                    self.solver = EscpSolver(self.problem, self._params)
                self._solver_used = True
                result = self.solver.replan(
                    x0, self.problem.initial_guess, horizon=horizon, time_limit=self.first_budget, cold=True
                )
            else:
                result = self.solver.replan(
                    x0, self._guess(s, now, horizon, x0), horizon=horizon, time_limit=self.budget
                )
            ok = result.converged and time.perf_counter() - start <= (
                self.first_budget if s.times is None else self.budget
            )
            status, iterations = result.status.value, result.iterations
        except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:  # a state the problem refuses, a solver error
            ok, status, iterations, result = False, f"error: {exc}", 0, None
        wall = time.perf_counter() - start
        self.last_result = result  # the latest solve's ScpResult, for inspection (None after an error)
        if ok:
            s.origin, s.times, s.states, s.controls, s.braking = (
                now,
                result.times,
                result.states,
                result.controls,
                False,
            )
        elif self.fallback == "brake" or s.times is None:
            s.braking = True
        s.records.append(ReplanRecord(now, wall, iterations, status, not ok, horizon))
        state.get_mutable_abstract_state(self._state_index).set_value(s)
        return EventStatus.Succeeded()

    def records(self, root_context) -> list[ReplanRecord]:
        """The replans so far, from the context of the diagram holding this system."""
        return list(self._plan_state(self.GetMyContextFromRoot(root_context)).records)


def replan_parameters(step_tolerance: float = 1e-3) -> EscpParameters:
    """The solver's parameters for replanning: a replan stops at a relative step of 1e-3, where the
    dynamics residual left is of the order of its square (the closed loop corrects it at the next
    replan, and a solve to 1e-6 costs several more iterations for nothing the plant would notice)."""
    from ..scp.parameters import GustoParameters

    return EscpParameters(gusto=GustoParameters(step_tolerance=step_tolerance))


def replan_statistics(records: list[ReplanRecord]) -> dict:
    """Replans, warm-replan wall time p50 / p99 (the first, cold one apart), iterations, fallbacks."""
    warm = [r.wall_time for r in records[1:]]
    return {
        "replans": len(records),
        "cold_time": records[0].wall_time if records else None,
        "p50": float(np.percentile(warm, 50)) if warm else None,
        "p99": float(np.percentile(warm, 99)) if warm else None,
        "iterations_mean": float(np.mean([r.iterations for r in records[1:]])) if warm else None,
        "fallbacks": sum(r.fallback for r in records),
    }
