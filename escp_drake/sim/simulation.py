"""The optimised controls replayed on the continuous dynamics in a Drake Simulator diagram.

Diagram: EmbeddedDynamics (continuous state x in R^N, input u) -> x. With a robot model it
also holds the robot's MultibodyPlant as a SceneGraph source, fed by
EmbeddedToPositions (x -> the plant's positions, e.g. q_i = atan2(y_i, x_i)) and
MultibodyPositionToGeometryPose, so the same diagram is checked for collisions (SceneGraph
queries at the simulated configurations) and drawn in Meshcat.

The control is held over each interval exactly as in the discretisation: the input port's
value is fixed to u_k and the simulator advances to the next knot, so the error-controlled
integrator (Runge-Kutta 5(4)) never steps across a jump of the input (FACTS.md: stepping
across the kinks costs 5x, across zero-order-hold jumps 15-20x).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from ..model.system import EmbeddedSystem


class EmbeddedDynamics(LeafSystem):
    """x' = F(x, u) in R^N, with input port "u" and output port "x" (the state)."""

    def __init__(self, system: EmbeddedSystem):
        super().__init__()
        self._system = system
        self.DeclareVectorInputPort("u", system.control_dim)
        state = self.DeclareContinuousState(system.state_dim)
        self.DeclareStateOutputPort("x", state)

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        u = self.get_input_port(0).Eval(context)
        derivatives.get_mutable_vector().SetFromVector(self._system.f(x[None, :], u[None, :])[0])


class EmbeddedToPositions(LeafSystem):
    """The plant's positions from the embedded state (input "x", output "q")."""

    def __init__(self, state_dim: int, num_positions: int, positions):
        super().__init__()
        self._positions = positions
        self.DeclareVectorInputPort("x", state_dim)
        self.DeclareVectorOutputPort("q", num_positions, self._calc)

    def _calc(self, context, output: BasicVector):
        x = self.get_input_port(0).Eval(context)
        output.SetFromVector(self._positions(x[None, :])[0])


@dataclass
class SimulationDiagram:
    diagram: object
    dynamics: EmbeddedDynamics
    plant: object = None  # kept referenced: the diagram's systems hold it by reference
    scene_graph: object = None
    visualizer: object = None
    meshcat: object = None


def build_simulation_diagram(system: EmbeddedSystem, robot=None, meshcat=None) -> SimulationDiagram:
    """The validation (and display) diagram; ``robot`` is an ArmModel or FlyerModel, or None."""
    builder = DiagramBuilder()
    dynamics = builder.AddSystem(EmbeddedDynamics(system))
    builder.ExportInput(dynamics.get_input_port(0), "u")
    builder.ExportOutput(dynamics.get_output_port(0), "x")
    plant = scene_graph = visualizer = None
    if robot is not None:
        from pydrake.geometry import SceneGraph
        from pydrake.multibody.plant import MultibodyPlant
        from pydrake.systems.rendering import MultibodyPositionToGeometryPose

        scene_graph = builder.AddSystem(SceneGraph())
        plant = MultibodyPlant(0.0)
        plant.RegisterAsSourceForSceneGraph(scene_graph)
        robot.add_to_plant(plant, scene_graph)
        plant.Finalize()
        robot.after_finalize(plant, scene_graph)
        to_q = builder.AddSystem(EmbeddedToPositions(system.state_dim, plant.num_positions(), robot.positions))
        to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant))
        builder.Connect(dynamics.get_output_port(0), to_q.get_input_port(0))
        builder.Connect(to_q.get_output_port(0), to_pose.get_input_port())
        builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
        if meshcat is not None:
            from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

            visualizer = MeshcatVisualizer.AddToBuilder(
                builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration)
            )
    return SimulationDiagram(builder.Build(), dynamics, plant, scene_graph, visualizer, meshcat)


@dataclass
class SimulatedTrajectory:
    times: np.ndarray  # (K - 1) * substeps + 1 times, the knots among them
    states: np.ndarray
    knot_states: np.ndarray  # (K, N)
    min_signed_distance: Optional[float]  # along the fine grid, from the diagram's SceneGraph
    wall_time: float
    stopped_at: Optional[float] = None  # the time the replay was stopped (in collision, or diverged), if it was
    stop_reason: Optional[str] = None  # why it was stopped where that was not a collision: the divergence


def configure_integrator(simulator, times: np.ndarray, accuracy: float) -> None:
    """Runge-Kutta 5(4) at ``accuracy``, its steps no longer than the shortest interval."""
    h = float(np.min(np.diff(times)))
    integrator = ResetIntegratorFromFlags(simulator, "runge_kutta5", h)
    integrator.set_target_accuracy(accuracy)
    integrator.set_maximum_step_size(h)
    # a diverging replay drives the error control to ever smaller steps: it raises instead of hanging
    integrator.set_requested_minimum_step_size(MIN_STEP_FRACTION * h)
    integrator.set_throw_on_minimum_step_size_violation(True)


MIN_STEP_FRACTION = 1e-10  # of the shortest interval: the integrator's smallest step before it gives up
DIVERGED = 1e8  # a replayed state beyond this (or non-finite) has diverged, and the replay stops there
MAX_STEPS_PER_INTERVAL = 20000  # integrator steps in one interval beyond which a replay has diverged


def divergence(x: np.ndarray) -> Optional[str]:
    """Why the replayed state x has diverged (non-finite, or beyond DIVERGED), or None."""
    x = np.asarray(x, dtype=float)
    if not np.isfinite(x).all():
        i = int(np.flatnonzero(~np.isfinite(x))[0])
        return f"state[{i}] = {x[i]}"
    if x.size and float(np.max(np.abs(x))) > DIVERGED:
        i = int(np.argmax(np.abs(x)))
        return f"|state[{i}]| = {abs(x[i]):.3g} > {DIVERGED:.0e}"
    return None


def advance_held(simulator, times: np.ndarray, controls: np.ndarray, hold, sample, substeps: int, stop=None):
    """From an initialised simulator at times[0]: u_k held (``hold(u_k)``) over each interval, the
    simulator advanced to ``substeps`` points of it, ``sample()`` taken at t_0 and at each point,
    and the replay ended at the first sample for which ``stop(sample)`` is true, if given, or where
    it diverges: a state that ``divergence`` flags after any integrator step, more than
    MAX_STEPS_PER_INTERVAL steps in one interval, or the integrator or the sample raising. Returns
    (the sample times, the samples, the samples at the knots reached, why it diverged: None if it
    did not)."""
    from pydrake.systems.framework import EventStatus

    watch = {"steps": 0, "reason": None}

    def monitor(root_context):
        watch["steps"] += 1
        reason = divergence(root_context.get_continuous_state_vector().CopyToVector())
        if reason is None and watch["steps"] > MAX_STEPS_PER_INTERVAL:
            reason = f"more than {MAX_STEPS_PER_INTERVAL} integrator steps in one interval"
        if reason is None:
            return EventStatus.Succeeded()
        watch["reason"] = f"at t = {root_context.get_time():.4g} s {reason}"
        return EventStatus.ReachedTermination(simulator.get_system(), reason)

    simulator.set_monitor(monitor)
    fine_t, samples = [float(times[0])], [sample()]
    knots = [samples[0]]
    for k in range(len(times) - 1):
        hold(controls[k])
        watch["steps"] = 0
        for j in range(1, substeps + 1):
            t = times[k] + (times[k + 1] - times[k]) * j / substeps
            try:
                simulator.AdvanceTo(float(t))
                if watch["reason"] is not None:
                    return fine_t, samples, knots, watch["reason"]
                current = sample()
            except RuntimeError as exc:
                now = simulator.get_context().get_time()
                return fine_t, samples, knots, f"at t = {now:.4g} s the replay failed: {str(exc).splitlines()[0][:160]}"
            fine_t.append(float(t))
            samples.append(current)
            if stop is not None and stop(samples[-1]):
                return fine_t, samples, knots, None
        knots.append(samples[-1])
    return fine_t, samples, knots, None


def simulate(
    sim: SimulationDiagram,
    times: np.ndarray,
    controls: np.ndarray,
    x0: np.ndarray,
    substeps: int = 4,
    accuracy: float = 1e-11,
    distance_cutoff: float = 1.0,
    record: bool = False,
) -> SimulatedTrajectory:
    """Integrate x' = F(x, u_k) over each [t_k, t_{k+1}] and sample ``substeps`` points per interval."""
    start = time.perf_counter()
    context = sim.diagram.CreateDefaultContext()
    dyn_context = sim.dynamics.GetMyMutableContextFromRoot(context)
    dyn_context.SetContinuousState(np.asarray(x0, dtype=float))
    context.SetTime(float(times[0]))
    simulator = Simulator(sim.diagram, context)
    configure_integrator(simulator, times, accuracy)
    u_port = sim.diagram.get_input_port(0)
    u_port.FixValue(context, controls[0])
    if record and sim.visualizer is not None:
        sim.visualizer.StartRecording(False)
    simulator.Initialize()
    sg_context = sim.scene_graph.GetMyContextFromRoot(context) if sim.scene_graph is not None else None

    def sample():
        x = dyn_context.get_continuous_state_vector().CopyToVector()
        d = None
        if sg_context is not None:
            pairs = (
                sim.scene_graph.get_query_output_port()
                .Eval(sg_context)
                .ComputeSignedDistancePairwiseClosestPoints(distance_cutoff)
            )
            d = min((p.distance for p in pairs), default=distance_cutoff)
        return x, d

    fine_t, samples, knot_samples, diverged = advance_held(
        simulator, times, controls, lambda u: u_port.FixValue(context, u), sample, substeps
    )
    fine_x, dists = [x for x, _ in samples], [d for _, d in samples]
    knots = [x for x, _ in knot_samples]
    if record and sim.visualizer is not None:
        sim.visualizer.StopRecording()
        sim.visualizer.PublishRecording()
    min_d = None if sg_context is None else float(min(dists))
    return SimulatedTrajectory(
        np.array(fine_t),
        np.array(fine_x),
        np.array(knots),
        min_d,
        time.perf_counter() - start,
        stopped_at=fine_t[-1] if len(knots) < len(times) else None,
        stop_reason=diverged,
    )
