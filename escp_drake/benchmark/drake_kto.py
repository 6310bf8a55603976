"""Drake's KinematicTrajectoryOptimization on the benchmark's arm instances (``drake-kto-snopt``,
``drake-kto-ipopt``).

The same instance, posed the way a Drake user would pose it:
- a cubic B-spline in the joint angles (``CONTROL_POINTS`` control points), the duration fixed to T;
- the cost: Drake's ``AddPathEnergyCost``, the integral of |dq/ds|^2 over the normalised time s, which
  is T times escp's energy sum_k h_k |u_k|^2 in the limit of fine knots: the same minimiser;
- the plant's position and velocity bounds (``AddPositionBounds``, ``AddVelocityBounds``), start and
  goal configurations at rest (``AddPathPositionConstraint``, ``AddPathVelocityConstraint``);
- ``MinimumDistanceLowerBoundConstraint`` on the same plant and scene with the instance's margin, at
  every knot time and at the midpoint of every interval (the samples of escp's rows between knots);
- the initial guess: the instance's guess (the roadmap's route), its angles at the control points'
  parameters.

Modelling differences from escp's problem: the trajectory is a spline, not a held-control
discretisation, so its velocity varies inside an interval; its collision rows are Drake's smoothed
hinge on all pairs within 1 cm of the bound, where escp's are the nearest pairs' signed distances.
The result is resampled at the knots, q_k = q(t_k), with the controls u_k = (q_{k+1} - q_k) / h_k
that the held-control replay (and escp's cost) take: the Simulator's validation and the cost are
escp's own.
"""

from __future__ import annotations

import time

import numpy as np

from .nlp_solver import output_of, solve_program
from .output import MethodOutput

CONTROL_POINTS = 20


def resample(problem, trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(joint angles (K, n), embedded states (K, 2n), held controls (K-1, n)) of a joint-angle
    trajectory (anything with ``value(t)``) at the problem's knots."""
    from ..model.manifolds import torus_embed

    Q = np.array([np.asarray(trajectory.value(float(t))).reshape(-1) for t in problem.times])
    U = np.diff(Q, axis=0) / problem.steps[:, None]
    return Q, torus_embed(Q), U


def solve_kto(instance, solver_name: str, time_limit: float = 60.0) -> MethodOutput:
    from pydrake.multibody.inverse_kinematics import MinimumDistanceLowerBoundConstraint
    from pydrake.planning import KinematicTrajectoryOptimization

    from ..model.manifolds import torus_angles
    from ..robots.collision import SignedDistancePenalty

    p, arm = instance.problem, instance.robot
    start = time.perf_counter()
    plant, diagram = arm.collision.plant, arm.collision.diagram
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    n, T = plant.num_positions(), float(p.horizon)
    q0, qf = p.instance.start, p.instance.goal
    kto = KinematicTrajectoryOptimization(n, CONTROL_POINTS, 4, T)
    prog = kto.get_mutable_prog()
    kto.AddDurationConstraint(T, T)
    kto.AddPositionBounds(plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits())
    kto.AddVelocityBounds(plant.GetVelocityLowerLimits(), plant.GetVelocityUpperLimits())
    kto.AddPathPositionConstraint(q0, q0, 0.0)
    kto.AddPathPositionConstraint(qf, qf, 1.0)
    kto.AddPathVelocityConstraint(np.zeros(n), np.zeros(n), 0.0)
    kto.AddPathVelocityConstraint(np.zeros(n), np.zeros(n), 1.0)
    kto.AddPathEnergyCost(1.0)
    margin = float(next(pen.margin for pen in p.penalties if isinstance(pen, SignedDistancePenalty)))
    collision = MinimumDistanceLowerBoundConstraint(plant, margin, plant_context, None, 0.01)
    samples = np.linspace(0.0, 1.0, 2 * p.num_knots - 1)  # every knot and every interval's midpoint
    for s in samples[1:-1]:
        kto.AddPathPositionConstraint(collision, float(s))
    # the initial guess: the instance's route at the control points' parameters
    Qg = torus_angles(p.initial_guess[0])
    s_cp = np.linspace(0.0, 1.0, CONTROL_POINTS)
    guess_cp = np.array([[np.interp(s, np.linspace(0, 1, Qg.shape[0]), Qg[:, j]) for s in s_cp] for j in range(n)])
    prog.SetInitialGuess(kto.control_points(), guess_cp)
    prog.SetInitialGuess(kto.duration(), T)
    result = solve_program(prog, solver_name, time_limit)
    traj = kto.ReconstructTrajectory(result)
    _, X, U = resample(p, traj)
    # a spline: no discrete dynamics of its own, a dynamics error of 0
    return output_of(result, solver_name, p.times, X, U, time.perf_counter() - start, 0.0)
