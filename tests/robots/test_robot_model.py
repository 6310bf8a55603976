"""Every robot model of the package keeps the RobotModel contract, and draws its instances."""

import numpy as np
import pytest

from escp_drake.benchmark.instances import make_instance
from escp_drake.robots.robot_model import RobotModel


@pytest.mark.parametrize("robot", ["manipulator", "spacecraft", "unicycle", "pendulum"])
def test_each_robot_is_a_robot_model_whose_positions_the_plant_takes(robot):
    instance = make_instance(robot, 0)
    model = instance.robot
    assert isinstance(model, RobotModel), type(model).__name__
    X, _ = instance.problem.default_guess()
    Q = model.positions(X)
    plant = model.collision.plant
    assert Q.shape == (X.shape[0], plant.num_positions()) and np.isfinite(Q).all()
    plant.SetPositions(model.collision.plant_context, Q[0])  # the plant takes them as they are
