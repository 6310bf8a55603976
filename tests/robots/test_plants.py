"""Drake's shipped models planned through the generic plant path and validated on the plant itself."""

import numpy as np
import pytest

from escp_drake import solve
from escp_drake.robots.plant_problem import plant_problem
from escp_drake.robots.plant_system import drake_model, load_plant
from escp_drake.sim.plant_validation import validate_on_plant

MODELS = {
    "acrobot": "drake/examples/acrobot/Acrobot.urdf",
    "cart-pole": "drake/examples/multibody/cart_pole/cart_pole.sdf",
    "pendulum": "drake/examples/pendulum/Pendulum.urdf",
}


@pytest.mark.parametrize(
    "name, mode, goal, bound",
    [
        ("pendulum", "torque", [1.2], 5.0),
        ("cart-pole", "torque", [0.5, 0.5], 20.0),
        ("acrobot", "kinematic", [1.0, -0.5], 2.0),
    ],
)
def test_a_plant_from_a_model_file_is_planned_and_the_plant_agrees(name, mode, goal, bound):
    model = load_plant(drake_model(MODELS[name]))
    q0 = np.random.default_rng(0).uniform(-0.1, 0.1, model.embedding.num_positions)
    problem = plant_problem(model, mode, q0, goal, 3.0, 40, bounds=bound, discretization="gauss2")
    result = solve(problem)
    assert result.converged, result.message
    assert result.manifold_error < 1e-12 and result.dynamics_error < 1e-10
    assert np.max(np.abs(result.controls)) <= bound + 1e-7
    report = validate_on_plant(problem, result, model, mode)
    assert report.passed, report.failures
    # the plant itself, integrated at 1e-11, lands on the plan: the Gauss step's error, not the tolerance's
    assert report.knot_deviation < 5e-3 and report.goal_error < 5e-3
    q_end = model.embedding.positions(report.trajectory.knot_states[-1:, : model.embedding.position_dim])[0]
    assert np.allclose(q_end, goal, atol=5e-3)


@pytest.mark.slow
def test_the_arm_through_the_generic_plant_path_gives_arm_pys_answers():
    """panda_spheres.sdf loaded and posed by the generic builder alone, against arm_problem's instance."""
    from escp_drake.robots.arm import PANDA_SDF, arm_problem

    reference, arm = arm_problem(seed=3)
    model = load_plant(str(PANDA_SDF), scene=arm.scene)
    a, b = reference.instance.start, reference.instance.goal
    generic = plant_problem(
        model,
        "kinematic",
        a,
        b,
        reference.horizon,
        reference.num_knots,
        initial_guess=reference.initial_guess,
        goal_rows="tangent",
        discretization=reference.discretization,
    )
    assert generic.system.state_dim == 14 and [type(p).__name__ for p in generic.penalties] == [
        type(p).__name__ for p in reference.penalties
    ]
    r_ref, r_gen = solve(reference), solve(generic)
    assert r_ref.converged and r_gen.converged
    assert r_gen.iterations == r_ref.iterations and r_gen.finished_by == r_ref.finished_by
    assert abs(r_gen.cost - r_ref.cost) <= 1e-8 * r_ref.cost


@pytest.mark.slow
def test_a_task_space_goal_puts_the_hand_where_asked():
    """The Panda's last link to a position (from a sampled reachable configuration), with no joint
    goal: at T its frame is there, and the plant agrees."""
    from escp_drake.robots.arm import PANDA_SDF, arm_problem
    from escp_drake.robots.task_space import frame_constraint

    reference, arm = arm_problem(seed=5)
    model = load_plant(str(PANDA_SDF), scene=arm.scene)
    plant = model.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, reference.instance.goal)
    hand = plant.GetFrameByName("panda_link7")
    target = plant.CalcRelativeTransform(ctx, plant.world_frame(), hand)
    for rotation in (None, target.rotation()):
        goal = frame_constraint(model, "panda_link7", reference.horizon, target.translation(), rotation)
        problem = plant_problem(
            model,
            "kinematic",
            reference.instance.start,
            None,
            reference.horizon,
            reference.num_knots,
            initial_guess=reference.initial_guess,
            discretization="gauss2",
            constraints=[goal],
        )
        result = solve(problem)
        assert result.converged, result.message
        plant.SetPositions(ctx, model.embedding.positions(result.states[-1:])[0])
        reached = plant.CalcRelativeTransform(ctx, plant.world_frame(), hand)
        assert np.linalg.norm(reached.translation() - target.translation()) < 1e-8
        if rotation is not None:
            assert np.abs(reached.rotation().matrix() - target.rotation().matrix()).max() < 1e-8
        assert validate_on_plant(problem, result, model, "kinematic").passed


@pytest.mark.slow
def test_a_third_party_arm_with_mesh_collisions_is_planned_and_validated(tmp_path):
    """The UR5 of example-robot-data (the optional extra '.[robots]'): STL meshes converted, self
    collisions between its convex hulls kept at 5 mm, validated on the plant."""
    from escp_drake.robots.third_party import example_robot_data_folder, load_example_robot

    try:
        example_robot_data_folder()
    except ValueError:
        pytest.skip("example-robot-data is not installed (pip install -e '.[robots]')")
    model = load_example_robot("robots/ur_description/urdf/ur5_joint_limited_robot.urdf", tmp_path)
    assert [b.kind for b in model.embedding.blocks] == ["revolute"] * 6
    start, goal = [0, -1.2, 1.5, -1.8, -1.57, 0], [1.2, -1.0, 1.2, -1.5, -1.57, 0.5]
    with pytest.raises(ValueError, match=r"start_q .* within the margin: .* are 0\.01\d+ m apart, less than"):
        plant_problem(model, "kinematic", start, goal, 5.0, 50)  # its meshes are 14 mm apart: inside 2 cm
    problem = plant_problem(model, "kinematic", start, goal, 5.0, 50, margin=0.005, discretization="gauss2")
    result = solve(problem)
    assert result.converged and result.manifold_error < 1e-12
    report = validate_on_plant(problem, result, model, "kinematic")
    assert report.passed and report.min_signed_distance >= 0.005 - 1e-6
