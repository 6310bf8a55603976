"""A moving disc for the unicycle: a penalty that predicts it, and the unicycle's closed loop around it.

:class:`MovingDiscsPenalty` has the rows r_i + margin - |p(t_k) - c_i(t_k)| <= 0 at the knot times of
the current replan (t_k = t0 + k T / (K - 1), the same horizon on a coarser grid), with each disc
predicted at constant velocity from its last measurement: c_i(t) = c_i + v_i (t - t_seen). Its rows
are at the knots only: a disc that moves needs the times of the chord's states, which the rows
between the knots do not carry; the Simulator's samples check the path between them.

:func:`unicycle_closed_loop`: the unicycle (systems/unicycle.py) driven by EscpPlanner towards a
goal pose while a disc crosses its way on a path that bends (so the constant-velocity prediction is
wrong by a little), the car's actuators 5 % weaker than the planner's model.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from .embedded_loop import ConstantVelocityPrediction, PredictedObstaclePenalty, embedded_loop


@dataclass
class MovingDiscsPenalty(PredictedObstaclePenalty):
    """Discs (``radii``) predicted at constant velocity from their last measurement (``see``, before
    each replan)."""

    radii: np.ndarray
    margin: float = 0.05
    name: str = "moving discs"
    prediction: ConstantVelocityPrediction = field(default_factory=lambda: ConstantVelocityPrediction(2))

    def __post_init__(self) -> None:
        self.radii = np.asarray(self.radii, dtype=float).reshape(-1)

    @property
    def num_rows(self) -> int:
        return int(self.radii.size)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        K, N = X.shape
        d = X[:, None, 0:2] - self.prediction.centres_at(self.prediction.knot_times(K))  # (K, n, 2)
        dist = np.maximum(np.linalg.norm(d, axis=2), 1e-12)
        G = self.radii[None] + self.margin - dist
        J = np.zeros((K, self.num_rows, N))
        J[:, :, 0:2] = -d / dist[:, :, None]
        return G, J


class DiscMotion(LeafSystem):
    """The disc's true motion: c(t) = c0 + v t + a sin(w t) n (n normal to v); output (c, c')."""

    def __init__(self, c0, v, bend: float, omega: float):
        super().__init__()
        self.c0, self.v = np.asarray(c0, dtype=float), np.asarray(v, dtype=float)
        self.n = np.array([-self.v[1], self.v[0]]) / max(np.linalg.norm(self.v), 1e-12)
        self.bend, self.omega = bend, omega
        self.DeclareVectorOutputPort("disc", BasicVector(4), self._calc)

    def state_at(self, t: float) -> np.ndarray:
        c = self.c0 + self.v * t + self.bend * np.sin(self.omega * t) * self.n
        cd = self.v + self.bend * self.omega * np.cos(self.omega * t) * self.n
        return np.concatenate([c, cd])

    def _calc(self, context, output) -> None:
        output.SetFromVector(self.state_at(context.get_time()))


@dataclass
class UnicycleLoopReport:
    reached: bool
    position_error: float
    heading_error: float
    min_clearance: float  # min over the samples of |p - c(t)| - r
    statistics: dict
    wall_time: float

    @property
    def success(self) -> bool:
        return self.reached and self.min_clearance >= 0.0


def unicycle_closed_loop(
    seed: int = 0,
    closed: bool = True,
    period: float = 0.5,
    budget: float = 0.3,
    gain: float = 0.95,
    settle: float = 4.0,
    sample: float = 0.05,
) -> UnicycleLoopReport:
    """From (0, 0, 0) to a goal pose 6 m ahead (lateral offset and heading drawn from ``seed``) in
    12 s, while a disc of radius 0.5 m crosses the straight line at 0.3-0.5 m/s from one side,
    bending by 0.3 m; replans every ``period`` (the planner sees the disc's centre and velocity)."""
    from ..systems.unicycle import pose, unicycle_problem
    from .planner import EscpPlanner, replan_parameters, replan_statistics

    start = time.perf_counter()
    rng = np.random.default_rng([seed, 21])
    goal = pose(6.0, rng.uniform(-1.0, 1.0), rng.uniform(-0.5, 0.5))
    side = rng.choice([-1.0, 1.0])
    speed = rng.uniform(0.3, 0.5)
    meet = rng.uniform(4.0, 7.0)  # the disc crosses the line y = 0 at about this time, near x = 3
    c0 = np.array([rng.uniform(2.5, 3.5), -side * speed * meet])
    radius = 0.5
    penalty = MovingDiscsPenalty(np.array([radius]))
    problem = dataclasses.replace(unicycle_problem(pose(0.0, 0.0, 0.0), goal), penalties=[penalty])
    motion = DiscMotion(c0, np.array([0.0, side * speed]), 0.3, 0.5)
    penalty.see(0.0, problem.horizon, motion.state_at(0.0))

    planner = EscpPlanner(
        problem,
        4,
        lambda s: s,
        period if closed else 100.0 * problem.horizon,
        min_horizon=1.0,
        budget=budget,
        params=replan_parameters(),
        obstacle_size=4,
        on_replan=penalty.see,
    )
    loop = embedded_loop(problem, planner, gain, motion)
    clear = []
    x = loop.run(
        problem.horizon + settle,
        sample,
        lambda t, x: clear.append(float(np.linalg.norm(x[0:2] - motion.state_at(t)[0:2]) - radius)),
    )
    position_error = float(np.linalg.norm(x[0:2] - goal[0:2]))
    heading_error = float(abs(np.arctan2(x[3], x[2]) - np.arctan2(goal[3], goal[2])))
    heading_error = min(heading_error, 2 * np.pi - heading_error)
    reached = bool(position_error <= 0.05 and heading_error <= np.deg2rad(3.0))
    return UnicycleLoopReport(
        reached,
        position_error,
        heading_error,
        float(min(clear)),
        replan_statistics(planner.records(loop.context)),
        time.perf_counter() - start,
    )
