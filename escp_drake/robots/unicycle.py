"""The unicycle in a scene (systems/unicycle.py is the system): its footprint as SceneGraph geometry,
the signed-distance penalty of the footprint against the scene, and the bench's seeded instance
with random discs near the straight line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np

from ..model.instance import InstanceDescription
from ..model.problem import Problem
from ..systems.unicycle import pose, pose_goal, straight_guess, unicycle_system
from .collision import CollisionModel, SignedDistancePenalty
from .scene import Scene, add_scene_geometry, load_scene

RADIUS = 0.25  # the footprint: a sphere centred on the ground plane, whose section is a disc


# -- the robot in a scene: the footprint as SceneGraph geometry ---------------------------------
@dataclass
class UnicycleModel:
    """The unicycle's footprint (a free body carrying a sphere at z = 0) and a scene in one diagram.

    The scene's spheres centred at z = 0 are discs on the ground, its boxes walls; the footprint's
    signed distances are those of discs in the plane, and they do not depend on the heading.
    """

    collision: CollisionModel
    scene: Scene
    radius: float

    def add_to_plant(self, plant, scene_graph) -> None:
        add_unicycle_and_scene(plant, self.scene, self.radius)

    def after_finalize(self, plant, scene_graph) -> None:
        pass

    @staticmethod
    def positions(X: np.ndarray) -> np.ndarray:
        """Display positions of the free body: the heading as a rotation about z, (x, y, 0)."""
        th = np.arctan2(X[:, 3], X[:, 2])
        Q = np.zeros((X.shape[0], 7))
        Q[:, 0], Q[:, 3] = np.cos(0.5 * th), np.sin(0.5 * th)
        Q[:, 4:6] = X[:, 0:2]
        return Q


def add_unicycle_and_scene(plant, scene: Scene, radius: float = RADIUS) -> None:
    from pydrake.geometry import Box, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import SpatialInertia

    body = plant.AddRigidBody("unicycle", SpatialInertia.SolidSphereWithMass(1.0, radius))
    plant.RegisterCollisionGeometry(
        body, RigidTransform(), Sphere(radius), "unicycle_footprint", CoulombFriction(0.5, 0.5)
    )
    plant.RegisterVisualGeometry(
        body, RigidTransform(), Sphere(radius), "unicycle_visual", np.array([0.9, 0.6, 0.2, 0.6])
    )
    # a box along the body's x axis shows the heading
    plant.RegisterVisualGeometry(
        body,
        RigidTransform([0.5 * radius, 0.0, 0.0]),
        Box(radius, 0.3 * radius, 0.3 * radius),
        "unicycle_heading",
        np.array([0.2, 0.3, 0.8, 1.0]),
    )
    add_scene_geometry(plant, scene)


def build_unicycle(scene: Union[str, Scene] = "unicycle_field", radius: float = RADIUS) -> UnicycleModel:
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    scene = load_scene(scene) if not isinstance(scene, Scene) else scene
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_unicycle_and_scene(plant, scene, radius)
    plant.Finalize()
    return UnicycleModel(CollisionModel(builder.Build(), plant, scene_graph), scene, radius)


def footprint_positions(X: np.ndarray) -> np.ndarray:
    """The free body's positions for the distance queries: identity attitude, (x, y, 0)."""
    Q = np.zeros((X.shape[0], 7))
    Q[:, 0] = 1.0
    Q[:, 4:6] = X[:, 0:2]
    return Q


def footprint_positions_jacobian(X: np.ndarray) -> np.ndarray:
    J = np.zeros((X.shape[0], 7, 4))
    J[:, 4, 0] = J[:, 5, 1] = 1.0
    return J


def collision_penalty(
    model: UnicycleModel, margin: float = 0.05, cutoff: float = 0.4, num_rows: int = 4
) -> SignedDistancePenalty:
    return SignedDistancePenalty(
        model.collision,
        footprint_positions,
        footprint_positions_jacobian,
        margin,
        cutoff,
        num_rows,
        "unicycle collisions",
    )


def random_discs(
    start: np.ndarray,
    goal: np.ndarray,
    rng: np.random.Generator,
    clear: float,
    count: tuple[int, int] = (2, 3),
    radius: tuple[float, float] = (0.3, 0.6),
    spread: float = 0.3,
) -> list[tuple[np.ndarray, float]]:
    """Two or three discs near the straight line from start to goal (seeded): centres at a fraction
    U(0.25, 0.75) along it plus a normal offset N(0, spread^2) per axis, radii U(radius); a disc that
    would come within ``clear`` of the start or the goal is drawn again."""
    out = []
    n = int(rng.integers(count[0], count[1] + 1))
    while len(out) < n:
        s, r = rng.uniform(0.25, 0.75), float(rng.uniform(*radius))
        c = start[:2] + s * (goal[:2] - start[:2]) + rng.normal(0.0, spread, 2)
        if min(np.linalg.norm(c - start[:2]), np.linalg.norm(c - goal[:2])) > r + clear:
            out.append((np.array([c[0], c[1], 0.0]), r))
    return out


def unicycle_scene_problem(
    scene: Union[str, Scene] = "unicycle_field",
    seed: int = 0,
    start: Optional[np.ndarray] = None,
    goal: Optional[np.ndarray] = None,
    discs: Union[str, Sequence, None] = "random",
    horizon: float = 12.0,
    num_knots: int = 60,
    margin: float = 0.05,
    initialization: str = "straight",
    **problem_kwargs,
) -> tuple[Problem, UnicycleModel]:
    """Pose to pose in a scene: the start sampled (from ``seed``) in the scene's first keep-in zone,
    the goal in its last, headings uniform; ``discs``: "random" adds :func:`random_discs` to the
    scene's obstacles (seeded), a list of ((x, y), r) adds those, None none. ``initialization``:
    "straight" (the only one): the straight line between the poses, the heading's angle
    interpolated, zero controls; no roadmap."""
    if initialization != "straight":
        raise ValueError(f"initialization must be 'straight' for the unicycle, got {initialization!r}")
    base = load_scene(scene) if not isinstance(scene, Scene) else scene
    zones = base.usable_keepin()
    if len(zones) < 2 and (start is None or goal is None):
        raise ValueError(f"scene {base.name!r} needs two keepin_zones (start and goal) to sample from")
    rng = np.random.default_rng(seed)
    clearance = margin + 0.05
    for name, value in (("start", start), ("goal", goal)):
        if value is not None:
            value = np.asarray(value, dtype=float)
            if value.shape != (4,) or not np.isfinite(value).all() or abs(value[2] ** 2 + value[3] ** 2 - 1) > 1e-9:
                raise ValueError(f"{name} must be a pose (x, y, cos th, sin th) on the circle, got {value!r}")

    def sample(zone):
        lo, hi = zone
        return pose(*rng.uniform(lo[:2], hi[:2]), rng.uniform(-np.pi, np.pi))

    a = np.asarray(start, dtype=float) if start is not None else sample(zones[0])
    b = np.asarray(goal, dtype=float) if goal is not None else sample(zones[-1])
    if isinstance(discs, str):
        if discs != "random":
            raise ValueError(f"discs must be 'random', a list of ((x, y), r) or None, got {discs!r}")
        extra = random_discs(a, b, rng, RADIUS + clearance)
    else:
        extra = [(np.array([c[0], c[1], 0.0]), float(r)) for c, r in (discs or [])]
    scene_i = Scene(base.name, list(base.boxes), list(base.spheres) + extra, list(base.keepin), list(base.objects))
    model = build_unicycle(scene_i)
    for name, value in (("start", a), ("goal", b)):
        model.collision.require_clear(name, value, footprint_positions(value[None])[0], margin)
    penalties = [collision_penalty(model, margin)]
    kwargs = {"initial_guess": straight_guess(a, b, num_knots), **problem_kwargs}
    problem = Problem(
        unicycle_system(),
        horizon,
        num_knots,
        a,
        [pose_goal(horizon, b[0], b[1], float(np.arctan2(b[3], b[2])))],
        penalties=penalties,
        instance=InstanceDescription("unicycle", seed, base.name, a.copy(), b.copy(), initialization),
        **kwargs,
    )
    return problem, model
