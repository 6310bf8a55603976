"""The compared methods, each a function (instance) -> MethodOutput, all on the same LEOCP machinery.

- ``escp``: E-SCP as the project runs it (GuSTO, midpoint rule, the manifold never constrained,
  finished by Newton's method on the discrete KKT conditions, escp_drake/finish/newton/).
- ``escp-plain``: GuSTO alone, to its step tolerance (no finish): what the Newton finish buys.
- ``escp-second-order``: ``escp`` with the LEOCP's second-order term (SecondOrderParameters,
  transcription/lagrangian_hessian.py), the ablation of the curvature.
- ``escp-rollout``: ``escp`` with each LEOCP answer rolled out through the nonlinear dynamics under
  its linear model's feedback (scp/rollout.py), the ablation of the rollouts.
- ``escp-trapezoidal``: ``escp`` with the paper's trapezoidal rule.
- ``escp-shooting``: GuSTO finished by the shooting method of Section IV instead of by Newton
  (escp_drake/finish/shooting.py, default ShootingParameters).
- ``scp-penalty``: the paper's "SCP": the same engine with the manifold constraint E(x) = 0
  linearised and l1-penalised at every knot (two hinge rows per row of E, weight omega).
- ``scp-chart``: the same engine in local coordinates, the usual Euclidean route: joint angles
  in R^7 for the arm (a global chart of the joints' range, which never crosses +-pi here),
  modified Rodrigues parameters for the spacecraft's attitude (benchmark/spacecraft_mrp.py), as
  the authors' code has its SE(3) free flyer. Its answers are mapped back to the embedding
  (cos/sin, quaternions) for the same metrics and the same Simulator validation.

TrajOpt and TrajOpt-P (trajopt.py), Drake's NLP route (drake_nlp.py), Drake's
KinematicTrajectoryOptimization (drake_kto.py) for the arm, DirectCollocation (drake_dircol.py)
and Crocoddyl's BoxFDDP (crocoddyl_fddp.py, an optional extra) for the torque-driven plants are
registered below.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..scp.escp_solver import solve
from ..model.manifolds import mrp_to_quat, quat_to_mrp, torus_angles, torus_embed
from ..scp.parameters import EscpParameters, SecondOrderParameters
from ..model.penalty import LinearPenalty
from ..model.pointwise import euclidean_rows, linear_constraint
from ..model.problem import Problem
from ..scp.result import ScpResult
from ..finish.shooting import ShootingParameters
from ..model.system import EmbeddedSystem
from .output import MethodOutput


def _from_result(result: ScpResult, states: Optional[np.ndarray] = None) -> MethodOutput:
    accepted = [s for s in result.attempts("shooting") if s.success]
    return MethodOutput(
        result.status.value,
        result.converged,
        result.iterations,
        result.times,
        result.states if states is None else states,
        result.controls,
        result.wall_time,
        result.dynamics_error,
        result.message,
        result.finished_by,
        accepted[0].dual_agreement if accepted else None,
    )


def run_escp(instance, params: EscpParameters) -> MethodOutput:
    return _from_result(solve(instance.problem, params))


def run_escp_shooting(instance, params: EscpParameters) -> MethodOutput:
    return _from_result(solve(instance.problem, dataclasses.replace(params, finishes=(ShootingParameters(),))))


def run_escp_plain(instance, params: EscpParameters) -> MethodOutput:
    return _from_result(solve(instance.problem, dataclasses.replace(params, finishes=())))


def run_escp_second_order(instance, params: EscpParameters) -> MethodOutput:
    return _from_result(solve(instance.problem, dataclasses.replace(params, second_order=SecondOrderParameters())))


def run_escp_rollout(instance, params: EscpParameters) -> MethodOutput:
    return _from_result(solve(instance.problem, dataclasses.replace(params, rollout=True)))


def run_escp_trapezoidal(instance, params: EscpParameters) -> MethodOutput:
    return _from_result(solve(dataclasses.replace(instance.problem, discretization="trapezoidal"), params))


@dataclass
class ManifoldPenalty:
    """Rows +E(x) <= 0 and -E(x) <= 0 of a quadratic residual E(x) = sum_j S_j-weighted x'x - 1
    per group: |E| penalised in l1 (the paper's penalised SCP)."""

    groups: list  # list of index arrays; E_g(x) = |x[g]|^2 - 1
    state_dim: int
    name: str = "manifold penalty"

    @property
    def num_rows(self) -> int:
        return 2 * len(self.groups)

    def evaluate(self, X: np.ndarray):
        K = X.shape[0]
        G = np.empty((K, self.num_rows))
        J = np.zeros((K, self.num_rows, self.state_dim))
        for i, g in enumerate(self.groups):
            e = np.sum(X[:, g] ** 2, axis=1) - 1.0
            G[:, 2 * i], G[:, 2 * i + 1] = e, -e
            J[:, 2 * i, g] = 2.0 * X[:, g]
            J[:, 2 * i + 1, g] = -2.0 * X[:, g]
        return G, J


def manifold_groups(system: EmbeddedSystem) -> list:
    """The system's unit-norm groups (``EmbeddedSystem.unit_norm_groups``): the circles of a torus,
    the quaternion of a flyer. ValueError for a system that declares none."""
    if system.unit_norm_groups is None:
        raise ValueError(
            f"system {system.name!r} declares no unit_norm_groups: a method that imposes or penalises the "
            "manifold itself needs them"
        )
    return [np.asarray(g) for g in system.unit_norm_groups]


def manifold_penalty_problem(p: Problem) -> Problem:
    """``p`` with the manifold rows l1-penalised (the paper's "SCP"), in the midpoint rule."""
    pen = ManifoldPenalty(manifold_groups(p.system), p.system.state_dim)
    return dataclasses.replace(p, penalties=list(p.penalties) + [pen], discretization="midpoint")


def run_scp_penalty(instance, params: EscpParameters) -> MethodOutput:
    return _from_result(solve(manifold_penalty_problem(instance.problem), params))


def _joint_chart_problem(instance) -> Problem:
    """The arm in joint angles: q' = u in R^7, the same collision penalty through the identity map."""
    from ..robots.collision import SignedDistancePenalty

    p, arm = instance.problem, instance.robot
    n = p.system.control_dim
    eye = np.eye(n)

    def batch_jacobian(X, U):
        K = X.shape[0]
        return np.zeros((K, n, n)), np.broadcast_to(eye, (K, n, n)).copy()

    system = EmbeddedSystem(
        "joint angles R^7",
        n,
        n,
        lambda x, u: np.asarray(u) + 0.0 * x,
        lambda X: np.zeros(np.shape(X)[:-1] + (0,)),
        p.system.control_set,
        batch_dynamics=lambda X, U: U.copy(),
        batch_jacobian=batch_jacobian,
    )
    sd = p.penalties[0]
    collisions = SignedDistancePenalty(
        sd.model,
        lambda X: X,
        lambda X: np.broadcast_to(eye, (X.shape[0], n, n)),
        sd.margin,
        sd.cutoff,
        sd.num_rows,
        "arm collisions (chart)",
    )
    lo, hi = arm.lower, arm.upper
    limits = LinearPenalty(np.vstack([eye, -eye]), np.concatenate([hi, -lo]), name="joint limits (chart)")
    goal = linear_constraint(p.horizon, euclidean_rows(p.instance.goal, n), name="goal configuration")
    guess = (torus_angles(p.initial_guess[0]), p.initial_guess[1])
    return Problem(
        system,
        p.horizon,
        p.num_knots,
        p.instance.start,
        [goal],
        cost=p.cost,
        penalties=[collisions, limits],
        initial_guess=guess,
    )


def _mrp_chart_problem(instance) -> Problem:
    """The spacecraft with its attitude in modified Rodrigues parameters (benchmark/spacecraft_mrp.py):
    the same collision penalty on r, the goal attitude as the MRP the initial guess's path ends at."""
    from ..robots.collision import SignedDistancePenalty
    from .spacecraft_mrp import free_flyer_mrp, to_mrp_states

    p = instance.problem
    sd = p.penalties[0]

    def positions(Y):
        Q = np.zeros((Y.shape[0], 7))
        Q[:, 0] = 1.0
        Q[:, 4:7] = Y[:, 0:3]
        return Q

    def positions_jacobian(Y):
        J = np.zeros((Y.shape[0], 7, 12))
        J[:, 4:7, 0:3] = np.eye(3)
        return J

    collisions = SignedDistancePenalty(
        sd.model, positions, positions_jacobian, sd.margin, sd.cutoff, sd.num_rows, "free-flyer collisions (chart)"
    )
    X, U = p.initial_guess
    Y = to_mrp_states(np.vstack([p.x0[None], X[1:]]))  # the path from x0, signs continuous along it
    if p.instance is None:
        raise ValueError("scp-chart on the spacecraft needs problem.instance (spacecraft_problem's goal)")
    goal_state = p.instance.goal
    # the goal's MRP on the same sheet as the guess's last knot: q_f or -q_f, whichever is nearer
    qf = np.asarray(goal_state[6:10], dtype=float)
    q_end = mrp_to_quat(Y[-1, 6:9])
    qf = qf if qf @ q_end >= 0 else -qf
    sigma_f = quat_to_mrp(qf)
    goal = linear_constraint(
        p.horizon,
        euclidean_rows(np.concatenate([goal_state[0:6], sigma_f, goal_state[10:13]]), 12),
        name="goal state (chart)",
    )
    return Problem(
        free_flyer_mrp(),
        p.horizon,
        p.num_knots,
        Y[0],
        [goal],
        cost=p.cost,
        penalties=[collisions],
        initial_guess=(Y, U),
    )


def run_scp_chart(instance, params: EscpParameters) -> MethodOutput:
    if instance.robot_kind == "manipulator":
        result = solve(_joint_chart_problem(instance), params)
        return _from_result(result, states=torus_embed(result.states))
    from .spacecraft_mrp import to_quaternion_states

    result = solve(_mrp_chart_problem(instance), params)
    X = to_quaternion_states(result.states)
    if X[0, 6:10] @ instance.problem.x0[6:10] < 0:  # the chart started from -q0: the same attitude, the other sign
        X[:, 6:10] *= -1.0
    return _from_result(result, states=X)


METHODS: dict[str, Callable] = {
    "escp": run_escp,
    "escp-trapezoidal": run_escp_trapezoidal,
    "escp-shooting": run_escp_shooting,
    "escp-plain": run_escp_plain,
    "escp-second-order": run_escp_second_order,
    "escp-rollout": run_escp_rollout,
    "scp-penalty": run_scp_penalty,
    "scp-chart": run_scp_chart,
}


def _run_trajopt(instance, params: EscpParameters, manifold: bool) -> MethodOutput:
    from .trajopt import TrajOpt, TrajOptParameters

    p = instance.problem
    groups = manifold_groups(p.system) if manifold else None
    return TrajOpt(p, groups, TrajOptParameters(time_limit=params.time_limit or 60.0)).solve()


def run_trajopt(instance, params: EscpParameters) -> MethodOutput:
    return _run_trajopt(instance, params, manifold=False)


def run_trajopt_penalty(instance, params: EscpParameters) -> MethodOutput:
    return _run_trajopt(instance, params, manifold=True)


METHODS["trajopt"] = run_trajopt
METHODS["trajopt-penalty"] = run_trajopt_penalty


def _run_nlp(instance, params: EscpParameters, solver: str) -> MethodOutput:
    from .drake_nlp import solve_nlp

    p = instance.problem
    return solve_nlp(p, solver, manifold_groups(p.system), time_limit=params.time_limit or 60.0)


METHODS["drake-nlp-snopt"] = lambda instance, params: _run_nlp(instance, params, "snopt")
METHODS["drake-nlp-ipopt"] = lambda instance, params: _run_nlp(instance, params, "ipopt")


def _run_kto(instance, params: EscpParameters, solver: str) -> MethodOutput:
    from .drake_kto import solve_kto

    if instance.robot_kind != "manipulator":
        raise ValueError(
            f"drake-kto-{solver}: KinematicTrajectoryOptimization is for the arm, not {instance.robot_kind}"
        )
    return solve_kto(instance, solver, time_limit=params.time_limit or 60.0)


METHODS["drake-kto-snopt"] = lambda instance, params: _run_kto(instance, params, "snopt")
METHODS["drake-kto-ipopt"] = lambda instance, params: _run_kto(instance, params, "ipopt")


def _run_dircol(instance, params: EscpParameters, solver: str) -> MethodOutput:
    from .drake_dircol import solve_dircol

    return solve_dircol(instance, solver, time_limit=params.time_limit or 60.0)


METHODS["drake-dircol-snopt"] = lambda instance, params: _run_dircol(instance, params, "snopt")
METHODS["drake-dircol-ipopt"] = lambda instance, params: _run_dircol(instance, params, "ipopt")


def _run_crocoddyl(instance, params: EscpParameters) -> MethodOutput:
    from .crocoddyl_fddp import solve_crocoddyl_fddp

    return solve_crocoddyl_fddp(instance, time_limit=params.time_limit or 60.0)


METHODS["crocoddyl-fddp"] = _run_crocoddyl
