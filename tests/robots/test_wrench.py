"""Wrench mode: a floating body driven by the spatial force on it, through the plant path, its
Jacobians against central differences, an analytic optimum, and the flyer's SDF in the ISS
module validated on the plant itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from escp_drake import Status, solve
from escp_drake.robots.plant_problem import plant_problem
from escp_drake.robots.plant_system import load_plant, torque_system
from escp_drake.sim.plant_validation import validate_on_plant

BOX = """<?xml version="1.0"?>
<sdf version="1.7"><model name="box"><link name="body">
  <inertial><mass>2.0</mass>
    <inertia><ixx>0.1</ixx><iyy>0.2</iyy><izz>0.3</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
  </inertial>
  <collision name="ball"><geometry><sphere><radius>0.1</radius></sphere></geometry></collision>
</link></model></sdf>
"""
FLYER = Path(__file__).resolve().parents[2] / "escp_drake" / "data" / "free_flyer.sdf"


@pytest.fixture()
def box(tmp_path: Path) -> str:
    path = tmp_path / "box.sdf"
    path.write_text(BOX)
    return str(path)


def test_the_wrench_systems_jacobians_are_its_derivatives(box: str) -> None:
    system = torque_system(load_plant(box), 5.0, wrench_body="body")
    rng = np.random.default_rng(2)
    for _ in range(3):
        q = rng.normal(size=4)
        X = np.concatenate([q / np.linalg.norm(q), rng.normal(size=3), rng.normal(size=6)])[None]
        U = rng.normal(size=(1, 6))
        A, B = system.batch_jacobian(X, U)
        eps = 1e-6
        f = lambda X, U: system.batch_dynamics(X, U)[0]
        A_fd = np.stack([(f(X + eps * e, U) - f(X - eps * e, U)) / (2 * eps) for e in np.eye(13)], axis=1)
        B_fd = np.stack([(f(X, U + eps * e) - f(X, U - eps * e)) / (2 * eps) for e in np.eye(6)], axis=1)
        np.testing.assert_allclose(A[0], A_fd, atol=1e-6)
        np.testing.assert_allclose(B[0], B_fd, atol=1e-6)


def test_a_free_translation_costs_the_analytic_optimum_and_replays_on_the_plant(box: str) -> None:
    """Rest to rest over d in T with no gravity: min integral |f|^2 is 12 m^2 d^2 / T^3."""
    model = load_plant(box, gravity=[0, 0, 0])
    m, d, T = 2.0, 1.0, 4.0
    q0, qf = np.r_[1.0, 0, 0, 0, 0, 0, 0], np.r_[1.0, 0, 0, 0, d, 0, 0]
    problem = plant_problem(model, "wrench", q0, qf, T, 40, bounds=5.0, wrench_body="body")
    result = solve(problem)
    assert result.status is Status.CONVERGED
    assert abs(result.cost / (12 * m**2 * d**2 / T**3) - 1.0) < 5e-3
    report = validate_on_plant(problem, result, model, "wrench", wrench_body="body")
    assert report.passed, report.failures
    # the replay is the plant's physics: under gravity the same forces leave the plan
    fallen = validate_on_plant(problem, result, load_plant(box), "wrench", wrench_body="body")
    assert not fallen.passed


def test_wrench_mode_errors_name_the_setting(box: str) -> None:
    model = load_plant(box, gravity=[0, 0, 0])
    q = np.r_[1.0, 0, 0, 0, 0, 0, 0]
    with pytest.raises(ValueError, match="wrench_body: wrench mode needs"):
        plant_problem(model, "wrench", q, q, 1.0, 10, bounds=1.0)
    with pytest.raises(ValueError, match="effort_bounds: wrench mode on 'body' needs bounds"):
        plant_problem(model, "wrench", q, q, 1.0, 10, wrench_body="body")
    with pytest.raises(ValueError, match="wrench_body = 'nothing': the plant has no such body"):
        plant_problem(model, "wrench", q, q, 1.0, 10, bounds=1.0, wrench_body="nothing")
    with pytest.raises(ValueError, match="is for mode 'wrench', not 'kinematic'"):
        plant_problem(model, "kinematic", q, q, 1.0, 10, bounds=1.0, wrench_body="body")
    with pytest.raises(ValueError, match="gravity must be 3 finite numbers"):
        load_plant(box, gravity=[0, 0])


@pytest.mark.slow
def test_the_flyers_sdf_crosses_the_iss_module_and_validates_on_the_plant() -> None:
    from escp_drake.benchmark.instances import make_instance
    from escp_drake.robots.spacecraft import ACCEL_MAX, INERTIA, MASS

    drawn = make_instance("spacecraft", 4).problem
    x0, xf = drawn.instance.start, drawn.instance.goal
    model = load_plant(str(FLYER), scene="iss_module", gravity=[0, 0, 0])
    plant = model.plant
    assert plant.GetBodyByName("flyer").default_mass() == MASS
    q0, qf = np.concatenate([x0[6:10], x0[:3]]), np.concatenate([xf[6:10], xf[:3]])
    # the box inside the flyer's force and torque balls
    b = np.r_[[INERTIA * np.deg2rad(50.0) / np.sqrt(3)] * 3, [MASS * ACCEL_MAX / np.sqrt(3)] * 3]
    problem = plant_problem(
        model, "wrench", q0, qf, drawn.horizon, drawn.num_knots, bounds=(-b, b), wrench_body="flyer", margin=0.05
    )
    result = solve(problem)
    assert result.status is Status.CONVERGED
    report = validate_on_plant(problem, result, model, "wrench", wrench_body="flyer")
    assert report.passed, report.failures
    assert report.min_signed_distance > 0.0
