"""The paper's 7-DoF arm (Section V): kinematic joints on T^7 inside R^14, among obstacles.

The robot is escp_drake/data/panda_spheres.sdf (Panda kinematics, joint and velocity limits, collision
spheres), loaded by Drake's Parser into a MultibodyPlant with a SceneGraph together with a
scene's boxes and spheres. Obstacle and self-collision avoidance (between non-adjacent links:
links two apart do collide, e.g. the wrist folding back on the forearm) are signed-distance
penalties; joint limits are linear penalties on the circles:
q in [lo, hi] <=> cos(q - c) >= cos(L) with c = (lo + hi) / 2, L = (hi - lo) / 2, which in
the embedding is the linear row cos(L) - (cos c, sin c) . (x_i, y_i) <= 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np

from .collision import CollisionModel, SignedDistancePenalty
from ..model.manifolds import torus_angles, torus_embed
from ..model.penalty import LinearPenalty
from ..model.pointwise import linear_constraint, torus_rows
from ..model.instance import InstanceDescription
from ..model.problem import Problem
from .scene import MODELS_DIR, Scene, add_scene_geometry, load_scene
from ..systems.torus import torus_kinematics
from .roadmap import lazy_prm, polyline_at

PANDA_SDF = MODELS_DIR / "panda_spheres.sdf"
NUM_JOINTS = 7
SELF_COLLISION_MIN_GAP = 2  # adjacent links (|i - j| = 1) are not checked against each other


@dataclass
class ArmModel:
    """The arm and its scene in one Drake diagram, with limits read from the model file."""

    collision: CollisionModel
    scene: Scene
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray

    def add_to_plant(self, plant, scene_graph) -> None:
        """Load the arm and the scene into another (unfinalised) plant, e.g. a display diagram's."""
        add_arm_and_scene(plant, self.scene)

    def after_finalize(self, plant, scene_graph) -> None:
        filter_adjacent_links(plant, scene_graph)

    positions = staticmethod(torus_angles)


def add_arm_and_scene(plant, scene: Scene) -> None:
    from pydrake.multibody.parsing import Parser

    Parser(plant).AddModels(str(PANDA_SDF))
    add_scene_geometry(plant, scene)


def filter_adjacent_links(plant, scene_graph) -> None:
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    links = [plant.GetBodyByName(f"panda_link{i}") for i in range(NUM_JOINTS + 1)]
    manager = scene_graph.collision_filter_manager()
    for i in range(len(links)):
        for j in range(i + 1, min(i + SELF_COLLISION_MIN_GAP, len(links))):
            manager.Apply(
                CollisionFilterDeclaration().ExcludeBetween(
                    GeometrySet(plant.GetCollisionGeometriesForBody(links[i])),
                    GeometrySet(plant.GetCollisionGeometriesForBody(links[j])),
                )
            )


def build_arm(scene: Union[str, Scene] = "table_shelves") -> ArmModel:
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    scene = load_scene(scene) if not isinstance(scene, Scene) else scene
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_arm_and_scene(plant, scene)
    plant.Finalize()
    filter_adjacent_links(plant, scene_graph)
    diagram = builder.Build()
    return ArmModel(
        CollisionModel(diagram, plant, scene_graph),
        scene,
        plant.GetPositionLowerLimits().copy(),
        plant.GetPositionUpperLimits().copy(),
        plant.GetVelocityUpperLimits().copy(),
    )


def angles_jacobian(X: np.ndarray) -> np.ndarray:
    """dq/dx of q_i = atan2(y_i, x_i) at each row of X, (K, 7, 14)."""
    K = X.shape[0]
    x, y = X[:, 0::2], X[:, 1::2]
    r2 = x**2 + y**2
    J = np.zeros((K, NUM_JOINTS, 2 * NUM_JOINTS))
    i = np.arange(NUM_JOINTS)
    J[:, i, 2 * i] = -y / r2
    J[:, i, 2 * i + 1] = x / r2
    return J


def joint_limit_penalty(lower: np.ndarray, upper: np.ndarray) -> LinearPenalty:
    c, L = 0.5 * (lower + upper), 0.5 * (upper - lower)
    A = np.zeros((NUM_JOINTS, 2 * NUM_JOINTS))
    i = np.arange(NUM_JOINTS)
    A[i, 2 * i], A[i, 2 * i + 1] = -np.cos(c), -np.sin(c)
    return LinearPenalty(A, -np.cos(L), name="joint limits")


def collision_penalty(
    arm: ArmModel, margin: float = 0.02, cutoff: float = 0.12, num_rows: int = 4
) -> SignedDistancePenalty:
    return SignedDistancePenalty(
        arm.collision, torus_angles, angles_jacobian, margin, cutoff, num_rows, "arm collisions"
    )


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
    is found), "straight" the straight line in the angles; either way the controls are the
    exact speeds of the discrete dynamics along it (:func:`polyline_speeds`).

    ``discretization``: "gauss2" by default. On a circle the midpoint rule turns by
    2 atan(h u / 2) where the joint turns by h u, so its controls, and its cost, are too large by
    about (h u)^2 / 12 relative (1e-4 of the cost on the benchmark's instances, more than the
    joint-angle chart's exact discretisation); the fourth-order Gauss step's error is about
    (h u)^4 / 720.
    """
    if initialization not in ("roadmap", "straight"):
        raise ValueError(f"initialization must be 'roadmap' or 'straight', got {initialization!r}")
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
    system = torus_kinematics(NUM_JOINTS, arm.velocity, name="Panda arm T^7")
    route = (
        joint_roadmap_route(arm, a, b, margin, np.random.default_rng([seed, 7]))
        if initialization == "roadmap"
        else None
    )
    Q = polyline_at(route if route is not None else np.array([a, b]), np.linspace(0.0, 1.0, num_knots))
    guess = (torus_embed(Q), polyline_speeds(Q, horizon, discretization))
    penalties = [collision_penalty(arm, margin), joint_limit_penalty(arm.lower, arm.upper)]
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
