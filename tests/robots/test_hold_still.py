"""Holding still where the plant rests is already the answer: 0 iterations, on Drake's pendulum and
acrobot and on a 3-joint arm read from a model file; a hold that is not stationary still iterates."""

import numpy as np
import pytest

from escp_drake import Status, solve
from escp_drake.robots.drake_models import example_model
from escp_drake.robots.plant_problem import plant_problem
from escp_drake.robots.plant_system import load_plant

LINK = """
  <link name="link{i}">
    <inertial><origin xyz="0 0 {c}"/><mass value="{mass}"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"/></inertial>
    <collision><origin xyz="0 0 {c}"/><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
  <joint name="joint{i}" type="revolute">
    <parent link="{parent}"/><child link="link{i}"/><origin xyz="0 0 {offset}"/><axis xyz="{axis}"/>
    <limit lower="-2.9" upper="2.9" effort="20" velocity="3"/>
  </joint>
  <transmission type="SimpleTransmission" name="t{i}">
    <actuator name="motor{i}"/><joint name="joint{i}"/><mechanicalReduction>1</mechanicalReduction>
  </transmission>"""


def three_joint_arm(tmp_path, axis: str):
    """A 3-joint serial arm hanging down from a fixed base (links along -z), every joint about ``axis``."""
    body = ['<?xml version="1.0"?>\n<robot name="arm3">\n  <link name="world"/>\n  <link name="base"/>']
    for i in range(3):
        body.append(
            LINK.format(
                i=i,
                parent="base" if i == 0 else f"link{i - 1}",
                c=-0.15,
                mass=1.0 - 0.2 * i,
                offset=0 if i == 0 else -0.3,
                axis=axis,
            )
        )
    body.append('  <joint name="weld" type="fixed"><parent link="world"/><child link="base"/></joint>\n</robot>\n')
    path = tmp_path / f"arm3_{axis.replace(' ', '')}.urdf"
    path.write_text("\n".join(body))
    return load_plant(str(path))


def _hold(model, q, knots=30, horizon=2.0, discretization="gauss2"):
    problem = plant_problem(model, "torque", q, q, horizon, knots, bounds=10.0, discretization=discretization)
    return problem, solve(problem)


@pytest.mark.parametrize("discretization", ["midpoint", "gauss2"])
@pytest.mark.parametrize("name, q", [("pendulum", [0.0]), ("acrobot", [0.0, 0.0]), ("acrobot", [np.pi, 0.0])])
def test_holding_still_at_rest_takes_no_iteration(name, q, discretization):
    problem, result = _hold(example_model(name), q, discretization=discretization)
    assert result.status is Status.CONVERGED, result.message
    assert result.iterations == 0
    assert "already a KKT point" in result.message
    assert result.dynamics_error < 1e-10
    assert np.allclose(result.states, problem.x0, atol=1e-12)


@pytest.mark.parametrize("axis, q", [("0 0 1", [0.4, -0.7, 1.1]), ("0 1 0", [0.0, 0.0, 0.0])])
def test_a_three_joint_arm_from_a_model_file_holds_still_in_no_iteration(tmp_path, axis, q):
    # joints about the vertical: every configuration is an equilibrium; about a horizontal axis: hanging down
    model = three_joint_arm(tmp_path, axis)
    assert model.plant.num_actuators() == 3
    problem, result = _hold(model, q)
    assert result.status is Status.CONVERGED, result.message
    assert result.iterations == 0
    assert np.allclose(result.controls, 0.0, atol=1e-12)


def test_a_hold_against_gravity_is_not_stationary_and_iterates(tmp_path):
    # held out sideways, the arm's gravity torques are not a minimum of the control energy: the
    # test must not call that guess an answer, and the SCP finds a cheaper motion back to the start
    model = three_joint_arm(tmp_path, "0 1 0")
    problem, result = _hold(model, [0.5, 0.3, -0.2])
    X, U = problem.default_guess()
    assert result.iterations > 0
    assert result.status is Status.CONVERGED, result.message
    assert result.cost < float(np.einsum("k,km,km->", problem.steps, U, U))
