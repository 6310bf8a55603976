"""The arm in closed loop with an obstacle moving across its path.

:class:`MovingSpherePenalty` keeps the arm's collision spheres (panda_spheres.sdf: one or two
spheres per link) clear of a moving ball predicted at constant velocity from its last measurement,
at the replan's knot times: rows r_ball + r_s + margin - |p_s(q) - c(t_k)| <= 0 for the ``num_rows``
nearest spheres at each knot, with dg/dx = -n' J_s(q) dq/dx (J_s the sphere centre's translational
Jacobian, n the unit direction from the ball). Its rows are at the knots only, as in
control/moving_discs.py.

:func:`arm_closed_loop`: arm_problem's instance (its shelves and posts penalised as before) with a
ball of radius 8 cm that crosses the first plan's hand path at the plan's mid-time at 5 cm/s; the arm
(the embedded kinematics, its joint speeds 5 % slower than commanded) replans every second.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem

from .embedded_loop import ConstantVelocityPrediction, PredictedObstaclePenalty, embedded_loop


class ArmSpheres:
    """The arm's collision spheres: (body frame, centre in the body, radius), with their world centres."""

    def __init__(self, arm):
        from pydrake.multibody.tree import BodyIndex

        self.plant = arm.collision.plant
        self.context = self.plant.CreateDefaultContext()
        inspector = arm.collision.query().inspector()
        self.spheres = []
        for i in range(self.plant.num_bodies()):
            body = self.plant.get_body(BodyIndex(i))
            for g in self.plant.GetCollisionGeometriesForBody(body):
                shape = inspector.GetShape(g)
                if type(shape).__name__ == "Sphere" and body.index() != self.plant.world_body().index():
                    self.spheres.append((body, inspector.GetPoseInFrame(g).translation(), float(shape.radius())))
        self.radii = np.array([s[2] for s in self.spheres])

    def centres(self, q: np.ndarray) -> np.ndarray:
        """World centres (S, 3) at positions q."""
        self.plant.SetPositions(self.context, q)
        out = np.empty((len(self.spheres), 3))
        for i, (body, p, _) in enumerate(self.spheres):
            X = self.plant.EvalBodyPoseInWorld(self.context, body)
            out[i] = X.rotation().matrix() @ p + X.translation()
        return out

    def jacobian(self, i: int) -> np.ndarray:
        """d centre_i / dq (3, nq) at the positions last set by ``centres``."""
        body, p, _ = self.spheres[i]
        world = self.plant.world_frame()
        return self.plant.CalcJacobianTranslationalVelocity(
            self.context, JacobianWrtVariable.kQDot, body.body_frame(), p, world, world
        )


@dataclass
class MovingSpherePenalty(PredictedObstaclePenalty):
    arm_spheres: ArmSpheres
    positions: object  # X -> q
    positions_jacobian: object  # X -> dq/dx
    radius: float = 0.08
    margin: float = 0.02
    cutoff: float = 0.15
    num_rows: int = 3
    name: str = "moving ball"
    prediction: ConstantVelocityPrediction = field(default_factory=lambda: ConstantVelocityPrediction(3))

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        K, N = X.shape
        balls = self.prediction.centres_at(self.prediction.knot_times(K))[:, 0]  # (K, 3)
        Q, dQ = self.positions(X), self.positions_jacobian(X)
        G = np.full((K, self.num_rows), -self.cutoff)
        J = np.zeros((K, self.num_rows, N))
        s = self.arm_spheres
        for k in range(K):
            d = s.centres(Q[k]) - balls[k]
            dist = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
            g = self.radius + s.radii + self.margin - dist
            for row, i in enumerate(np.argsort(-g)[: self.num_rows]):
                if g[i] < -self.cutoff:
                    break
                G[k, row] = g[i]
                J[k, row] = -(d[i] / dist[i]) @ s.jacobian(i) @ dQ[k]
        return G, J


class BallMotion(LeafSystem):
    """The ball's true motion c(t) = c0 + v t (a straight line at constant speed); output (c, c')."""

    def __init__(self, c0, v):
        super().__init__()
        self.c0, self.v = np.asarray(c0, dtype=float), np.asarray(v, dtype=float)
        self.DeclareVectorOutputPort("ball", BasicVector(6), self._calc)

    def state_at(self, t: float) -> np.ndarray:
        return np.concatenate([self.c0 + self.v * t, self.v])

    def _calc(self, context, output) -> None:
        output.SetFromVector(self.state_at(context.get_time()))


@dataclass
class ArmLoopReport:
    reached: bool
    goal_error: float  # max |q - q_goal| at the end (rad)
    min_clearance: float  # min over the samples of the ball's distance to the arm's spheres
    min_scene_distance: float  # min signed distance to the scene along the samples
    statistics: dict
    wall_time: float

    @property
    def success(self) -> bool:
        return self.reached and self.min_clearance >= 0.0 and self.min_scene_distance >= 0.0


def arm_closed_loop(
    seed: int = 0,
    closed: bool = True,
    period: float = 1.0,
    budget: float = 0.8,
    gain: float = 0.95,
    settle: float = 3.0,
    sample: float = 0.1,
) -> ArmLoopReport:
    """Instance ``seed`` of the arm with a ball crossing its first plan's hand path (the module's docstring)."""
    from ..model.manifolds import torus_angles
    from ..robots.arm import angles_jacobian, arm_problem
    from ..scp.escp_solver import solve
    from .planner import EscpPlanner, replan_parameters, replan_statistics

    start = time.perf_counter()
    problem, arm = arm_problem(seed=seed)
    spheres = ArmSpheres(arm)
    first = solve(problem)
    rng = np.random.default_rng([seed, 22])
    k_mid = problem.num_knots // 2
    t_mid = float(problem.times[k_mid])
    hand = spheres.centres(torus_angles(first.states[k_mid]))[-1]  # the last link's sphere
    direction = rng.standard_normal(3)
    direction /= np.linalg.norm(direction)
    v = 0.05 * direction
    ball = BallMotion(hand - v * t_mid, v)
    penalty = MovingSpherePenalty(spheres, torus_angles, angles_jacobian)
    penalty.see(0.0, problem.horizon, ball.state_at(0.0))
    problem = dataclasses.replace(
        problem, penalties=list(problem.penalties) + [penalty], initial_guess=(first.states, first.controls)
    )

    planner = EscpPlanner(
        problem,
        14,
        lambda s: s,
        period if closed else 100.0 * problem.horizon,
        min_horizon=2.0,
        budget=budget,
        params=replan_parameters(),
        obstacle_size=6,
        on_replan=penalty.see,
    )
    loop = embedded_loop(problem, planner, gain, ball)
    clear, scene = [], []

    def check(t: float, x: np.ndarray) -> None:
        q = torus_angles(x)
        d = np.linalg.norm(spheres.centres(q) - ball.state_at(t)[0:3], axis=1) - spheres.radii - penalty.radius
        clear.append(float(d.min()))
        scene.append(arm.collision.min_distance(q, cutoff=0.3))

    q = torus_angles(loop.run(problem.horizon + settle, sample, check))
    wrapped = np.angle(np.exp(1j * (q - problem.instance.goal)))
    goal_error = float(np.max(np.abs(wrapped)))
    return ArmLoopReport(
        bool(goal_error <= 0.02),
        goal_error,
        float(min(clear)),
        float(min(scene)),
        replan_statistics(planner.records(loop.context)),
        time.perf_counter() - start,
    )
