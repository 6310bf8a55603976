"""A unicycle (a car seen from above) on R^2 x S^1 inside R^4, with bounded speed and turn rate.

State x = (p_x, p_y, c, s), the heading on the unit circle as (cos th, sin th); controls
u = (v, w), the forward speed and the turn rate, in a box:

    p_x' = v c,   p_y' = v s,   c' = -w s,   s' = w c.

The heading's circle is kept by the flow (c c' + s s' = 0), so the midpoint rule keeps it
exactly once the discrete dynamics hold; E(x) = c^2 + s^2 - 1 only measures it. The car cannot
move sideways, which makes it the system where a poor guess (zero speed) linearises to an
infeasible LEOCP: the virtual controls of leocp.py are what carry it off such a guess.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np

from ..robots.collision import CollisionModel, SignedDistancePenalty
from ..model.control_set import ControlSet
from ..model.penalty import FunctionPenalty
from ..model.pointwise import PointwiseConstraint
from ..model.instance import InstanceDescription
from ..model.problem import Problem
from ..robots.scene import Scene, add_scene_geometry, load_scene
from ..model.system import EmbeddedSystem

RADIUS = 0.25  # the footprint: a sphere centred on the ground plane, whose section is a disc


def _dynamics(x, u):
    out = np.empty(4, dtype=np.result_type(x, u))
    out[0] = u[0] * x[2]
    out[1] = u[0] * x[3]
    out[2] = -u[1] * x[3]
    out[3] = u[1] * x[2]
    return out


def _batch(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    v, w = U[:, 0], U[:, 1]
    return np.stack([v * X[:, 2], v * X[:, 3], -w * X[:, 3], w * X[:, 2]], axis=1)


def _batch_jacobian(X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    K = X.shape[0]
    v, w = U[:, 0], U[:, 1]
    A = np.zeros((K, 4, 4))
    A[:, 0, 2], A[:, 1, 3], A[:, 2, 3], A[:, 3, 2] = v, v, -w, w
    B = np.zeros((K, 4, 2))
    B[:, 0, 0], B[:, 1, 0], B[:, 2, 1], B[:, 3, 1] = X[:, 2], X[:, 3], -X[:, 3], X[:, 2]
    return A, B


def unicycle_system(max_speed: float = 1.0, max_turn_rate: float = 1.0) -> EmbeddedSystem:
    """The unicycle, |v| <= max_speed, |w| <= max_turn_rate."""
    for name, value in (("max_speed", max_speed), ("max_turn_rate", max_turn_rate)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return EmbeddedSystem(
        name="unicycle R^2 x S^1",
        state_dim=4,
        control_dim=2,
        dynamics=_dynamics,
        manifold_residual=lambda X: np.asarray(X)[..., 2:3] ** 2 + np.asarray(X)[..., 3:4] ** 2 - 1.0,
        control_set=ControlSet(dim=2, lower=[-max_speed, -max_turn_rate], upper=[max_speed, max_turn_rate]),
        batch_dynamics=_batch,
        batch_jacobian=_batch_jacobian,
        state_names=["x", "y", "cos heading", "sin heading"],
        control_names=["speed", "turn rate"],
        state_groups={"position": [0, 1], "heading": [2, 3]},
    )


def pose(x: float, y: float, heading: float) -> np.ndarray:
    """The embedded state of a pose."""
    return np.array([x, y, np.cos(heading), np.sin(heading)])


def pose_goal(time: float, x: float, y: float, heading: float) -> PointwiseConstraint:
    """p = (x, y) and the heading's tangential row -sin(th_f) c + cos(th_f) s = 0 at ``time``: three
    rows of full rank on R^2 x S^1 (assumption A1), where fixing c and s would add a redundant one."""
    M = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, -np.sin(heading), np.cos(heading)]])
    return PointwiseConstraint(time=time, matrix=M, offset=M @ pose(x, y, heading), name="goal pose")


def disc_penalty(
    centres: Sequence[Sequence[float]], radii: Sequence[float], margin: float = 0.05, between_knots: int = 3
) -> FunctionPenalty:
    """Rows r_i + margin - |p - c_i| <= 0 for discs (centres (n, 2), radii (n,)), also between the knots."""
    C = np.asarray(centres, dtype=float).reshape(-1, 2)
    R = np.asarray(radii, dtype=float).reshape(-1)
    if R.shape != (C.shape[0],) or np.any(R <= 0):
        raise ValueError(f"discs: {C.shape[0]} centres need as many radii > 0, got {R!r}")

    def rows(x):
        d = np.array([x[0] - c[0] for c in C], dtype=object), np.array([x[1] - c[1] for c in C], dtype=object)
        return np.array([R[i] + margin - (d[0][i] ** 2 + d[1][i] ** 2) ** 0.5 for i in range(C.shape[0])])

    return FunctionPenalty(rows, C.shape[0], "discs", between_knots=between_knots, violation_slack=margin)


def straight_guess(start: np.ndarray, goal: np.ndarray, num_knots: int) -> tuple[np.ndarray, np.ndarray]:
    """The straight line between two poses, the heading's angle interpolated, zero controls."""
    s = np.linspace(0.0, 1.0, num_knots)[:, None]
    a0, a1 = np.arctan2(start[3], start[2]), np.arctan2(goal[3], goal[2])
    a1 = a0 + (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
    X = np.hstack([(1 - s) * start[:2] + s * goal[:2], np.cos((1 - s) * a0 + s * a1), np.sin((1 - s) * a0 + s * a1)])
    return X, np.zeros((num_knots - 1, 2))


def unicycle_problem(
    start: np.ndarray,
    goal: np.ndarray,
    discs: Optional[tuple] = None,
    horizon: float = 12.0,
    num_knots: int = 60,
    margin: float = 0.05,
    **problem_kwargs,
) -> Problem:
    """Pose to pose among discs ((centres, radii)), from the straight line with zero controls."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    penalties = [disc_penalty(*discs, margin=margin)] if discs is not None else []
    kwargs = {"initial_guess": straight_guess(start, goal, num_knots), **problem_kwargs}
    return Problem(
        unicycle_system(),
        horizon,
        num_knots,
        start,
        [pose_goal(horizon, goal[0], goal[1], float(np.arctan2(goal[3], goal[2])))],
        penalties=penalties,
        **kwargs,
    )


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
