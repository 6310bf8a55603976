"""The paper's 7-DoF arm (Section V): kinematic joints on T^7 inside R^14, among obstacles.

The robot is escp_drake/data/panda_spheres.sdf (Panda kinematics, joint and velocity limits, collision
spheres) with a scene's boxes and spheres, through the generic plant path (robots/plant_system.py):
its embedding is T^7 in R^14, its system the torus's (systems/torus.py), its obstacle and
self-collision rows the plant's signed distances (between non-adjacent links, which
MultibodyPlant leaves unfiltered: links two apart do collide, e.g. the wrist folding back on the
forearm), and its joint limits the circles' linear rows (robots/plant_problem.py). This module adds
what is the paper's instance: sampled start and goal, the roadmap guess, the benchmark's seeds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np

from ..model.instance import InstanceDescription
from ..model.manifolds import torus_embed
from ..model.penalty import LinearPenalty
from ..model.pointwise import linear_constraint, torus_rows
from ..model.problem import Problem
from .collision import SignedDistancePenalty
from .plant_embedding import circle_angle
from .plant_problem import collision_penalty as plant_collision_penalty
from .plant_problem import joint_limit_penalty as plant_joint_limit_penalty
from .plant_system import PlantModel, kinematic_system, load_plant
from .roadmap import lazy_prm, polyline_at
from .scene import MODELS_DIR, Scene, add_scene_geometry, load_scene

PANDA_SDF = MODELS_DIR / "panda_spheres.sdf"
NUM_JOINTS = 7


@dataclass
class ArmModel:
    """The arm and its scene in one Drake diagram (a :class:`PlantModel` from the generic plant path),
    with limits read from the model file."""

    plant_model: PlantModel
    scene: Scene
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray

    @property
    def collision(self):
        return self.plant_model.collision

    def add_to_plant(self, plant, scene_graph) -> None:
        """Load the arm and the scene into another (unfinalised) plant, e.g. a display diagram's."""
        from pydrake.multibody.parsing import Parser

        Parser(plant).AddModels(str(PANDA_SDF))
        add_scene_geometry(plant, self.scene)

    def after_finalize(self, plant, scene_graph) -> None:
        """Nothing: MultibodyPlant filters the adjacent links' collisions itself."""

    def positions(self, X: np.ndarray) -> np.ndarray:
        return self.plant_model.embedding.positions(np.atleast_2d(X))


def build_arm(scene: Union[str, Scene] = "table_shelves") -> ArmModel:
    """The Panda of panda_spheres.sdf among ``scene``'s obstacles, through :func:`load_plant`."""
    scene = load_scene(scene) if not isinstance(scene, Scene) else scene
    model = load_plant(str(PANDA_SDF), scene=scene)
    if not model.embedding.is_torus or model.embedding.num_positions != NUM_JOINTS:
        raise ValueError(f"{PANDA_SDF} is not a chain of {NUM_JOINTS} revolute joints")
    plant = model.plant
    return ArmModel(
        model,
        scene,
        plant.GetPositionLowerLimits().copy(),
        plant.GetPositionUpperLimits().copy(),
        plant.GetVelocityUpperLimits().copy(),
    )


def angles_jacobian(X: np.ndarray) -> np.ndarray:
    """dq/dx of q_i = atan2(y_i, x_i) at each row of X, (K, 7, 14), from the plant embedding's circle rule."""
    X = np.atleast_2d(X)
    J = np.zeros((X.shape[0], NUM_JOINTS, 2 * NUM_JOINTS))
    i = np.arange(NUM_JOINTS)
    _, J[:, i, 2 * i], J[:, i, 2 * i + 1] = circle_angle(X[:, 0::2], X[:, 1::2])
    return J


def joint_limit_penalty(arm: ArmModel) -> LinearPenalty:
    """The arm's joint limits as rows on the circles (robots/plant_problem.py)."""
    return plant_joint_limit_penalty(arm.plant_model, 2 * NUM_JOINTS)


def collision_penalty(
    arm: ArmModel, margin: float = 0.02, cutoff: float = 0.12, num_rows: int = 4
) -> SignedDistancePenalty:
    return plant_collision_penalty(arm.plant_model, 2 * NUM_JOINTS, margin, cutoff, num_rows, "arm collisions")


def sample_configuration(
    arm: ArmModel, rng: np.random.Generator, clearance: float, max_tries: int = 2000
) -> np.ndarray:
    """Joint angles uniform within 95 % of the limits with every pair at least ``clearance`` apart."""
    mid, half = 0.5 * (arm.lower + arm.upper), 0.475 * (arm.upper - arm.lower)
    for _ in range(max_tries):
        q = mid + half * rng.uniform(-1.0, 1.0, NUM_JOINTS)
        if arm.collision.min_distance(q, cutoff=clearance + 1e-3) >= clearance:
            return q
    raise RuntimeError(f"no collision-free configuration in {max_tries} samples of scene {arm.scene.name!r}")


def polyline_speeds(Q: np.ndarray, horizon: float, scheme: str = "midpoint") -> np.ndarray:
    """Joint speeds that make the knot angles Q (K, n) an exact solution of the discrete dynamics.

    With the control held over an interval, the midpoint and trapezoidal rules turn a circle by
    2 atan(h u / 2) per step, so u_k = (2 / h) tan(dq_k / 2) with dq_k the step from knot k to
    k + 1; the two-stage Gauss step turns it by 2 atan2(h u / 2, 1 - (h u)^2 / 12), so with
    t = tan(dq_k / 2), h u_k = 2 t / (1/2 + sqrt(1/4 + t^2 / 3)). A guess whose controls agree
    with its states starts E-SCP with zero dynamics residual.
    """
    h = horizon / (Q.shape[0] - 1)
    t = np.tan(0.5 * np.diff(Q, axis=0))
    if scheme == "gauss2":
        return 2.0 * t / (0.5 + np.sqrt(0.25 + t**2 / 3.0)) / h
    return 2.0 * t / h


# (nodes, neighbours) of the roadmaps tried in turn; the later ones only where the first finds no
# route, so the instances the first solves keep their guess
ROADMAP_SCHEDULE = ((400, 8), (1000, 16), (2000, 16), (4000, 16))


def joint_roadmap_route(
    arm: ArmModel,
    a: np.ndarray,
    b: np.ndarray,
    margin: float,
    rng: np.random.Generator,
    schedule: Sequence[tuple[int, int]] = ROADMAP_SCHEDULE,
    clearance: float = 0.01,
) -> Optional[np.ndarray]:
    """A collision-free polyline of joint angles from a to b, within the limits, or None.

    Each (nodes, neighbours) of ``schedule`` is a fresh roadmap from the same ``rng``, tried
    until one finds a route. In 7 dimensions a sparse roadmap is often disconnected; the straight
    line that is left then runs through an obstacle, and the local methods converge from it to
    trajectories whose knots are clear but that pass through a thin obstacle between two knots.
    """
    sd = lambda q: arm.collision.min_distance(q, cutoff=margin + clearance + 0.05)
    for nodes, neighbours in schedule:
        route = lazy_prm(
            a,
            b,
            lambda: rng.uniform(arm.lower, arm.upper),
            lambda q: sd(q) >= margin + clearance,
            lambda q: sd(q) >= margin + 0.5 * clearance,
            step=0.05,
            nodes=nodes,
            neighbours=neighbours,
        )
        if route is not None:
            return route
    return None


def joint_planned_route(
    arm: ArmModel,
    a: np.ndarray,
    b: np.ndarray,
    margin: float,
    seed: int,
    clearance: float = 0.01,
    time_limit: float = 5.0,
) -> Optional[np.ndarray]:
    """A collision-free polyline of joint angles from a to b, within the limits, from OMPL's
    RRT-Connect (:func:`escp_drake.robots.sampling_planner.rrt_connect`; seeded from ``seed``),
    with the roadmap's clearance: every point margin + clearance from contact. None when none is
    found within ``time_limit``."""
    from .sampling_planner import route_seeds, rrt_connect

    sd = lambda q: arm.collision.min_distance(q, cutoff=margin + clearance + 0.05)
    free = lambda q: sd(q) >= margin + clearance
    return rrt_connect(a, b, arm.lower, arm.upper, free, 0.05, int(route_seeds(seed)[0]), time_limit)


def straight_line_collides(arm: ArmModel, q0: np.ndarray, qf: np.ndarray, samples: int = 60) -> bool:
    s = np.linspace(0.0, 1.0, samples)[:, None]
    return any(arm.collision.min_distance(q, cutoff=0.05) < 0.0 for q in q0 + s * (qf - q0))


def arm_problem(
    scene: Union[str, Scene] = "table_shelves",
    seed: int = 0,
    q0: Optional[np.ndarray] = None,
    qf: Optional[np.ndarray] = None,
    num_knots: int = 120,
    horizon: float = 30.0,
    margin: float = 0.02,
    arm: Optional[ArmModel] = None,
    require_collision: bool = True,
    initialization: str = "roadmap",
    discretization: str = "gauss2",
    **problem_kwargs,
) -> tuple[Problem, ArmModel]:
    """The paper's arm instance: rest-to-rest between two collision-free configurations.

    Without q0 and qf, both are sampled from ``seed`` (and, with ``require_collision``,
    re-sampled until the straight line between them collides, as in the paper's benchmark).
    Given q0 or qf in collision (closer than ``margin``) raises ValueError before any solve.

    ``initialization``: "roadmap" (default) follows a collision-free route in joint space
    from :func:`escp_drake.robots.roadmap.lazy_prm` (seeded from ``seed``; the straight line when none
    is found), "plan" a route from OMPL's RRT-Connect (:func:`joint_planned_route`, the same
    clearance), "straight" the straight line in the angles; either way the controls are the
    exact speeds of the discrete dynamics along it (:func:`polyline_speeds`).

    ``discretization``: "gauss2" by default. On a circle the midpoint rule turns by
    2 atan(h u / 2) where the joint turns by h u, so its controls, and its cost, are too large by
    about (h u)^2 / 12 relative (1e-4 of the cost on the benchmark's instances, more than the
    joint-angle chart's exact discretisation); the fourth-order Gauss step's error is about
    (h u)^4 / 720.
    """
    if initialization not in ("roadmap", "plan", "straight"):
        raise ValueError(f"initialization must be 'roadmap', 'plan' or 'straight', got {initialization!r}")
    arm = arm if arm is not None else build_arm(scene)
    rng = np.random.default_rng(seed)
    clearance = margin + 0.01
    given = q0 is not None or qf is not None
    for name, q in (("q0", q0), ("qf", qf)):
        if q is not None:
            q = np.asarray(q, dtype=float)
            if q.shape != (NUM_JOINTS,) or not np.isfinite(q).all():
                raise ValueError(f"{name} must be {NUM_JOINTS} finite joint angles, got {q!r}")
            if np.any(q < arm.lower) or np.any(q > arm.upper):
                bad = int(np.nonzero((q < arm.lower) | (q > arm.upper))[0][0])
                raise ValueError(
                    f"{name}[{bad}] = {q[bad]:.4f} rad is outside the joint limits "
                    f"[{arm.lower[bad]:.4f}, {arm.upper[bad]:.4f}]"
                )
            arm.collision.require_clear(name, q, q, margin)
    for _ in range(200):
        a = np.asarray(q0, dtype=float) if q0 is not None else sample_configuration(arm, rng, clearance)
        b = np.asarray(qf, dtype=float) if qf is not None else sample_configuration(arm, rng, clearance)
        if given or not require_collision or straight_line_collides(arm, a, b):
            break
    system = kinematic_system(arm.plant_model, name="Panda arm T^7")
    route = None
    if initialization == "roadmap":
        route = joint_roadmap_route(arm, a, b, margin, np.random.default_rng([seed, 7]))
    elif initialization == "plan":
        route = joint_planned_route(arm, a, b, margin, seed)
    Q = polyline_at(route if route is not None else np.array([a, b]), np.linspace(0.0, 1.0, num_knots))
    guess = (torus_embed(Q), polyline_speeds(Q, horizon, discretization))
    penalties = [collision_penalty(arm, margin), joint_limit_penalty(arm)]
    goal = linear_constraint(horizon, torus_rows(b, 2 * NUM_JOINTS), name="goal configuration")
    problem = Problem(
        system,
        horizon,
        num_knots,
        torus_embed(a),
        [goal],
        penalties=penalties,
        initial_guess=guess,
        discretization=discretization,
        instance=InstanceDescription("manipulator", seed, arm.scene.name, a.copy(), b.copy(), initialization),
        **problem_kwargs,
    )
    return problem, arm


TORQUE_GOAL_TOLERANCE = 0.01


def torque_arm_problem(
    scene: Union[str, Scene] = "table_shelves",
    seed: int = 0,
    num_knots: int = 60,
    horizon: float = 10.0,
    margin: float = 0.02,
    arm: Optional[ArmModel] = None,
    discretization: str = "gauss2",
) -> tuple[Problem, ArmModel]:
    """The arm's instance ``seed`` driven by the Panda's joint torques, rest to rest.

    The start, the goal and the roadmap route are :func:`arm_problem`'s for the same seed; the state
    is (cos q, sin q, v) and the control the actuation within the model's effort limits
    (robots/plant_system.py, torque mode), with its velocity limits as rows. The guess: the route at
    the knots, its speeds averaged to the knots (zero at both ends), and at each interval the torques
    that hold the arm against gravity at the interval's midpoint. The goal tolerance of the
    validation is ``TORQUE_GOAL_TOLERANCE`` (rad and rad/s): the discretisation's bound for a
    torque-driven plant is loose (sim/validation.py), so the task states the one it needs.
    """
    from ..model.manifolds import torus_angles
    from .plant_problem import plant_problem

    arm = arm if arm is not None else build_arm(scene)
    kinematic, _ = arm_problem(
        seed=seed, arm=arm, num_knots=num_knots, horizon=horizon, margin=margin, discretization=discretization
    )
    a, b = kinematic.instance.start, kinematic.instance.goal
    Q = torus_angles(kinematic.initial_guess[0])
    speeds = kinematic.initial_guess[1]
    V = np.zeros_like(Q)
    V[1:-1] = 0.5 * (speeds[:-1] + speeds[1:])
    model = arm.plant_model
    plant = model.plant
    context = plant.CreateDefaultContext()
    U = np.zeros((num_knots - 1, plant.num_actuators()))
    for k in range(num_knots - 1):
        plant.SetPositions(context, 0.5 * (Q[k] + Q[k + 1]))
        U[k] = -plant.CalcGravityGeneralizedForces(context)
    X = np.concatenate([model.embedding.embed(Q), V], axis=1)
    problem = plant_problem(
        model, "torque", a, b, horizon, num_knots, initial_guess=(X, U), margin=margin, discretization=discretization
    )
    rest = np.zeros(NUM_JOINTS)
    drawn = InstanceDescription(
        "manipulator-torque", seed, arm.scene.name, np.concatenate([a, rest]), np.concatenate([b, rest]), "roadmap"
    )
    return dataclasses.replace(problem, instance=drawn, goal_tolerance=TORQUE_GOAL_TOLERANCE), arm
