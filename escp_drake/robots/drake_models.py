"""Examples with models that ship in Drake's wheel: swing-ups of the acrobot, the cart-pole and the pendulum.

Each is torque-driven (robots/plant_system.py), from the hanging rest position perturbed by the
seed (angles and rates uniform in +-0.1), to the upright one at rest, from a zero-control guess
(the state held at the start). The files declare infinite effort limits, so each example states
its own torque bound:

==========  =================================  =====================  =====  ====  ============
example     model (FindResourceOrThrow)         goal q                 T (s)  K     bound
==========  =================================  =====================  =====  ====  ============
acrobot     drake/examples/acrobot/Acrobot     (pi, 0) shoulder up    5      60    |tau| <= 15 N m (elbow)
cart-pole   drake/examples/multibody/cart_pole (0, pi) pole up        6      60    |f| <= 30 N (cart)
pendulum    drake/examples/pendulum/Pendulum   pi                     4      60    |tau| <= 3 N m
==========  =================================  =====================  =====  ====  ============

The two-stage Gauss step by default: a torque-driven plant replayed open loop drifts from a
second-order scheme's knots by far more than from a fourth-order one's.

Each problem states its goal tolerance, ``GOAL_TOLERANCE`` (0.05 rad, rad/s, m/s in the goal rows):
the upright is unstable, so an open-loop replay leaves it at a rate the discretisation's error
bound (sim/validation.py) does not capture; the validation then asks that the replay end within
the region a stabilising controller at the top takes over from, not merely near its own knots.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..model.instance import InstanceDescription
from ..model.problem import Problem
from .plant_problem import TORQUE_GOAL_TOLERANCE, plant_problem
from .plant_system import PlantModel, drake_model, load_plant


@dataclass(frozen=True)
class DrakeExample:
    path: str
    goal: tuple
    horizon: float
    knots: int
    bound: float


DRAKE_EXAMPLES = {
    "acrobot": DrakeExample("drake/examples/acrobot/Acrobot.urdf", (np.pi, 0.0), 5.0, 60, 15.0),
    "cart-pole": DrakeExample("drake/examples/multibody/cart_pole/cart_pole.sdf", (0.0, np.pi), 6.0, 60, 30.0),
    "pendulum": DrakeExample("drake/examples/pendulum/Pendulum.urdf", (np.pi,), 4.0, 60, 3.0),
}

GOAL_TOLERANCE = TORQUE_GOAL_TOLERANCE

_MODELS: dict = {}


def example_model(name: str) -> PlantModel:
    """The example's plant, loaded once per process."""
    if name not in DRAKE_EXAMPLES:
        raise ValueError(f"example {name!r} is not one of {tuple(DRAKE_EXAMPLES)}")
    if name not in _MODELS:
        _MODELS[name] = load_plant(drake_model(DRAKE_EXAMPLES[name].path))
    return _MODELS[name]


def example_problem(
    name: str,
    seed: int = 0,
    goal_q: Optional[np.ndarray] = None,
    horizon: Optional[float] = None,
    num_knots: Optional[int] = None,
    bound: Optional[float] = None,
    discretization: str = "gauss2",
) -> tuple[Problem, PlantModel]:
    """The swing-up of ``name`` (the module's table), seeded; any of its settings may be changed.
    ``problem.instance`` holds the start and the goal as (q, v) in the plant's coordinates."""
    ex = DRAKE_EXAMPLES.get(name)
    model = example_model(name)
    emb = model.embedding
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-0.1, 0.1, emb.num_positions)
    v0 = rng.uniform(-0.1, 0.1, emb.num_velocities)
    K = num_knots or ex.knots
    q_goal = np.asarray(goal_q if goal_q is not None else ex.goal, dtype=float)
    x0 = np.concatenate([emb.embed(q0[None])[0], v0])
    guess = (np.repeat(x0[None], K, axis=0), np.zeros((K - 1, model.plant.num_actuators())))
    problem = plant_problem(
        model,
        "torque",
        q0,
        q_goal,
        horizon or ex.horizon,
        K,
        start_v=v0,
        bounds=bound or ex.bound,
        initial_guess=guess,
        discretization=discretization,
    )
    drawn = InstanceDescription(
        name, seed, "", np.concatenate([q0, v0]), np.concatenate([q_goal, np.zeros(emb.num_velocities)]), "zero-control"
    )
    return dataclasses.replace(problem, instance=drawn, goal_tolerance=GOAL_TOLERANCE), model
