"""The free flyer in closed loop: EscpPlanner flying Drake's own floating body through the ISS module.

The plant is not the planner's model: a MultibodyPlant free body (continuous, no gravity) whose
mass and inertia are off from the planner's by ``mass_error`` and ``inertia_error`` (relative),
pushed by a random force and torque (piecewise constant, a new draw every ``disturbance_period``
seconds, of size ``disturbance`` times 5 % of the flyer's force and torque bounds). The planner's
control (force in the world frame, torque in the body frame, as robots/spacecraft.py has them) is
applied as an ExternallyAppliedSpatialForce at the body's origin.

The plant's state is (quaternion, position, angular velocity in the world, velocity in the
world); the planner's is (r, v, q, w) with w in the body frame: ``flyer_state`` maps one to the other.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from ..robots.spacecraft import ACCEL_MAX, ANG_ACCEL_MAX, INERTIA, MASS, RADIUS, spacecraft_problem
from .planner import EscpPlanner, replan_parameters, replan_statistics


def _rotation(quat: np.ndarray) -> np.ndarray:
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RotationMatrix

    return RotationMatrix(Quaternion(quat / np.linalg.norm(quat))).matrix()


def flyer_state(plant_state: np.ndarray) -> np.ndarray:
    """The plant's (quat, p, w_W, v_W) as the planner's (r, v, q, w_B), the quaternion normalised
    (a measurement of the attitude)."""
    quat = plant_state[0:4] / np.linalg.norm(plant_state[0:4])
    R = _rotation(quat)
    return np.concatenate([plant_state[4:7], plant_state[10:13], quat, R.T @ plant_state[7:10]])


def plant_state_of(x: np.ndarray) -> np.ndarray:
    """The planner's (r, v, q, w_B) as the plant's (quat, p, w_W, v_W)."""
    quat = x[6:10] / np.linalg.norm(x[6:10])
    return np.concatenate([quat, x[0:3], _rotation(quat) @ x[10:13], x[3:6]])


class FlyerWrench(LeafSystem):
    """Control (force in the world, torque in the body) plus the disturbance -> the spatial force on the body."""

    def __init__(self, body_index, disturbances: np.ndarray, disturbance_period: float):
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce

        super().__init__()
        self._body = body_index
        self._disturbances = disturbances  # (n, 6): force and torque in the world, per period
        self._period = disturbance_period
        self.DeclareVectorInputPort("control", BasicVector(6))
        self.DeclareVectorInputPort("state", BasicVector(13))
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc
        )

    def disturbance(self, t: float) -> np.ndarray:
        i = min(int(t / self._period), len(self._disturbances) - 1)
        return self._disturbances[i]

    def _calc(self, context, output) -> None:
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce

        u = self.get_input_port(0).Eval(context)
        s = self.get_input_port(1).Eval(context)
        d = self.disturbance(context.get_time())
        R = _rotation(s[0:4])
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body
        force.p_BoBq_B = np.zeros(3)
        force.F_Bq_W = SpatialForce(R @ u[3:6] + d[3:6], u[0:3] + d[0:3])
        output.set_value([force])


@dataclass
class ClosedLoopReport:
    reached: bool
    position_error: float
    attitude_error: float  # radians
    speed: float
    min_signed_distance: float
    statistics: dict
    wall_time: float
    times: np.ndarray
    states: np.ndarray  # the planner's coordinates, sampled

    @property
    def success(self) -> bool:
        return self.reached and self.min_signed_distance >= 0.0


def spacecraft_closed_loop(
    seed: int = 0,
    disturbance: float = 1.0,
    mass_error: float = 0.05,
    inertia_error: float = 0.05,
    period: float = 1.0,
    budget: float = 0.4,
    fallback: str = "last_plan",
    closed: bool = True,
    settle: float = 10.0,
    disturbance_period: float = 2.0,
    sample: float = 0.25,
    min_horizon: float = 2.0,
    meshcat=None,
    progress: Optional[Callable[[float, float], None]] = None,
) -> ClosedLoopReport:
    """Fly instance ``seed`` of the benchmark's flyer (spacecraft_problem) with the planner in the
    loop (``closed``; else the first plan replayed open loop) until the mission's end plus
    ``settle`` seconds; the report says whether it ended at the goal (within 5 cm, 3 degrees and
    2 cm/s) and how close it came to the scene. ``progress(t, t_end)``, if given, is called at every
    sample of the simulated time.

    The planner replans every ``period`` = 1 s (two of the plan's knots), with ``budget`` = 0.4 s
    per replan so that a replan ends well before the next; past the mission's end it holds the goal
    over ``min_horizon`` = 2 s, short enough that a correction acts within two replans (over 12.5 s
    the disturbance torque kept the attitude 0.5 rad off on seed 3)."""
    from pydrake.geometry import Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
    from pydrake.multibody.tree import SpatialInertia, UnitInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from ..robots.scene import add_scene_geometry

    start = time.perf_counter()
    problem, flyer = spacecraft_problem(seed=seed)
    rng = np.random.default_rng([seed, 20])
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    m = MASS * (1.0 + mass_error)
    j = INERTIA * (1.0 + inertia_error)
    body = plant.AddRigidBody("flyer", SpatialInertia(m, np.zeros(3), UnitInertia(j / m, j / m, j / m)))
    plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(RADIUS), "flyer", CoulombFriction(0.5, 0.5))
    add_scene_geometry(plant, flyer.scene)
    plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
    plant.Finalize()
    end_time = problem.horizon
    n = int(np.ceil((end_time + settle) / disturbance_period)) + 1
    directions = rng.standard_normal((n, 6))
    directions[:, :3] /= np.linalg.norm(directions[:, :3], axis=1, keepdims=True)
    directions[:, 3:] /= np.linalg.norm(directions[:, 3:], axis=1, keepdims=True)
    sizes = 0.05 * disturbance * np.array([MASS * ACCEL_MAX] * 3 + [INERTIA * ANG_ACCEL_MAX] * 3)
    wrench = builder.AddSystem(FlyerWrench(body.index(), directions * sizes, disturbance_period))

    def brake(x):  # to rest, within the balls: a damper on v and w
        f = -MASS * x[3:6] / 2.0
        t = -INERTIA * x[10:13] / 1.0
        f *= min(1.0, MASS * ACCEL_MAX / max(np.linalg.norm(f), 1e-12))
        t *= min(1.0, INERTIA * ANG_ACCEL_MAX / max(np.linalg.norm(t), 1e-12))
        return np.concatenate([f, t])

    planner = builder.AddSystem(
        EscpPlanner(
            problem,
            13,
            flyer_state,
            period if closed else 10.0 * (end_time + settle),
            end_time=end_time,
            min_horizon=min_horizon,
            budget=budget,
            fallback=fallback,
            brake=brake,
            params=replan_parameters(),
        )
    )
    builder.Connect(plant.get_state_output_port(), planner.get_input_port(0))
    builder.Connect(plant.get_state_output_port(), wrench.get_input_port(1))
    builder.Connect(planner.get_output_port(0), wrench.get_input_port(0))
    builder.Connect(wrench.get_output_port(0), plant.get_applied_spatial_force_input_port())
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositionsAndVelocities(plant_context, plant_state_of(problem.x0))
    sg_context = scene_graph.GetMyContextFromRoot(context)
    simulator = Simulator(diagram, context)
    if visualizer is not None:
        visualizer.StartRecording(False)
    simulator.Initialize()
    times, states, dists = [], [], []
    for t in np.arange(0.0, end_time + settle + 1e-9, sample):
        simulator.AdvanceTo(float(t))
        if progress is not None:
            progress(float(t), end_time + settle)
        times.append(float(t))
        states.append(flyer_state(plant.GetPositionsAndVelocities(plant_context)))
        pairs = scene_graph.get_query_output_port().Eval(sg_context).ComputeSignedDistancePairwiseClosestPoints(1.0)
        dists.append(min((p.distance for p in pairs), default=1.0))
    X = np.array(states)
    if visualizer is not None:
        from pydrake.geometry import Rgba

        visualizer.StopRecording()
        visualizer.PublishRecording()
        meshcat.SetLine("executed path", X[:, 0:3].T.copy(), 3.0, Rgba(0.9, 0.3, 0.1, 1.0))
        plan = planner.GetOutputPort("plan").Eval(planner.GetMyContextFromRoot(context)).reshape(-1, 13)
        meshcat.SetLine("last plan", plan[:, 0:3].T.copy(), 2.0, Rgba(0.1, 0.5, 0.9, 1.0))
    goal = problem.instance.goal
    final = X[-1]
    q_err = abs(float(np.dot(final[6:10], goal[6:10])))
    attitude_error = 2.0 * float(np.arccos(min(1.0, q_err)))
    position_error = float(np.linalg.norm(final[0:3] - goal[0:3]))
    speed = float(np.linalg.norm(final[3:6]))
    reached = bool(position_error <= 0.05 and attitude_error <= np.deg2rad(3.0) and speed <= 0.02)
    return ClosedLoopReport(
        reached,
        position_error,
        attitude_error,
        speed,
        float(min(dists)),
        replan_statistics(planner.records(context)),
        time.perf_counter() - start,
        np.array(times),
        X,
    )
