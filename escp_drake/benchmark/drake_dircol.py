"""Drake's DirectCollocation on the benchmark's torque-driven plants (``drake-dircol-snopt``,
``drake-dircol-ipopt``): the swing-ups of the models shipped with Drake (robots/drake_models.py)
and the arm driven by its joint torques (``torque_arm_problem``, robots/arm.py).

The same instance, posed the way Drake's own examples pose it (``DirectCollocation``, not
``DirectTranscription``: Hermite-Simpson collocation is what the acrobot and cart-pole examples use):
- the MultibodyPlant alone, its state (q, v) in joint angles, the Euclidean chart;
- K knots, the instance's, with equal and fixed steps h = T / (K - 1): both step bounds are h.
  ``AddEqualTimeIntervalsConstraints`` is left out, as redundant: with it IPOPT died in a BLAS
  call ("On entry to DTRSV parameter number 6 had an illegal value") on every swing-up tried,
  and without it IPOPT solves them;
- cubic states and a first-order-hold input between the knot values u_k;
- the running cost u' R u with escp's R (``AddRunningCost``, which DirectCollocation sums by the
  trapezoidal rule of the knot values);
- the instance's control box at every knot, and the plant's finite position and velocity limits at
  every knot, where escp penalises them as rows;
- the start (q0, v0) and the goal (q_goal, 0) as bounding boxes on the first and last states;
- the instance's obstacles (the arm's shelves; the acrobot's lower link against its base): Drake's
  ``MinimumDistanceLowerBoundConstraint`` on the model's own plant and SceneGraph with the
  instance's margin, at every knot's positions;
- the initial guess: the instance's guess (states in joint angles, its held controls as knot values).

Modelling differences from escp's problem, each stated where the comparison reads it:
- the input is a first-order hold, not held per interval; the harness replays it as such on the
  same plant (sim/plant_validation.py) and evaluates escp's cost functional, the integral of
  u' R u, on it exactly (model/cost.py), while DirectCollocation minimises the trapezoidal sum;
- the goal angles are one lift, q_goal itself, where escp's rows on the circles accept q_goal + 2 pi j;
- the distance constraints hold at the knots only (the Hermite-Simpson midpoint state is not a
  decision variable), where escp also has rows between the knots; the replay checks both between
  the knots; Drake's constraint is its smoothed hinge on every pair within 1 cm of the bound, escp's
  rows the nearest pairs' signed distances.

The answer's knot states are embedded (robots/plant_embedding.py) and its knot inputs returned as
the method's input with ``hold = "foh"``; its dynamics error is the largest violation of the
collocation constraints.
"""

from __future__ import annotations

import time

import numpy as np

from .nlp_solver import output_of, solve_program
from .output import MethodOutput


def solve_dircol(instance, solver_name: str, time_limit: float = 60.0) -> MethodOutput:
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.planning import DirectCollocation, DirectCollocationConstraint
    from pydrake.trajectories import PiecewisePolynomial

    from ..robots.collision import SignedDistancePenalty
    from ..robots.plant_system import PlantModel

    p, model = instance.problem, instance.robot
    torque_state = isinstance(model, PlantModel) and p.system.state_dim == (
        model.embedding.position_dim + model.embedding.num_velocities
    )
    if not torque_state:
        raise ValueError(
            f"drake-dircol: DirectCollocation is for torque-driven MultibodyPlants, not {instance.robot_kind}"
        )
    start = time.perf_counter()
    emb = model.embedding
    plant = MultibodyPlant(0.0)  # the dynamics alone: no SceneGraph, so no geometry and no contact
    model.add_to_plant(plant, None)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    K, T = p.num_knots, float(p.horizon)
    h = T / (K - 1)
    dc = DirectCollocation(plant, context, K, h, h, plant.get_actuation_input_port().get_index())
    prog = dc.prog()
    u = dc.input()
    lo, hi = p.system.control_set.lower, p.system.control_set.upper
    for i in range(len(lo)):
        if np.isfinite(lo[i]):
            dc.AddConstraintToAllKnotPoints(u[i] >= lo[i])
        if np.isfinite(hi[i]):
            dc.AddConstraintToAllKnotPoints(u[i] <= hi[i])
    x_lo = np.concatenate([plant.GetPositionLowerLimits(), plant.GetVelocityLowerLimits()])
    x_hi = np.concatenate([plant.GetPositionUpperLimits(), plant.GetVelocityUpperLimits()])
    for i in np.nonzero(np.isfinite(x_lo) | np.isfinite(x_hi))[0]:
        for k in range(K):
            prog.AddBoundingBoxConstraint(x_lo[i], x_hi[i], dc.state(k)[i])
    x0, xf = np.asarray(p.instance.start, dtype=float), np.asarray(p.instance.goal, dtype=float)
    prog.AddBoundingBoxConstraint(x0, x0, dc.initial_state())
    prog.AddBoundingBoxConstraint(xf, xf, dc.final_state())
    margins = [pen.margin for pen in p.penalties if isinstance(pen, SignedDistancePenalty)]
    if margins:
        from pydrake.multibody.inverse_kinematics import MinimumDistanceLowerBoundConstraint

        geometry_context = model.plant.GetMyMutableContextFromRoot(model.diagram.CreateDefaultContext())
        distance = MinimumDistanceLowerBoundConstraint(model.plant, float(min(margins)), geometry_context, None, 0.01)
        for k in range(1, K - 1):  # the start and the goal are fixed, and clear (plant_problem checks them)
            prog.AddConstraint(distance, dc.state(k)[: plant.num_positions()])
    R = p.cost_R
    dc.AddRunningCost(sum(R[i, j] * u[i] * u[j] for i in range(len(u)) for j in range(len(u))))
    X, U = p.default_guess()
    Nq = emb.position_dim
    Xj = np.concatenate([emb.positions(X[:, :Nq]), X[:, Nq:]], axis=1)
    times = p.times
    dc.SetInitialTrajectory(
        PiecewisePolynomial.FirstOrderHold(times, np.vstack([U, U[-1:]]).T),
        PiecewisePolynomial.FirstOrderHold(times, Xj.T),
    )
    result = solve_program(prog, solver_name, time_limit)
    Xs = dc.GetStateSamples(result).T  # (K, nq + nv)
    Us = dc.GetInputSamples(result).T  # (K, m), the first-order hold's knot values
    states = np.concatenate([emb.embed(Xs[:, : plant.num_positions()]), Xs[:, plant.num_positions() :]], axis=1)
    defect = 0.0
    for binding in prog.GetAllConstraints():
        if isinstance(binding.evaluator(), DirectCollocationConstraint):
            val = binding.evaluator().Eval(result.GetSolution(binding.variables()))
            defect = max(defect, float(np.max(np.abs(val))))
    return output_of(result, solver_name, times, states, Us, time.perf_counter() - start, defect, hold="foh")
