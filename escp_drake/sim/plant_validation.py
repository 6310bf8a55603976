"""Validation by the plant's own physics: the MultibodyPlant integrated by Drake's Simulator.

The optimiser works on the embedded equations (robots/plant_system.py); this replays its controls
on the plant itself, continuous (``time_step = 0``), so that nothing the embedding or its
extension did is taken on trust:

- torque mode: the plant's diagram (with its SceneGraph) with the actuation input held at u_k over
  each interval; the plant's state (q, v) is the simulation's;
- wrench mode: the same, with the spatial force u_k on the body held on the plant's
  ``applied_spatial_force`` input;
- torque mode with a first-order hold (a collocation method's input, linear between knot values
  u_k): the plant's own time derivatives (``EvalTimeDerivatives`` in the same diagram's context, so
  with the same geometry) at u(t), in a LeafSystem whose state is (q, v);
- kinematic mode: the positions integrated through the plant's own q' = N(q) v
  (``MapVelocityToQDot``) with v = u_k held, in a LeafSystem.

The simulated positions are embedded back (robots/plant_embedding.py) and compared with the knots;
the report, its figures and tolerances are those of sim/validation.py, with the minimum signed
distance from the plant's SceneGraph at every sample.
"""

from __future__ import annotations

import time
from typing import Optional, Union

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from ..model.cost import HOLDS
from ..model.drake_lock import DRAKE_LOCK
from ..model.problem import Problem
from ..model.trajectory import Trajectory
from ..robots.plant_system import PlantModel
from ..scp.result import ScpResult
from .simulation import SimulatedTrajectory, advance_held, configure_integrator
from .validation import ValidationReport, check, claimed, knot_tolerance, non_finite_entry, refused


class _KinematicPositions(LeafSystem):
    """q' = N(q) v with the plant's own N, input port "v", continuous state q."""

    def __init__(self, plant):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        nq, nv = plant.num_positions(), plant.num_velocities()
        self.DeclareContinuousState(nq)
        self.DeclareVectorInputPort("v", BasicVector(nv))

    def DoCalcTimeDerivatives(self, context, derivatives):
        q = context.get_continuous_state_vector().CopyToVector()
        v = self.get_input_port(0).Eval(context)
        self._plant.SetPositions(self._context, q)
        derivatives.get_mutable_vector().SetFromVector(self._plant.MapVelocityToQDot(self._context, v))


class _PlantUnderFirstOrderHold(LeafSystem):
    """(q, v)' = the plant's time derivatives at the actuation u(t) of a first-order hold."""

    def __init__(self, model: PlantModel, times: np.ndarray, knot_controls: np.ndarray):
        super().__init__()
        from pydrake.trajectories import PiecewisePolynomial

        self._plant = model.plant
        self._context = model.diagram.CreateDefaultContext()
        self._plant_context = model.plant.GetMyMutableContextFromRoot(self._context)
        self._port = model.plant.get_actuation_input_port()
        self._u = PiecewisePolynomial.FirstOrderHold(np.asarray(times, dtype=float), np.asarray(knot_controls).T)
        self.DeclareContinuousState(model.plant.num_positions() + model.plant.num_velocities())

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        self._plant.SetPositionsAndVelocities(self._plant_context, x)
        self._port.FixValue(self._plant_context, self._u.value(context.get_time()).reshape(-1))
        derivatives.get_mutable_vector().SetFromVector(
            self._plant.EvalTimeDerivatives(self._plant_context).CopyToVector()
        )


def simulate_plant(
    model: PlantModel,
    mode: str,
    times: np.ndarray,
    controls: np.ndarray,
    x0: np.ndarray,
    substeps: int = 4,
    accuracy: float = 1e-11,
    distance_cutoff: float = 1.0,
    hold: str = "zoh",
    stop_on_collision: bool = False,
    wrench_body: Optional[str] = None,
) -> SimulatedTrajectory:
    """The plant's trajectory under the controls, sampled ``substeps`` times per interval, in the
    embedded coordinates (x_q, and v in torque mode). ``hold``: "zoh", u_k (K-1 rows) held over
    each interval, or "foh" (torque mode only), u linear between K knot values.
    ``stop_on_collision``: end the replay at the first sample in collision (``stopped_at``): the
    verdict is then settled, and a torque-driven plant pressed into an obstacle makes the
    integrator crawl through the stiff contact. Wrench mode (``wrench_body``): u_k is the spatial
    force (tau, f) on that body at its origin, in the world frame, fed to the plant's
    ``applied_spatial_force`` port, its actuation (if any) held at zero."""
    start = time.perf_counter()
    emb, plant = model.embedding, model.plant
    Nq = emb.position_dim
    q0 = emb.positions(np.asarray(x0, dtype=float)[None, :Nq])[0]
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    if hold == "foh" and mode != "torque":
        raise ValueError(f"hold 'foh' replays torques; mode {mode!r} holds velocities piecewise constant")
    expected = len(times) - (hold == "zoh")
    if len(controls) != expected:
        raise ValueError(f"controls: {hold} needs {expected} rows on {len(times)} knots, got {len(controls)}")
    if hold == "foh":
        system = _PlantUnderFirstOrderHold(model, times, controls)
        diagram = system  # a LeafSystem simulates alone
        context = system.CreateDefaultContext()
        context.SetContinuousState(np.concatenate([q0, np.asarray(x0, dtype=float)[Nq:]]))
        controls = controls[:-1]  # one per interval for advance_held, which holds nothing here

        def set_input(u):
            pass

        def positions():
            return context.get_continuous_state_vector().CopyToVector()[: plant.num_positions()]

        def state():
            x = context.get_continuous_state_vector().CopyToVector()
            return np.concatenate([emb.embed(x[None, : plant.num_positions()])[0], x[plant.num_positions() :]])
    elif mode in ("torque", "wrench"):
        diagram = model.diagram
        context = diagram.CreateDefaultContext()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, q0)
        plant.SetVelocities(plant_context, np.asarray(x0, dtype=float)[Nq:])
        if mode == "torque":
            port = plant.get_actuation_input_port()

            def set_input(u):
                port.FixValue(plant_context, u)

        else:
            if wrench_body is None:
                raise ValueError("wrench mode: give wrench_body, the body the spatial force acts on")
            from pydrake.multibody.math import SpatialForce
            from pydrake.multibody.plant import ExternallyAppliedSpatialForce

            body = plant.GetBodyByName(wrench_body)
            if plant.num_actuators():
                plant.get_actuation_input_port().FixValue(plant_context, np.zeros(plant.num_actuators()))
            port = plant.get_applied_spatial_force_input_port()

            def set_input(u):
                force = ExternallyAppliedSpatialForce()
                force.body_index = body.index()
                force.p_BoBq_B = np.zeros(3)
                force.F_Bq_W = SpatialForce(np.asarray(u[:3], dtype=float), np.asarray(u[3:6], dtype=float))
                port.FixValue(plant_context, [force])

        def state():
            return np.concatenate(
                [emb.embed(plant.GetPositions(plant_context)[None])[0], plant.GetVelocities(plant_context)]
            )

        def positions():
            return plant.GetPositions(plant_context)
    else:
        builder = DiagramBuilder()
        system = builder.AddSystem(_KinematicPositions(plant))
        builder.ExportInput(system.get_input_port(0), "v")
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        sys_context = system.GetMyMutableContextFromRoot(context)
        sys_context.SetContinuousState(q0)
        port = diagram.get_input_port(0)

        def set_input(u):
            port.FixValue(context, u)

        def positions():
            return sys_context.get_continuous_state_vector().CopyToVector()

        def state():
            return emb.embed(positions()[None])[0]

    context.SetTime(float(times[0]))
    set_input(controls[0])
    simulator = Simulator(diagram, context)
    configure_integrator(simulator, times, accuracy)
    simulator.Initialize()

    def sample():
        return state(), model.collision.min_distance(positions(), distance_cutoff)

    has_geometry = len(model.collision.query().inspector().GetCollisionCandidates()) > 0
    stop = (lambda s: s[1] < 0.0) if stop_on_collision and has_geometry else None
    fine_t, samples, knot_samples, diverged = advance_held(
        simulator, times, controls, set_input, sample, substeps, stop
    )
    fine_x, dists = [x for x, _ in samples], [d for _, d in samples]
    knots = [x for x, _ in knot_samples]
    return SimulatedTrajectory(
        np.array(fine_t),
        np.array(fine_x),
        np.array(knots),
        float(min(dists)) if has_geometry else None,
        time.perf_counter() - start,
        stopped_at=fine_t[-1] if len(knots) < len(times) else None,
        stop_reason=diverged,
    )


def validate_on_plant(
    problem: Problem,
    trajectory: Union[Trajectory, ScpResult],
    model: PlantModel,
    mode: str,
    substeps: int = 4,
    hold: str = "zoh",
    wrench_body: Optional[str] = None,
) -> ValidationReport:
    """Replay the trajectory's controls (``trajectory``: a :class:`Trajectory`, or an answer with its
    fields, such as an ``ScpResult``) on the plant itself (the module's docstring), held as ``hold``
    says, and check the figures and tolerances of sim/validation.py; the replay stops at its first
    collision, a failure whatever follows. ``wrench_body``: wrench mode's body (``simulate_plant``)."""
    result = claimed(problem, trajectory)
    bad = non_finite_entry(result)
    if bad is not None:
        return refused(problem, result, bad)
    with DRAKE_LOCK:  # model/drake_lock.py
        return _validate_on_plant(problem, result, model, mode, substeps, hold, wrench_body)


def _validate_on_plant(problem, result, model, mode, substeps, hold, wrench_body=None) -> ValidationReport:
    start = time.perf_counter()
    traj = simulate_plant(
        model,
        mode,
        result.times,
        result.controls,
        problem.x0,
        substeps,
        hold=hold,
        stop_on_collision=True,
        wrench_body=wrench_body,
    )
    tol = knot_tolerance(problem, result.states, result.controls, hold)
    report = check(problem, result, traj, tol, hold)
    report.wall_time = time.perf_counter() - start
    return report
