"""Plants from model files: the embedding per joint type, the torque-mode dynamics against Drake's own,
and Jacobians against autodiff and differences."""

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from escp_drake.robots.plant_problem import joint_goal, joint_limit_penalty
from escp_drake.robots.plant_system import drake_model, kinematic_system, load_plant, torque_system

ACROBOT = "drake/examples/acrobot/Acrobot.urdf"
CART_POLE = "drake/examples/multibody/cart_pole/cart_pole.sdf"
PENDULUM = "drake/examples/pendulum/Pendulum.urdf"

FLYER = """<?xml version="1.0"?>
<sdf version="1.7">
  <model name="flyer">
    <link name="body">
      <inertial><mass>9.6</mass>
        <inertia><ixx>0.15</ixx><iyy>0.14</iyy><izz>0.16</izz><ixy>0.01</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <collision name="c"><geometry><sphere><radius>0.2</radius></sphere></geometry></collision>
    </link>
  </model>
</sdf>
"""

RAIL = """<?xml version="1.0"?>
<sdf version="1.9">
  <model name="puck">
    <link name="puck">
      <inertial><mass>1.0</mass><inertia><ixx>0.1</ixx><iyy>0.1</iyy><izz>0.1</izz></inertia></inertial>
    </link>
    <link name="slider">
      <pose>0 0 0.1 0 0 0</pose>
      <inertial><mass>0.5</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz></inertia></inertial>
    </link>
    <joint name="base" type="revolute">
      <parent>world</parent><child>puck</child>
      <axis><xyz>0 0 1</xyz><limit><lower>-1</lower><upper>2</upper></limit></axis>
    </joint>
    <joint name="rail" type="prismatic">
      <parent>puck</parent><child>slider</child>
      <axis><xyz>1 0 0</xyz><limit><lower>-0.5</lower><upper>0.5</upper></limit></axis>
    </joint>
  </model>
</sdf>
"""


PUCK = """<?xml version="1.0"?>
<robot name="puck">
  <link name="puck">
    <inertial><mass value="1.0"/><inertia ixx="0.1" iyy="0.1" izz="0.2" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="ground" type="planar">
    <parent link="world"/><child link="puck"/><axis xyz="0 0 1"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("models")
    (folder / "flyer.sdf").write_text(FLYER)
    (folder / "rail.sdf").write_text(RAIL)
    (folder / "puck.urdf").write_text(PUCK)
    return {
        "acrobot": load_plant(drake_model(ACROBOT)),
        "cart-pole": load_plant(drake_model(CART_POLE)),
        "pendulum": load_plant(drake_model(PENDULUM)),
        "flyer": load_plant(str(folder / "flyer.sdf")),
        "rail": load_plant(str(folder / "rail.sdf")),
        "puck": load_plant(str(folder / "puck.urdf")),
    }


def _random_positions(model, rng, k=6):
    Q = rng.uniform(-2.5, 2.5, (k, model.embedding.num_positions))
    for b in model.embedding.blocks:
        if b.kind == "quaternion_floating":
            q = Q[:, b.q_start : b.q_start + 4]
            Q[:, b.q_start : b.q_start + 4] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return Q


@pytest.mark.parametrize("name", ["acrobot", "cart-pole", "pendulum", "flyer", "rail", "puck"])
def test_the_embedding_round_trips_and_its_jacobians_are_exact(models, name):
    model = models[name]
    emb = model.embedding
    rng = np.random.default_rng(3)
    Q = _random_positions(model, rng)
    X = emb.embed(Q)
    assert np.abs(emb.manifold_residual(X)).max() < 1e-15
    assert np.allclose(emb.positions(X), Q, atol=1e-14)
    # dq/dx against central differences, off the manifold too (the extension's gradient)
    Xo = X * 1.05 + 0.01
    D = emb.positions_jacobian(Xo)
    eps = 1e-6
    for j in range(emb.position_dim):
        e = np.zeros(emb.position_dim)
        e[j] = eps
        fd = (emb.positions(Xo + e) - emb.positions(Xo - e)) / (2 * eps)
        assert np.abs(fd - D[:, :, j]).max() < 1e-8
    # x' = G(x) v is the derivative of the embedding along q' = N(q) v, with Drake's own N(q)
    V = rng.standard_normal((Q.shape[0], emb.num_velocities))
    ctx = model.plant.CreateDefaultContext()
    for k in range(Q.shape[0]):
        model.plant.SetPositions(ctx, Q[k])
        qdot = model.plant.MapVelocityToQDot(ctx, V[k])
        h = 1e-6
        fd = (emb.embed(Q[k] + h * qdot) - emb.embed(Q[k] - h * qdot))[0] / (2 * h)
        assert np.abs(fd - emb.rate(X[k : k + 1], V[k : k + 1])[0]).max() < 1e-8


def _standalone(path):
    """The same model in a plant without SceneGraph, whose CalcTimeDerivatives needs no query port."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(path)
    plant.Finalize()
    return plant


@pytest.mark.parametrize("name, path", [("acrobot", ACROBOT), ("cart-pole", CART_POLE), ("pendulum", PENDULUM)])
def test_torque_mode_f_is_the_plants_own_dynamics(models, name, path):
    model = models[name]
    plant = _standalone(drake_model(path))
    system = torque_system(model, effort_bounds=5.0)
    rng = np.random.default_rng(5)
    Q = _random_positions(model, rng)
    V = rng.standard_normal((Q.shape[0], plant.num_velocities()))
    U = rng.uniform(-5, 5, (Q.shape[0], plant.num_actuators()))
    F = system.f(np.concatenate([model.embedding.embed(Q), V], axis=1), U)
    ctx = plant.CreateDefaultContext()
    for k in range(Q.shape[0]):
        plant.SetPositions(ctx, Q[k])
        plant.SetVelocities(ctx, V[k])
        plant.get_actuation_input_port().FixValue(ctx, U[k])
        vdot = plant.EvalTimeDerivatives(ctx).CopyToVector()[plant.num_positions() :]
        assert np.abs(F[k, model.embedding.position_dim :] - vdot).max() < 1e-12


@pytest.mark.parametrize("name", ["acrobot", "cart-pole", "flyer", "rail", "puck"])
@pytest.mark.parametrize("mode", ["kinematic", "torque"])
def test_jacobians_match_autodiff_and_central_differences(models, name, mode):
    model = models[name]
    if mode == "torque" and model.plant.num_actuators() == 0:
        with pytest.raises(ValueError, match="has no actuators"):
            torque_system(model, effort_bounds=1.0)
        return
    system = kinematic_system(model, 1.0) if mode == "kinematic" else torque_system(model, 5.0)
    rng = np.random.default_rng(7)
    Q = _random_positions(model, rng, 4)
    X = model.embedding.embed(Q) * 1.02  # off the manifold: the extension is differentiated too
    if mode == "torque":
        X = np.concatenate([X, rng.standard_normal((4, model.embedding.num_velocities))], axis=1)
    U = rng.uniform(-1, 1, (4, system.control_dim))
    assert system.jacobian_mismatch(X, U) < 1e-10
    F, A, B = system.f_and_jacobians(X, U)
    eps = 1e-6
    for j in range(system.state_dim):
        e = np.zeros(system.state_dim)
        e[j] = eps
        fd = (system.f(X + e, U) - system.f(X - e, U)) / (2 * eps)
        assert np.abs(fd - A[:, :, j]).max() < 1e-6 * max(1.0, np.abs(A).max())
    for j in range(system.control_dim):
        e = np.zeros(system.control_dim)
        e[j] = eps
        fd = (system.f(X, U + e) - system.f(X, U - e)) / (2 * eps)
        assert np.abs(fd - B[:, :, j]).max() < 1e-6 * max(1.0, np.abs(B).max())


def test_limits_and_goals_are_rows_on_the_embedding(models):
    model = models["rail"]
    N = model.embedding.position_dim
    limits = joint_limit_penalty(model, N)
    # revolute [-1, 2]: the row is <= 0 exactly inside; prismatic [-0.5, 0.5]: two rows
    inside, outside = np.array([[1.5, 0.4]]), np.array([[2.2, -0.6]])
    g_in = limits.evaluate(model.embedding.embed(inside))[0]
    g_out = limits.evaluate(model.embedding.embed(outside))[0]
    assert limits.num_rows == 3 and g_in.max() < 0 and (g_out > 0).sum() == 2
    goal = joint_goal(model, [1.0, 0.2], N, 1.0)
    assert np.abs(goal.value(model.embedding.embed(np.array([[1.0, 0.2]]))[0])).max() < 1e-15
    # the wrapped angle tells the goal from its antipode, where the tangent row is zero too
    assert abs(goal.value(model.embedding.embed(np.array([[1.0 + np.pi, 0.2]]))[0])[0]) > 3.0
    tangent = joint_goal(model, [1.0, 0.2], N, 1.0, goal_rows="tangent")
    assert abs(tangent.value(model.embedding.embed(np.array([[1.0 + np.pi, 0.2]]))[0])[0]) < 1e-15


def test_kinds_of_joints_get_their_embeddings(models):
    kinds = {name: [b.kind for b in m.embedding.blocks] for name, m in models.items()}
    assert kinds["acrobot"] == ["revolute", "revolute"] and models["acrobot"].embedding.position_dim == 4
    assert kinds["cart-pole"] == ["prismatic", "revolute"] and models["cart-pole"].embedding.position_dim == 3
    assert kinds["flyer"] == ["quaternion_floating"] and models["flyer"].embedding.position_dim == 7
    assert kinds["puck"] == ["planar"] and models["puck"].embedding.position_dim == 4


def test_bad_models_and_bounds_are_refused_by_name(models, tmp_path):
    with pytest.raises(ValueError, match="is not a file"):
        load_plant(str(tmp_path / "nowhere.urdf"))
    with pytest.raises(ValueError, match=r"effort_bounds\[0\] \(elbow\)"):
        torque_system(models["acrobot"])  # the file declares an infinite effort limit
    with pytest.raises(ValueError, match=r"velocity_bounds\[0\]"):
        kinematic_system(models["acrobot"])
    with pytest.raises(ValueError, match="package path"):
        load_plant(drake_model(ACROBOT), package_paths={"x": str(tmp_path / "none")})


def _tetrahedron_model(folder):
    import struct

    V = [(0, 0, 0), (0.1, 0, 0), (0, 0.1, 0), (0, 0, 0.1)]
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    with open(folder / "tet.stl", "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(faces)))
        for tri in faces:
            f.write(struct.pack("<3f", 0, 0, 0))
            for i in tri:
                f.write(struct.pack("<3f", *V[i]))
            f.write(b"\0\0")
    (folder / "tet.sdf").write_text(
        """<?xml version="1.0"?><sdf version="1.7"><model name="m"><link name="l">
<inertial><mass>1</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz></inertia></inertial>
<collision name="c"><geometry><mesh><uri>tet.stl</uri></mesh></geometry></collision></link>
<joint name="j" type="revolute"><parent>world</parent><child>l</child><axis><xyz>0 0 1</xyz></axis></joint>
</model></sdf>"""
    )
    return folder / "tet.sdf"


def test_stl_collision_meshes_are_converted_once_into_the_cache(tmp_path, monkeypatch):
    """load_plant converts a model's STL meshes to OBJ by itself, into the user cache (not beside
    the model), and a second load reuses the conversion; the hull is the mesh's."""
    import escp_drake.robots.meshes as meshes
    from escp_drake.robots.scene import Scene

    monkeypatch.setenv("ESCP_DRAKE_CACHE", str(tmp_path / "cache"))
    (tmp_path / "model").mkdir()
    model_file = _tetrahedron_model(tmp_path / "model")
    ball = Scene.from_dict({"obstacle_spheres": [{"center": [0.3, 0.0, 0.0], "radius": 0.1}]})
    model = load_plant(str(model_file), scene=ball)
    assert model.source == str(model_file)
    objs = list((tmp_path / "cache" / "meshes").glob("tet-*.obj"))
    assert len(objs) == 1 and objs[0].read_text().count("\nv ") + 1 >= 4
    assert not list((tmp_path / "model").glob("*.obj"))  # nothing written beside the model
    # the hull's nearest point to the ball is the vertex (0.1, 0, 0): 0.2 - 0.1 away; turned by
    # pi / 2 about z, the nearest is the vertex (0, 0.1, 0) -> (-0.1, 0, 0): farther
    assert model.collision.min_distance(np.array([0.0])) == pytest.approx(0.1, abs=1e-6)
    assert model.collision.min_distance(np.array([np.pi / 2])) > 0.1 + 1e-3

    def no_conversion(*args):
        raise AssertionError("converted again")

    monkeypatch.setattr(meshes, "stl_to_obj", no_conversion)
    again = load_plant(str(model_file), scene=ball)
    assert again.collision.min_distance(np.array([0.0])) == pytest.approx(0.1, abs=1e-6)


def test_a_directives_file_with_package_paths_loads(tmp_path):
    pkg = tmp_path / "mypkg"
    pkg.mkdir()
    (pkg / "package.xml").write_text('<?xml version="1.0"?><package format="2"><name>mypkg</name></package>')
    (pkg / "rail.sdf").write_text(RAIL)
    (tmp_path / "scene.dmd.yaml").write_text(
        "directives:\n"
        "- add_model:\n"
        "    name: rail\n"
        "    file: package://mypkg/rail.sdf\n"
        "- add_model:\n"
        "    name: pendulum\n"
        "    file: package://drake/examples/pendulum/Pendulum.urdf\n"
    )
    model = load_plant(str(tmp_path / "scene.dmd.yaml"), package_paths={"mypkg": str(pkg)})
    kinds = sorted(b.kind for b in model.embedding.blocks)
    assert kinds == ["prismatic", "revolute", "revolute"] and model.embedding.position_dim == 5


@pytest.mark.parametrize("name, frame", [("acrobot", "lower_link"), ("cart-pole", "Pole"), ("flyer", "body")])
@pytest.mark.parametrize("what", ["position", "rotation", "pose"])
def test_task_space_rows_have_their_exact_jacobians(models, name, frame, what):
    from escp_drake.robots.task_space import frame_constraint

    model = models[name]
    rng = np.random.default_rng(11)
    target = dict(
        position=rng.standard_normal(3) if what != "rotation" else None,
        rotation=rng.uniform(-1, 1, 3) if what != "position" else None,
    )
    con = frame_constraint(model, frame, 1.0, **target, reachable_only=False)  # a random target: rows, not a task
    for q in _random_positions(model, rng, 3):
        x = model.embedding.embed(q[None])[0] * 1.01  # off the manifold too
        g, J = con.evaluate(x)
        assert g.size == {"position": 3, "rotation": 3, "pose": 6}[what]
        eps = 1e-6
        for j in range(x.size):
            e = np.zeros(x.size)
            e[j] = eps
            fd = (con.value(x + e) - con.value(x - e)) / (2 * eps)
            assert np.abs(fd - J[:, j]).max() < 1e-6


def test_task_space_rows_vanish_exactly_at_the_frames_pose(models):
    from pydrake.math import RollPitchYaw

    from escp_drake.robots.task_space import frame_constraint

    model = models["acrobot"]
    q = np.array([0.7, -1.1])
    ctx = model.plant.CreateDefaultContext()
    model.plant.SetPositions(ctx, q)
    X = model.plant.CalcRelativeTransform(ctx, model.plant.world_frame(), model.plant.GetFrameByName("lower_link"))
    con = frame_constraint(model, "lower_link", 1.0, X.translation(), RollPitchYaw(X.rotation()).vector())
    x = model.embedding.embed(q[None])[0]
    assert np.abs(con.value(x)).max() < 1e-12
    assert np.abs(con.value(model.embedding.embed((q + [0.05, 0.0])[None])[0])).max() > 1e-2
    with pytest.raises(ValueError, match="neither a frame nor a body"):
        frame_constraint(model, "no_such_frame", 1.0, [0, 0, 0])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", ["start_q", "goal_q"])
def test_a_non_finite_start_or_goal_is_named_before_drake_sees_it(bad, field):
    from escp_drake.robots.plant_problem import plant_problem

    model = load_plant(drake_model(ACROBOT))
    q = {"start_q": np.zeros(2), "goal_q": np.array([np.pi, 0.0])}
    q[field] = np.array([bad, 1.0])
    for mode in ("kinematic", "torque"):
        with pytest.raises(ValueError, match=rf"{field}\[0\] = .* is not finite"):
            plant_problem(model, mode, q["start_q"], q["goal_q"], 2.0, 10, bounds=2.0)


def test_a_zero_goal_quaternion_on_a_floating_base_is_named(tmp_path):
    from escp_drake.robots.plant_problem import plant_problem

    (tmp_path / "flyer.sdf").write_text(FLYER)
    model = load_plant(str(tmp_path / "flyer.sdf"))
    start = np.array([1.0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match=r"goal_q\[0:4\], the quaternion of .* is zero"):
        plant_problem(model, "torque", start, np.zeros(7), 2.0, 10, bounds=2.0)


def test_a_goal_constraint_that_is_nan_at_the_start_is_named_when_the_problem_is_made():
    from escp_drake.model.pointwise import PointwiseConstraint
    from escp_drake.model.problem import Problem
    from escp_drake.systems.torus import torus_kinematics

    system = torus_kinematics(2, velocity_limit=1.0)
    x0 = np.array([1.0, 0.0, 1.0, 0.0])  # (cos, sin) of two zero angles
    goal = PointwiseConstraint(1.0, residual=lambda x: x[:2] * np.nan, name="nan goal")
    with pytest.raises(ValueError, match=r"constraints\[0\] \('nan goal'\) is not finite at x0"):
        Problem(system, 1.0, 5, x0, [goal])


def test_a_target_beyond_the_chains_reach_is_refused_and_one_within_it_is_not(models):
    """The acrobot's lower link reaches 1 m from its shoulder (its two link lengths): a target
    farther is refused with its distance, a nearer one makes rows."""
    from escp_drake.robots.task_space import frame_constraint

    model = models["acrobot"]
    plant = model.plant
    shoulder = plant.GetJointByName("shoulder")
    ctx = plant.CreateDefaultContext()
    origin = plant.CalcRelativeTransform(ctx, plant.world_frame(), shoulder.frame_on_child()).translation()
    with pytest.raises(ValueError, match=r"is 3\.000 m from joint 'shoulder', beyond the reach"):
        frame_constraint(model, "lower_link", 1.0, origin + [0.0, 0.0, 3.0])
    frame_constraint(model, "lower_link", 1.0, origin + [0.0, 0.0, 0.9])
