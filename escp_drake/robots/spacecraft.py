"""The paper's free-flying spacecraft (Ex): (r, v, q, w) in R^6 x S^3 x R^3 inside R^13.

r' = v, v' = u1 / m, q' = 0.5 Omega(w) q, w' = J^-1 (u2 - w x J w). The quaternion is four
plain coordinates, never normalised and never constrained. Figures of NASA's Astrobee as the
E-SCP authors' code has them: m = 7.0 kg, J = 0.1083 I, |u1 / m| <= 0.1 m/s^2,
|J^-1 u2| <= 50 deg/s^2 (balls in U), collision sphere of radius 0.264 m.

The scene's keep-out boxes (walls) and obstacles are SceneGraph geometry; the body is a
free MultibodyPlant body carrying the collision sphere, whose positions are
(1, 0, 0, 0, r): the sphere's distances do not depend on the attitude.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from .collision import CollisionModel, SignedDistancePenalty
from ..model.control_set import Ball, ControlSet
from ..model.manifolds import quat_omega, quat_slerp
from ..model.pointwise import euclidean_rows, linear_constraint, quaternion_rows
from ..model.instance import InstanceDescription
from ..model.problem import Problem
from .roadmap import lazy_prm, polyline_at
from .scene import Scene, add_scene_geometry, load_scene
from ..model.system import EmbeddedSystem, constant_input_matrix
from ..systems.attitude import attitude_jacobian, attitude_rates, attitude_weighted_hessian, inertia_matrix

MASS = 7.0
INERTIA = 0.1083
RADIUS = 0.264
ACCEL_MAX = 0.1  # m/s^2
ANG_ACCEL_MAX = np.deg2rad(50.0)  # rad/s^2


def flyer_inertia_and_controls(
    mass: float, inertia, accel_max: float, ang_accel_max: float
) -> tuple[np.ndarray, np.ndarray, ControlSet]:
    """(J, J^-1, U) of the free flyer: U is the force ball |u1 / m| <= accel_max and the torque
    ball |J^-1 u2| <= ang_accel_max, the same in every attitude coordinate (spacecraft_mrp.py too)."""
    J = inertia_matrix(inertia)
    force_max = mass * accel_max
    # |J^-1 u2| <= a for J = j I is |u2| <= j a; for a general J this ball is the inner one
    torque_max = float(np.linalg.eigvalsh(J).min()) * ang_accel_max
    return J, np.linalg.inv(J), ControlSet(dim=6, balls=[Ball((0, 1, 2), force_max), Ball((3, 4, 5), torque_max)])


def free_flyer(
    mass: float = MASS, inertia=INERTIA, accel_max: float = ACCEL_MAX, ang_accel_max: float = ANG_ACCEL_MAX
) -> EmbeddedSystem:
    J, Jinv, control_set = flyer_inertia_and_controls(mass, inertia, accel_max, ang_accel_max)

    def dynamics(x, u):
        v, q, w = x[3:6], x[6:10], x[10:13]
        return np.concatenate(
            [v, np.asarray(u[:3]) / mass, 0.5 * quat_omega(w) @ q, Jinv @ (np.asarray(u[3:6]) - np.cross(w, J @ w))]
        )

    def batch_dynamics(X, U):
        return np.concatenate(
            [X[:, 3:6], U[:, :3] / mass, attitude_rates(X[:, 6:10], X[:, 10:13], U[:, 3:6], J, Jinv)], axis=1
        )

    def batch_jacobian(X, U):
        K = X.shape[0]
        A = np.zeros((K, 13, 13))
        A[:, 0:3, 3:6] = np.eye(3)
        A[:, 6:13, 6:13] = attitude_jacobian(X[:, 6:10], X[:, 10:13], J, Jinv)
        B = np.zeros((K, 13, 6))
        B[:, 3:6, 0:3] = np.eye(3) / mass
        B[:, 10:13, 3:6] = Jinv
        return A, B

    def batch_weighted_hessian(X, U, C):
        # r' = v and v' = u1 / m are linear: only the attitude's block is non-zero
        W = np.zeros((X.shape[0], 13, 13))
        W[:, 6:13, 6:13] = attitude_weighted_hessian(C[:, 6:10], C[:, 10:13], J, Jinv)
        return W, np.zeros((X.shape[0], 6, 13))

    return EmbeddedSystem(
        name="free flyer R^6 x S^3 x R^3",
        state_dim=13,
        control_dim=6,
        dynamics=dynamics,
        manifold_residual=lambda X: np.sum(np.asarray(X)[..., 6:10] ** 2, axis=-1, keepdims=True) - 1.0,
        control_set=control_set,
        batch_dynamics=batch_dynamics,
        batch_jacobian=batch_jacobian,
        batch_input_matrix=constant_input_matrix(batch_jacobian, 13, 6),
        batch_weighted_hessian=batch_weighted_hessian,
        state_names=["x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz"],
        control_names=["Fx", "Fy", "Fz", "Mx", "My", "Mz"],
        state_groups={"position": [0, 1, 2], "velocity": [3, 4, 5], "attitude": [6, 7, 8, 9], "rates": [10, 11, 12]},
        unit_norm_groups=[[6, 7, 8, 9]],
    )


@dataclass
class FlyerModel:
    collision: CollisionModel
    scene: Scene
    radius: float

    def add_to_plant(self, plant, scene_graph) -> None:
        """Load the body and the scene into another (unfinalised) plant, e.g. a display diagram's."""
        add_flyer_and_scene(plant, self.scene, self.radius)

    def after_finalize(self, plant, scene_graph) -> None:
        pass

    @staticmethod
    def positions(X: np.ndarray) -> np.ndarray:
        """Display positions: the state's attitude (normalised only for drawing) and position."""
        Q = np.zeros((X.shape[0], 7))
        Q[:, 0:4] = X[:, 6:10] / np.linalg.norm(X[:, 6:10], axis=1, keepdims=True)
        Q[:, 4:7] = X[:, 0:3]
        return Q


def add_flyer_and_scene(plant, scene: Scene, radius: float = RADIUS) -> None:
    from pydrake.geometry import Box, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import SpatialInertia

    body = plant.AddRigidBody("astrobee", SpatialInertia.SolidSphereWithMass(MASS, radius))
    plant.RegisterCollisionGeometry(
        body, RigidTransform(), Sphere(radius), "astrobee_sphere", CoulombFriction(0.5, 0.5)
    )
    plant.RegisterVisualGeometry(
        body, RigidTransform(), Sphere(radius), "astrobee_visual", np.array([0.9, 0.6, 0.2, 0.6])
    )
    # a box inside the sphere shows the attitude
    plant.RegisterVisualGeometry(
        body, RigidTransform(), Box(0.3, 0.2, 0.12), "astrobee_body", np.array([0.2, 0.3, 0.8, 1.0])
    )
    add_scene_geometry(plant, scene)


def build_flyer(scene: Union[str, Scene] = "iss_module", radius: float = RADIUS) -> FlyerModel:
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    scene = load_scene(scene) if not isinstance(scene, Scene) else scene
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_flyer_and_scene(plant, scene, radius)
    plant.Finalize()
    return FlyerModel(CollisionModel(builder.Build(), plant, scene_graph), scene, radius)


def flyer_positions(X: np.ndarray) -> np.ndarray:
    """The free body's positions (qw, qx, qy, qz, x, y, z) for each state: identity attitude, position r."""
    Q = np.zeros((X.shape[0], 7))
    Q[:, 0] = 1.0
    Q[:, 4:7] = X[:, 0:3]
    return Q


def flyer_positions_jacobian(X: np.ndarray) -> np.ndarray:
    J = np.zeros((X.shape[0], 7, 13))
    J[:, 4:7, 0:3] = np.eye(3)
    return J


def collision_penalty(
    flyer: FlyerModel, margin: float = 0.05, cutoff: float = 0.3, num_rows: int = 4
) -> SignedDistancePenalty:
    return SignedDistancePenalty(
        flyer.collision, flyer_positions, flyer_positions_jacobian, margin, cutoff, num_rows, "free-flyer collisions"
    )


def roadmap_route(
    flyer: FlyerModel,
    a: np.ndarray,
    b: np.ndarray,
    margin: float,
    rng: np.random.Generator,
    nodes: int = 400,
    clearance: float = 0.01,
) -> Optional[np.ndarray]:
    """A collision-free polyline of positions from a to b (:func:`escp_drake.robots.roadmap.lazy_prm`),
    sampled in the usable keep-in boxes, or None."""
    sd = lambda p: flyer.collision.min_distance(flyer_positions(p[None])[0], cutoff=margin + clearance + 0.1)
    boxes = flyer.scene.usable_keepin()
    vol = np.array([np.prod(hi - lo) for lo, hi in boxes])

    def sample() -> np.ndarray:
        lo, hi = boxes[rng.choice(len(boxes), p=vol / vol.sum())]
        return rng.uniform(lo, hi)

    return lazy_prm(
        a,
        b,
        sample,
        lambda p: sd(p) >= margin + clearance,
        lambda p: sd(p) >= margin + 0.5 * clearance,
        step=0.1,
        nodes=nodes,
    )


def planned_route(
    flyer: FlyerModel,
    a: np.ndarray,
    b: np.ndarray,
    margin: float,
    seed: int,
    clearance: float = 0.01,
    time_limit: float = 5.0,
) -> Optional[np.ndarray]:
    """A collision-free polyline of positions from a to b inside the usable keep-in boxes, from
    OMPL's RRT-Connect (:func:`escp_drake.robots.sampling_planner.rrt_connect`, seeded from
    ``seed``), with the roadmap's clearance; None when none is found within ``time_limit``."""
    from .sampling_planner import route_seeds, rrt_connect

    boxes = flyer.scene.usable_keepin()
    if not boxes:
        return None
    lo = np.min([box[0] for box in boxes], axis=0)
    hi = np.max([box[1] for box in boxes], axis=0)
    inside = lambda p: any(np.all(p >= box[0]) and np.all(p <= box[1]) for box in boxes)
    sd = lambda p: flyer.collision.min_distance(flyer_positions(p[None])[0], cutoff=margin + clearance + 0.1)
    free = lambda p: inside(p) and sd(p) >= margin + clearance
    if not (free(np.asarray(a, dtype=float)) and free(np.asarray(b, dtype=float))):
        return None  # a start or goal outside the boxes: the keep-in route decides
    return rrt_connect(a, b, lo, hi, free, 0.1, int(route_seeds(seed)[0]), time_limit)


def detour_obstacles(
    flyer: FlyerModel, route: np.ndarray, margin: float, samples: int = 20, clearance: float = 0.05
) -> np.ndarray:
    """Bend each segment of ``route`` round the obstacles in its way: the segment's midpoint
    moved sideways (0.35 or 0.7 m along either normal), whichever leaves the least penetration
    of margin + clearance along it (measured at ``samples`` points); unchanged where nothing
    comes that close. More instances converge from this route than from the straight line
    (docs/benchmarks.md, "Measurements behind the code")."""
    want = margin + clearance

    def penetration(points: np.ndarray) -> float:
        P = polyline_at(points, np.linspace(0.0, 1.0, samples))
        return float(
            sum(
                max(0.0, want - flyer.collision.min_distance(flyer_positions(p[None])[0], cutoff=want + 0.5)) for p in P
            )
        )

    out = [route[0]]
    for p, q in zip(route[:-1], route[1:]):
        base = penetration(np.array([p, q]))
        best, best_pts = base, None
        d = q - p
        if base > 0 and np.linalg.norm(d) > 0:
            n1 = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 * np.linalg.norm(d) else [1.0, 0.0, 0.0])
            n1 /= np.linalg.norm(n1)
            n2 = np.cross(d / np.linalg.norm(d), n1)
            for s in (0.35, 0.7):
                for n in (n1, -n1, n2, -n2):
                    pts = np.array([p, 0.5 * (p + q) + s * n, q])
                    v = penetration(pts)
                    if v < best - 1e-12:
                        best, best_pts = v, pts
        if best_pts is not None:
            out.append(best_pts[1])
        out.append(q)
    return np.array(out)


def sample_position(flyer: FlyerModel, rng: np.random.Generator, clearance: float, max_tries: int = 5000) -> np.ndarray:
    """A point uniform in a keep-in box (boxes weighted by volume) at least ``clearance`` from all geometry."""
    boxes = flyer.scene.usable_keepin()
    if not boxes:
        raise ValueError(f"scene {flyer.scene.name!r} has no keepin_zones to sample starts and goals from")
    vol = np.array([np.prod(hi - lo) for lo, hi in boxes])
    for _ in range(max_tries):
        lo, hi = boxes[rng.choice(len(boxes), p=vol / vol.sum())]
        r = rng.uniform(lo, hi)
        if flyer.collision.min_distance(flyer_positions(r[None, :])[0], cutoff=clearance + 1e-3) >= clearance:
            return r
    raise RuntimeError(f"no free position in {max_tries} samples of scene {flyer.scene.name!r}")


def random_quaternion(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    return q / np.linalg.norm(q)


def spacecraft_problem(
    scene: Union[str, Scene] = "iss_module",
    seed: int = 0,
    r0: Optional[np.ndarray] = None,
    rf: Optional[np.ndarray] = None,
    num_knots: int = 100,
    horizon: float = 50.0,
    margin: float = 0.05,
    flyer: Optional[FlyerModel] = None,
    initialization: str = "roadmap",
    **problem_kwargs,
) -> tuple[Problem, FlyerModel]:
    """Rest-to-rest between two free positions with random attitudes (seeded).

    ``initialization`` (positions at constant speed along a polyline, attitudes by SLERP):
    "roadmap" (default) a collision-free route from a lazy probabilistic roadmap in the
    keep-in boxes (:func:`roadmap_route`, seeded from ``seed``), else the keep-in route;
    "plan" the same from OMPL's RRT-Connect (:func:`planned_route`), else the keep-in route;
    "keepin" the scene's keep-in route (:meth:`Scene.keepin_route`, through the faces the
    corridors share) bent round obstacles (:func:`detour_obstacles`); "straight" the straight
    line, through walls if need be.
    """
    if initialization not in ("roadmap", "plan", "keepin", "straight"):
        raise ValueError(f"initialization must be 'roadmap', 'plan', 'keepin' or 'straight', got {initialization!r}")
    flyer = flyer if flyer is not None else build_flyer(scene)
    rng = np.random.default_rng(seed)
    for name, r in (("r0", r0), ("rf", rf)):
        if r is not None:
            r = np.asarray(r, dtype=float)
            if r.shape != (3,) or not np.isfinite(r).all():
                raise ValueError(f"{name} must be 3 finite coordinates, got {r!r}")
            flyer.collision.require_clear(name, r, flyer_positions(r[None, :])[0], margin)
    a = np.asarray(r0, dtype=float) if r0 is not None else sample_position(flyer, rng, margin + 0.05)
    b = np.asarray(rf, dtype=float) if rf is not None else sample_position(flyer, rng, margin + 0.05)
    corridor = flyer.scene.keepin_route(a, b)
    for _ in range(100):  # a sampled goal must be reachable through the corridors
        if rf is not None or corridor is not None:
            break
        b = sample_position(flyer, rng, margin + 0.05)
        corridor = flyer.scene.keepin_route(a, b)
    else:
        raise RuntimeError(f"no reachable goal in 100 samples of scene {flyer.scene.name!r} from r0 = {a}")
    q0, qf = random_quaternion(rng), random_quaternion(rng)
    x0 = np.concatenate([a, np.zeros(3), q0, np.zeros(3)])
    s = np.linspace(0.0, 1.0, num_knots)[:, None]
    X = np.zeros((num_knots, 13))
    route = None
    if initialization == "roadmap":
        route = roadmap_route(flyer, a, b, margin, np.random.default_rng([seed, 7]))
    elif initialization == "plan":
        route = planned_route(flyer, a, b, margin, seed)
    if route is None and initialization in ("roadmap", "plan", "keepin") and corridor is not None:
        route = detour_obstacles(flyer, corridor, margin)
    if route is None:  # straight, or given start and goal with no route between them
        route = np.array([a, b])
    X[:, 0:3] = polyline_at(route, s[:, 0])
    X[:, 6:10] = quat_slerp(q0, qf, s[:, 0])
    goal = linear_constraint(
        horizon,
        euclidean_rows(np.concatenate([b, np.zeros(3)]), 13, 0),
        quaternion_rows(qf, 13, 6),
        euclidean_rows(np.zeros(3), 13, 10),
        name="goal state",
    )
    problem = Problem(
        free_flyer(),
        horizon,
        num_knots,
        x0,
        [goal],
        penalties=[collision_penalty(flyer, margin)],
        initial_guess=(X, np.zeros((num_knots - 1, 6))),
        instance=InstanceDescription(
            "spacecraft",
            seed,
            flyer.scene.name,
            x0.copy(),
            np.concatenate([b, np.zeros(3), qf, np.zeros(3)]),
            initialization,
        ),
        **problem_kwargs,
    )
    return problem, flyer
