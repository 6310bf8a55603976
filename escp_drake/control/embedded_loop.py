"""Pieces the closed loops around the embedded equations share (control/moving_discs.py, arm_loop.py).

- :class:`ConstantVelocityPrediction`: what moving-obstacle penalties know of their obstacles, the
  centres and velocities last measured, predicted at constant velocity over the knot times of the
  replan (t_k = t0 + k T / (K - 1), the same horizon on a coarser grid too);
- :func:`embedded_loop`: planner -> actuators of gain ``gain`` -> the embedded equations (the plant)
  -> planner, with an obstacle source wired to the planner's ``obstacles`` port, run by
  :meth:`EmbeddedLoop.run` with a callback at each sample time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..model.penalty import PenaltyBase


@dataclass
class ConstantVelocityPrediction:
    """Obstacles in ``dim`` dimensions seen at ``centres`` (n, dim) moving at ``velocities`` at time
    ``seen``, for a problem starting at ``t0`` over ``horizon``."""

    dim: int
    centres: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    velocities: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    seen: float = 0.0
    t0: float = 0.0
    horizon: float = 1.0

    def see(self, now: float, horizon: float, measurement: np.ndarray) -> None:
        """Each obstacle's (centre, velocity), flattened (2 dim n), measured at ``now``; the next
        problem starts at ``now`` over ``horizon``. The signature of EscpPlanner's on_replan."""
        m = np.asarray(measurement, dtype=float).reshape(-1, 2 * self.dim)
        self.centres, self.velocities = m[:, : self.dim].copy(), m[:, self.dim :].copy()
        self.seen = self.t0 = float(now)
        self.horizon = float(horizon)

    def knot_times(self, num_knots: int) -> np.ndarray:
        return self.t0 + np.linspace(0.0, self.horizon, num_knots)

    def centres_at(self, t: np.ndarray) -> np.ndarray:
        """Predicted centres (len(t), n, dim)."""
        return self.centres[None] + (np.asarray(t)[:, None, None] - self.seen) * self.velocities[None]


class PredictedObstaclePenalty(PenaltyBase):
    """What the moving-obstacle penalties share: a ``prediction`` (ConstantVelocityPrediction) that
    ``see`` updates before each replan, and a ``margin`` built into their rows."""

    prediction: ConstantVelocityPrediction
    margin: float

    @property
    def violation_slack(self) -> float:
        return float(self.margin)

    def see(self, now: float, horizon: float, measurement: np.ndarray) -> None:
        """The obstacles' (centre, velocity), flattened, measured at ``now`` (EscpPlanner's on_replan)."""
        self.prediction.see(now, horizon, measurement)


@dataclass
class EmbeddedLoop:
    diagram: object
    simulator: object
    context: object
    plant: object  # the EmbeddedDynamics standing in for the plant

    def state(self) -> np.ndarray:
        return self.plant.GetMyContextFromRoot(self.context).get_continuous_state_vector().CopyToVector()

    def run(self, end: float, sample: float, each: Callable[[float, np.ndarray], None]) -> np.ndarray:
        """Advance to ``end``, calling ``each(t, x)`` every ``sample`` seconds (t = 0 included); the final state."""
        for t in np.arange(0.0, end + 1e-9, sample):
            self.simulator.AdvanceTo(float(t))
            each(float(t), self.state())
        return self.state()


def embedded_loop(problem, planner, gain: float, obstacles) -> EmbeddedLoop:
    """The closed loop of the module's docstring, initialised at ``problem.x0``."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Gain

    from ..sim.simulation import EmbeddedDynamics

    builder = DiagramBuilder()
    plant = builder.AddSystem(EmbeddedDynamics(problem.system))
    actuators = builder.AddSystem(Gain(gain, problem.system.control_dim))
    source = builder.AddSystem(obstacles)
    builder.AddSystem(planner)
    builder.Connect(plant.get_output_port(0), planner.GetInputPort("state"))
    builder.Connect(source.get_output_port(0), planner.GetInputPort("obstacles"))
    builder.Connect(planner.GetOutputPort("control"), actuators.get_input_port())
    builder.Connect(actuators.get_output_port(), plant.get_input_port(0))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.GetMyMutableContextFromRoot(context).SetContinuousState(problem.x0)
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    return EmbeddedLoop(diagram, simulator, context, plant)
