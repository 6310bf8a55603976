"""Crocoddyl's box-constrained FDDP on the benchmark's torque-driven plants (``crocoddyl-fddp``).

Crocoddyl (Mastalli et al. 2020) is the DDP library a legged-robotics user tries first; its
``SolverBoxFDDP`` starts from a dynamically infeasible guess and closes the gaps as it goes. It
is an optional dependency: ``pip install -e '.[crocoddyl]'`` (crocoddyl 3.2.1 with pin 4.0.0;
with the pin 4.1.0 that a plain ``pip install crocoddyl`` brings, Crocoddyl's own forward
dynamics returned accelerations of 1e-310 without an error). Both share one environment with
Drake 1.51.1.

The same instance, posed for a shooting method:
- the transition map is escp's own: the instance's Gauss step with its substeps
  (``discretization.gauss2_flow``) on the embedded state of the plant's model
  (robots/plant_system.py, Drake's mass matrix and bias), wrapped as a Crocoddyl action model per
  interval, so that the two methods solve the same discrete dynamics and their answers replay
  on the same plant alike. Its Jacobians for all intervals come in one batch per iteration
  (the solver's current trajectory, which Crocoddyl linearises about);
- the running cost h_k u' R u with escp's R, the instance's control box as Crocoddyl's control
  limits (held exactly by the box-QP of each backward pass);
- the goal: Crocoddyl has no hard terminal constraint, so the goal rows G(x_K) = 0 enter as the
  terminal cost ``TERMINAL_WEIGHT`` |G(x_K)|^2 (escp holds them hard); the replay's goal
  tolerance decides whether that was close enough;
- the zero-control guess of the instance, its states rolled out by FDDP itself (``is_feasible``
  False: the held guess states are its first, infeasible, iterate);
- the instance's penalised rows (the acrobot's lower link against its base, the arm's shelves,
  joint limits) are not in its problem: Crocoddyl's collision residuals need Pinocchio's own
  geometry model, not the instance's SceneGraph. Its message says so, and the replay on the plant
  checks the collisions as it does for every method.

Its times are those of the algorithm on escp's Python dynamics (the same code escp linearises),
not of Crocoddyl's C++ models on Pinocchio, which are much faster per iteration: the comparison is
of iterations and of what converges, and the wall times are like for like.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np

from ..transcription import discretization
from .output import MethodOutput

TERMINAL_WEIGHT = 1e5  # per unit of |G(x_K)|^2: the goal rows' cost against h u'Ru of order 1-1000
MAX_ITERATIONS = 500
DIVERGED_COST = 1e30  # an interval whose Gauss step diverges at a trial state: the line search backs off


def _crocoddyl():
    try:
        import crocoddyl
    except ImportError:
        raise ValueError(
            "crocoddyl-fddp needs Crocoddyl: pip install -e '.[crocoddyl]' (crocoddyl 3.2.1 with pin 4.0.0)"
        ) from None
    return crocoddyl


class _Linearizations:
    """The Gauss map's Jacobians on every interval of one trajectory, computed in one batch and
    handed to each interval's action model as Crocoddyl asks for them."""

    def __init__(self, problem):
        self.problem = problem
        self.key: Optional[tuple] = None
        self.Dx = self.Du = None

    def jacobians(self, k: int, x: np.ndarray, u: np.ndarray, xs, us):
        p = self.problem
        if k == 0 or self.key is None:
            X, U = np.array(xs), np.array(us)
            if X.shape == (p.num_knots, p.system.state_dim) and np.array_equal(X[0], x):
                _, self.Dx, self.Du = discretization.gauss2_flow(p.system, X[:-1], U, p.steps, p.substeps, True)
                self.key = (X, U)
        if self.key is not None and np.array_equal(self.key[0][k], x) and np.array_equal(self.key[1][k], u):
            return self.Dx[k], self.Du[k]
        _, Dx, Du = discretization.gauss2_flow(p.system, x[None], u[None], p.steps[k : k + 1], p.substeps, True)
        return Dx[0], Du[0]


def _models(crocoddyl, problem, solver_ref: list):
    """The running action models (one per interval) and the terminal one."""
    p = problem
    N, m = p.system.state_dim, p.system.control_dim
    R = p.cost_R
    lo, hi = p.system.control_set.lower, p.system.control_set.upper
    lin = _Linearizations(p)
    goal_knots = set(p.constraint_knots)

    def goal_terms(k: int, x: np.ndarray):
        g, J = [], []
        for c, ck in zip(p.constraints, p.constraint_knots):
            if ck == k:
                gi, Ji = c.evaluate(x)
                g.append(gi)
                J.append(Ji)
        return np.concatenate(g), np.concatenate(J)

    def goal_cost(g: np.ndarray) -> float:
        return TERMINAL_WEIGHT * float(g @ g)

    def goal_derivatives(data, g: np.ndarray, J: np.ndarray) -> None:
        """The Gauss-Newton derivatives of goal_cost: its gradient and J'J curvature."""
        data.Lx = 2.0 * TERMINAL_WEIGHT * (J.T @ g)
        data.Lxx = 2.0 * TERMINAL_WEIGHT * (J.T @ J)

    class Interval(crocoddyl.ActionModelAbstract):
        def __init__(self, k: int):
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(N), m, 1)
            self.k, self.h = k, float(p.steps[k])
            self.u_lb, self.u_ub = lo.copy(), hi.copy()

        def _goal(self, x):  # a waypoint at this knot (the goal is the terminal model's)
            return goal_terms(self.k, x) if self.k in goal_knots and self.k > 0 else (None, None)

        def calc(self, data, x, u=None):
            u = np.zeros(m) if u is None else np.asarray(u)
            x = np.asarray(x)
            h = p.steps[self.k : self.k + 1]
            try:
                data.xnext = discretization.gauss2_flow(p.system, x[None], u[None], h, p.substeps)[0][0]
            except discretization.StageEquationsDiverged:
                # a trial step of the line search too wild for the Gauss step: a cost no step accepts
                data.xnext, data.cost = x, DIVERGED_COST
                return
            data.cost = self.h * float(u @ R @ u)
            g, _ = self._goal(x)
            if g is not None:
                data.cost += goal_cost(g)

        def calcDiff(self, data, x, u=None):
            u = np.zeros(m) if u is None else np.asarray(u)
            x = np.asarray(x)
            solver = solver_ref[0]
            Dx, Du = lin.jacobians(self.k, x, u, solver.xs, solver.us)
            data.Fx = Dx
            data.Fu = Du
            data.Lu = 2.0 * self.h * (R @ u)
            data.Luu = 2.0 * self.h * R
            g, J = self._goal(x)
            if g is not None:
                goal_derivatives(data, g, J)

    class Terminal(crocoddyl.ActionModelAbstract):
        def __init__(self):
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(N), m, 1)

        def calc(self, data, x, u=None):
            data.cost = goal_cost(goal_terms(p.num_knots - 1, np.asarray(x))[0])

        def calcDiff(self, data, x, u=None):
            goal_derivatives(data, *goal_terms(p.num_knots - 1, np.asarray(x)))

    return [Interval(k) for k in range(p.num_knots - 1)], Terminal()


class _Deadline(Exception):
    pass


def solve_crocoddyl_fddp(instance, time_limit: float = 60.0, max_iterations: int = MAX_ITERATIONS) -> MethodOutput:
    """BoxFDDP on ``instance`` (the module's docstring); its answer in the instance's embedding,
    its controls held over each interval like escp's."""
    crocoddyl = _crocoddyl()
    p = instance.problem
    left_out = (
        f"; the penalised rows ({', '.join(q.name for q in p.penalties)}) are not modelled" if p.penalties else ""
    )
    if p.discretization != "gauss2":
        raise ValueError(f"crocoddyl-fddp runs the Gauss map; the instance's scheme is {p.discretization!r}")
    start = time.perf_counter()
    solver_ref: list = [None]
    running, terminal = _models(crocoddyl, p, solver_ref)
    shooting = crocoddyl.ShootingProblem(np.asarray(p.x0, dtype=float), running, terminal)
    solver = crocoddyl.SolverBoxFDDP(shooting)
    solver_ref[0] = solver
    solver.th_stop = 1e-9

    class Clock(crocoddyl.CallbackAbstract):
        def __call__(self, s):
            if time.perf_counter() - start > time_limit:
                raise _Deadline()

    solver.setCallbacks([Clock()])
    X0, U0 = p.default_guess()
    status = "converged"
    try:
        converged = bool(solver.solve([x for x in X0], [u for u in U0], max_iterations, False, 1e-9))
        if not converged:
            status = "iteration_limit"
    except _Deadline:
        converged, status = False, "time_limit"
    X, U = np.array(solver.xs), np.array(solver.us)
    r = discretization.residual(p.system, p.discretization, X, U, p.steps, p.substeps)
    goal = max(float(np.max(np.abs(c.evaluate(X[k])[0]))) for c, k in zip(p.constraints, p.constraint_knots))
    return MethodOutput(
        status=status,
        converged=converged,
        iterations=int(solver.iter),
        times=p.times,
        states=X,
        controls=U,
        solve_time=time.perf_counter() - start,
        dynamics_error=float(np.max(np.abs(r), initial=0.0)),
        message=f"BoxFDDP: {status} after {solver.iter} iterations, cost {solver.cost:.6g}, goal rows {goal:.2e}"
        + left_out,
    )
