"""Simulation-in-the-loop validation of a solution, with tolerances tied to the discretisation.

Figures (all from the Drake Simulator run of simulation.py, the optimised controls held):

- knot deviation: max_k |x_sim(t_k) - x_k|_inf, and at the end;
- goal error: max |G^i(x_sim(t_i))| over the pointwise constraints;
- simulated manifold error: max |E(x_sim(t))| on the fine grid;
- minimum signed distance along the fine grid (robot models only), from the diagram's SceneGraph;
- simulated cost: the cost recomputed on the simulated trajectory (G_a by the trapezoidal rule
  on the fine grid; the control terms use the same input, held as the method holds it: escp's
  zero-order hold, or a collocation method's first-order hold, model/cost.py).

Tolerances. Both schemes are second order, so the gap between the discrete solution and the
flow is O(h^2) globally: with local errors about h^3 |x_ddd| / 12 per step, it is at most
about T h^2 max|x_ddd| / 12, with the third derivative x_ddd ~ A^2 F for the held control
(A = dF/dx); the knot tolerance is ten times that bound (plus 1e-9), and at most the task's own
``problem.goal_tolerance`` where it states one: on a fast or unstable plant the bound runs to
metres or radians, and a replay that leaves its plan by more than the goal's own tolerance
anywhere is not that plan.
The goal tolerance is the knot tolerance times the rows' largest gain |dG/dx|, and at most the
task's own ``problem.goal_tolerance`` where it states one; the manifold
tolerance is 1e-8 (the integrator runs at 1e-11); the signed distance must be >= 0 (the
optimisation's margin is the safety buffer); the simulated cost must agree to 1e-3 relative.
The controls must lie in the control set U at every interval (every row of the method's controls;
for a first-order hold its knots, whose segments then stay in the convex U too), to
CONTROL_TOLERANCE relative to the set's size: a plan the actuators cannot give is no plan, however
well it replays.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Optional, Union

import numpy as np

from ..model.cost import control_energy, interval_means
from ..model.drake_lock import DRAKE_LOCK
from ..model.problem import Problem
from ..model.trajectory import Trajectory, as_trajectory
from ..scp.result import ScpResult
from ..transcription.discrete_problem import DiscreteProblem
from .simulation import SimulatedTrajectory, build_simulation_diagram, simulate


CONTROL_TOLERANCE = 1e-6  # relative to max(1, the largest finite bound or radius of U)
MANIFOLD_TOLERANCE = 1e-8  # the integrator runs at 1e-11
COST_TOLERANCE = 1e-3  # relative


def control_tolerance(problem: Problem) -> float:
    cs = problem.system.control_set
    sizes = [abs(b) for b in (*cs.lower, *cs.upper) if np.isfinite(b)] + [b.radius for b in cs.balls]
    return CONTROL_TOLERANCE * max([1.0, *sizes])


@dataclass
class ValidationReport:
    knot_deviation: float
    final_deviation: float
    goal_error: float
    sim_manifold_error: float
    min_signed_distance: Optional[float]
    cost: float
    sim_cost: float
    knot_tolerance: float
    goal_tolerance: float
    manifold_tolerance: float
    cost_tolerance: float
    wall_time: float
    trajectory: SimulatedTrajectory = field(repr=False)
    failures: list[str] = field(default_factory=list)
    control_violation: float = 0.0  # max over the controls of their distance outside U
    control_tolerance: float = CONTROL_TOLERANCE

    @property
    def passed(self) -> bool:
        return not self.failures

    def summary(self) -> str:
        sd = "n/a" if self.min_signed_distance is None else f"{self.min_signed_distance:.4f} m (>= 0)"
        lines = [
            f"validation        {'passed' if self.passed else 'FAILED: ' + '; '.join(self.failures)}",
            f"  knot deviation  {self.knot_deviation:.3e} (tolerance {self.knot_tolerance:.1e}), "
            f"at the end {self.final_deviation:.3e}",
            f"  goal error      {self.goal_error:.3e} (tolerance {self.goal_tolerance:.1e})",
            f"  controls        {self.control_violation:.3e} outside U (tolerance {self.control_tolerance:.1e})",
            f"  manifold error  {self.sim_manifold_error:.3e} (tolerance {self.manifold_tolerance:.0e}), simulated",
            f"  min signed dist {sd}, simulated, {len(self.trajectory.times)} samples",
            f"  cost            {self.sim_cost:.6g} simulated vs {self.cost:.6g} optimised",
            f"  time            {self.wall_time:.3f} s",
        ]
        return "\n".join(lines)


def knot_tolerance(problem: Problem, states: np.ndarray, controls: np.ndarray, hold: str = "zoh") -> float:
    """Ten times the estimated global error T h^2 max|x_ddd| / 12 of a second-order scheme.

    With u_k held (a first-order hold's interval means), the third derivative x_ddd = d/dt (A F)
    ~ A^2 F (A = dF/dx; exact when F is linear in x for fixed u, as on the torus), evaluated at the
    interval midpoints.
    """
    h = float(np.max(problem.steps)) / problem.substeps  # the step the transition map takes
    mid = 0.5 * (states[:-1] + states[1:])
    F, A, _ = problem.system.f_and_jacobians(mid, interval_means(controls, hold))
    third = np.einsum("kij,kjl,kl->ki", A, A, F)
    return 10.0 * problem.horizon * h**2 * float(np.max(np.abs(third))) / 12.0 + 1e-9


def simulated_cost(problem: Problem, traj: SimulatedTrajectory, controls: np.ndarray, hold: str = "zoh") -> float:
    h = problem.steps
    cost = control_energy(h, controls, problem.cost_R, hold)
    if problem.cost.control_linear is not None:
        f0u, _ = problem.cost.control_linear_terms(traj.knot_states[:-1], problem.system.control_dim)
        cost += float(np.einsum("k,km,km->", h, interval_means(controls, hold), f0u))
    if problem.cost.state_cost is not None:
        ga, _ = problem.cost.state_terms(traj.states)
        cost += float(np.trapezoid(ga, traj.times))
    return cost


def validate(
    problem: Problem,
    trajectory: Union[Trajectory, ScpResult],
    robot=None,
    substeps: int = 4,
    meshcat=None,
    record: bool = False,
) -> ValidationReport:
    """Replay the trajectory's controls from x0 in the Simulator diagram and check the figures
    above. ``trajectory``: a :class:`Trajectory`, or any answer with its fields (an ``ScpResult``)."""
    result = claimed(problem, trajectory)
    bad = non_finite_entry(result)
    if bad is not None:
        return refused(problem, result, bad)
    with DRAKE_LOCK:  # model/drake_lock.py
        return _validate(problem, result, robot, substeps, meshcat, record)


def check_shapes(problem: Problem, trajectory: Trajectory) -> None:
    """ValueError naming the field unless the trajectory has the problem's knots, state and control sizes."""
    K, N, m = problem.num_knots, problem.system.state_dim, problem.system.control_dim
    if trajectory.times.size != K:
        raise ValueError(f"trajectory.times: {trajectory.times.size} knots, the problem has {K}")
    if trajectory.states.shape[1] != N:
        raise ValueError(f"trajectory.states: {trajectory.states.shape[1]} coordinates per state, the system has {N}")
    if trajectory.controls.shape[1] != m:
        raise ValueError(f"trajectory.controls: {trajectory.controls.shape[1]} per control, the system has {m}")


def non_finite_entry(trajectory: Trajectory) -> Optional[str]:
    """The first non-finite entry of the trajectory, named ("states[10, 0] = nan"), or None."""
    for name in ("times", "states", "controls"):
        a = getattr(trajectory, name)
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            where = ", ".join(str(int(i)) for i in bad[0])
            return f"{name}[{where}] = {a[tuple(bad[0])]}"
    if trajectory.cost is not None and not np.isfinite(trajectory.cost):
        return f"cost = {trajectory.cost}"
    return None


def refused(problem: Problem, trajectory: Trajectory, entry: str) -> ValidationReport:
    """The failed report of a trajectory with a non-finite entry, which is not replayed at all (a
    non-finite control would hold the error-controlled integrator for ever)."""
    nan = float("nan")
    x0 = np.asarray(problem.x0, dtype=float)[None]
    traj = SimulatedTrajectory(trajectory.times[:1], x0, x0, None, 0.0, stopped_at=float(problem.times[0]))
    return ValidationReport(
        knot_deviation=nan,
        final_deviation=nan,
        goal_error=nan,
        sim_manifold_error=nan,
        min_signed_distance=None,
        cost=nan if trajectory.cost is None else float(trajectory.cost),
        sim_cost=nan,
        knot_tolerance=nan,
        goal_tolerance=nan,
        manifold_tolerance=MANIFOLD_TOLERANCE,
        cost_tolerance=COST_TOLERANCE,
        wall_time=0.0,
        trajectory=traj,
        failures=[f"non-finite input, not replayed: {entry}"],
        control_violation=nan,
        control_tolerance=control_tolerance(problem),
    )


def claimed(problem: Problem, trajectory) -> Trajectory:
    """``trajectory`` as a :class:`Trajectory` with its claimed cost: its own, or (none claimed)
    the problem's discrete cost at it."""
    traj = as_trajectory(trajectory)
    check_shapes(problem, traj)
    if traj.cost is None:
        if traj.controls.shape[0] == traj.times.size:
            raise ValueError(
                "trajectory.cost: a first-order hold's trajectory (a control at every knot) must claim its "
                "cost; the problem's discrete cost is of held controls"
            )
        traj = replace(traj, cost=DiscreteProblem(problem).cost(traj.states, traj.controls))
    return traj


def _validate(problem, result: Trajectory, robot, substeps, meshcat, record) -> ValidationReport:
    start = time.perf_counter()
    sim = build_simulation_diagram(problem.system, robot, meshcat)
    traj = simulate(sim, result.times, result.controls, problem.x0, substeps=substeps, record=record)
    report = check(problem, result, traj, knot_tolerance(problem, result.states, result.controls))
    report.wall_time = time.perf_counter() - start
    return report


def check(
    problem: Problem, trajectory: Union[Trajectory, ScpResult], traj: SimulatedTrajectory, tol: float, hold: str = "zoh"
) -> ValidationReport:
    """The figures of a simulated trajectory against the solution ``trajectory``, with the knot tolerance ``tol``
    (the module's docstring), and the failures among them; ``hold``: how ``result.controls`` were
    held in the replay (model/cost.py)."""
    result = claimed(problem, trajectory)
    if problem.goal_tolerance is not None:
        tol = min(tol, problem.goal_tolerance)
    reached = len(traj.knot_states)  # fewer than K when the replay was stopped
    dev = np.max(np.abs(traj.knot_states - result.states[:reached]), axis=1)
    goal_err, goal_gain = 0.0, 1.0
    for c, k in zip(problem.constraints, problem.constraint_knots):
        if k >= reached:
            goal_err = np.inf  # never reached
            continue
        g, J = c.evaluate(traj.knot_states[k])
        goal_err = max(goal_err, float(np.max(np.abs(g))))
        goal_gain = max(goal_gain, float(np.max(np.sum(np.abs(J), axis=1))))
    # a stopped replay has no cost of its own (its collision is the verdict)
    sim_cost = simulated_cost(problem, traj, result.controls, hold) if traj.stopped_at is None else float("nan")
    goal_tol = tol * goal_gain
    if problem.goal_tolerance is not None:
        goal_tol = min(goal_tol, problem.goal_tolerance)
    report = ValidationReport(
        knot_deviation=float(dev.max()),
        final_deviation=float(dev[-1]),
        goal_error=goal_err,
        sim_manifold_error=problem.system.manifold_error(traj.states),
        min_signed_distance=traj.min_signed_distance,
        cost=result.cost,
        sim_cost=sim_cost,
        knot_tolerance=tol,
        goal_tolerance=goal_tol,
        manifold_tolerance=MANIFOLD_TOLERANCE,
        cost_tolerance=COST_TOLERANCE,
        wall_time=0.0,
        trajectory=traj,
        control_violation=problem.system.control_set.violation(result.controls),
        control_tolerance=control_tolerance(problem),
    )
    if not report.control_violation <= report.control_tolerance:
        report.failures.append(
            f"controls outside the control set by {report.control_violation:.2e} > {report.control_tolerance:.1e}"
        )
    if traj.stop_reason is not None:
        report.failures.append(f"the replay diverged: {traj.stop_reason}")
    # every test is written so that a non-finite figure fails it (nan compares False)
    if not report.knot_deviation <= report.knot_tolerance:
        report.failures.append(f"knot deviation {report.knot_deviation:.2e} > {report.knot_tolerance:.1e}")
    if not report.goal_error <= report.goal_tolerance:
        report.failures.append(f"goal error {report.goal_error:.2e} > {report.goal_tolerance:.1e}")
    if not report.sim_manifold_error <= report.manifold_tolerance:
        report.failures.append(
            f"simulated manifold error {report.sim_manifold_error:.2e} > {report.manifold_tolerance:.0e}"
        )
    if report.min_signed_distance is not None and not report.min_signed_distance >= 0.0:
        where = "" if traj.stopped_at is None else f" (the replay stopped there, at t = {traj.stopped_at:.3f} s)"
        report.failures.append(f"collision: minimum signed distance {report.min_signed_distance:.4f} m < 0{where}")
    if traj.stopped_at is None and not abs(sim_cost - result.cost) <= report.cost_tolerance * max(
        1.0, abs(result.cost)
    ):
        report.failures.append(f"simulated cost {sim_cost:.6g} differs from {result.cost:.6g}")
    return report
