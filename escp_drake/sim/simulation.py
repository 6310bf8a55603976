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
    stopped_at: Optional[float] = None  # the time the replay was stopped (in collision), if it was


def configure_integrator(simulator, times: np.ndarray, accuracy: float) -> None:
    """Runge-Kutta 5(4) at ``accuracy``, its steps no longer than the shortest interval."""
    h = float(np.min(np.diff(times)))
    integrator = ResetIntegratorFromFlags(simulator, "runge_kutta5", h)
    integrator.set_target_accuracy(accuracy)
    integrator.set_maximum_step_size(h)


def advance_held(simulator, times: np.ndarray, controls: np.ndarray, hold, sample, substeps: int, stop=None):
    """From an initialised simulator at times[0]: u_k held (``hold(u_k)``) over each interval, the
    simulator advanced to ``substeps`` points of it, ``sample()`` taken at t_0 and at each point,
    and the replay ended at the first sample for which ``stop(sample)`` is true, if given.
    Returns (the sample times, the samples, the samples at the knots reached)."""
    fine_t, samples = [float(times[0])], [sample()]
    knots = [samples[0]]
    for k in range(len(times) - 1):
        hold(controls[k])
        for j in range(1, substeps + 1):
            t = times[k] + (times[k + 1] - times[k]) * j / substeps
            simulator.AdvanceTo(float(t))
            fine_t.append(float(t))
            samples.append(sample())
            if stop is not None and stop(samples[-1]):
                return fine_t, samples, knots
        knots.append(samples[-1])
    return fine_t, samples, knots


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

    fine_t, samples, knot_samples = advance_held(
        simulator, times, controls, lambda u: u_port.FixValue(context, u), sample, substeps
    )
    fine_x, dists = [x for x, _ in samples], [d for _, d in samples]
    knots = [x for x, _ in knot_samples]
    if record and sim.visualizer is not None:
        sim.visualizer.StopRecording()
        sim.visualizer.PublishRecording()
    min_d = None if sg_context is None else float(min(dists))
    return SimulatedTrajectory(np.array(fine_t), np.array(fine_x), np.array(knots), min_d, time.perf_counter() - start)
