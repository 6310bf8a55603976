"""MoveIt planning scenes and requests: read into a Scene, filters and positions; a scene with a
posed box and cylinder becomes a plant whose signed distances see them where MoveIt puts them."""

import numpy as np
import pytest
from small_models import POINT, chain

from escp_drake.robots.moveit import load_moveit_request, load_moveit_scene
from escp_drake.robots.plant_system import load_plant

# MoveIt's layout (as MotionBenchMaker saves it): quaternions (x, y, z, w), cylinders [height, radius]
SCENE = """
name: ""
allowed_collision_matrix:
  entry_names: [base, link1, link2]
  entry_values:
    - [false, false, true]
    - [false, false, false]
    - [true, false, false]
world:
  collision_objects:
    - id: can
      primitive_poses:
        - position: [0.5, 0.0, 0.2]
          orientation: [0, 0, 0.3826834323650898, 0.9238795325112867]
      primitives:
        - type: cylinder
          dimensions: [0.4, 0.05]
    - id: shelf
      pose: {position: [0.0, 1.0, 0.0], orientation: [0, 0, 0.7071067811865476, 0.7071067811865476]}
      primitive_poses:
        - position: [0.2, 0.0, 0.1]
          orientation: [0, 0, 0, 1]
      primitives:
        - type: box
          dimensions: [0.4, 0.1, 0.2]
"""

REQUEST = """
group_name: arm
start_state:
  joint_state:
    name: [j1, j2]
    position: [0.1, -0.2]
goal_constraints:
  - joint_constraints:
      - joint_name: j1
        position: 1.0
      - joint_name: j2
        position: -1.0
"""


def test_a_moveit_scene_becomes_posed_objects_and_allowed_pairs(tmp_path):
    (tmp_path / "scene0001.yaml").write_text(SCENE)
    ms = load_moveit_scene(tmp_path / "scene0001.yaml")
    can, shelf = ms.scene.objects
    assert can.kind == "cylinder" and np.allclose(can.size, [0.05, 0.4])  # radius, length
    np.testing.assert_allclose(can.orientation, [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)])  # w first
    # the shelf's primitive pose composed with the object's: (0.2, 0, 0.1) turned 90 deg about z, then moved
    np.testing.assert_allclose(shelf.position, [0.0, 1.2, 0.1], atol=1e-12)
    np.testing.assert_allclose(shelf.orientation, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
    assert ms.allowed == [("base", "link2")]
    (tmp_path / "chain.urdf").write_text(chain(0.05))
    assert ms.link_filters(load_plant(str(tmp_path / "chain.urdf")).plant) == [("base", "link2")]


def test_a_moveit_request_gives_the_start_and_goal_positions(tmp_path):
    (tmp_path / "request0001.yaml").write_text(REQUEST)
    (tmp_path / "chain.urdf").write_text(chain(0.05))
    request = load_moveit_request(tmp_path / "request0001.yaml")
    assert request.group == "arm" and request.goal == {"j1": 1.0, "j2": -1.0}
    model = load_plant(str(tmp_path / "chain.urdf"))
    np.testing.assert_allclose(request.positions(model.plant, "start"), [0.1, -0.2])
    np.testing.assert_allclose(request.positions(model.plant, "goal"), [1.0, -1.0])
    (tmp_path / "bad.yaml").write_text(REQUEST.replace("joint_name: j2", "joint_name: elbow"))
    with pytest.raises(ValueError, match="the plant has no joint 'elbow'"):
        load_moveit_request(tmp_path / "bad.yaml").positions(model.plant, "goal")


def test_the_scenes_objects_are_where_moveit_puts_them(tmp_path):
    """A ball robot just touching the can's rotated side and inside the shelf: the signed
    distances say so."""
    (tmp_path / "scene0001.yaml").write_text(SCENE)
    (tmp_path / "point.urdf").write_text(POINT)
    model = load_plant(str(tmp_path / "point.urdf"), scene=load_moveit_scene(tmp_path / "scene0001.yaml").scene)
    # 0.1 m from the can's axis at its middle height: 0.05 from its side, the ball's radius
    assert abs(model.collision.min_distance(np.array([0.6, 0.0, 0.2]))) < 1e-9
    assert model.collision.min_distance(np.array([0.0, 1.2, 0.1])) < -0.05  # inside the shelf


@pytest.mark.parametrize(
    "change, says", [("type: cylinder", "type: cone"), ("dimensions: [0.4, 0.05]", "dimensions: [0.4]")]
)
def test_a_bad_primitive_is_named_by_its_object(tmp_path, change, says):
    (tmp_path / "s.yaml").write_text(SCENE.replace(change, says))
    with pytest.raises(ValueError, match=r"collision object 'can'"):
        load_moveit_scene(tmp_path / "s.yaml")


def test_a_welded_joint_of_the_request_is_skipped_with_a_note(tmp_path):
    """MBM's requests name the Panda's fingers, which the shipped models weld: skipped, noted."""
    (tmp_path / "chain.urdf").write_text(chain(0.05))
    text = REQUEST.replace("name: [j1, j2]", "name: [j1, j2, fix]").replace("[0.1, -0.2]", "[0.1, -0.2, 0.04]")
    text = text.replace("position: -1.0", "position: -1.0\n      - joint_name: fix\n        position: 0.04")
    (tmp_path / "r.yaml").write_text(text)
    request = load_moveit_request(tmp_path / "r.yaml")
    model = load_plant(str(tmp_path / "chain.urdf"))
    np.testing.assert_allclose(request.positions(model.plant, "goal"), [1.0, -1.0])
    assert request.notes == ["joint 'fix' is welded in the plant: its position 0.04 is not used"]


@pytest.mark.parametrize(
    "change, says",
    [
        (("position: 1.0", "position: .nan"), "joint_constraints\\[0\\] \\('j1'\\): position nan is not finite"),
        (("position: 1.0", "position: abc"), "position 'abc' is not a number"),
        (("        position: 1.0\n", ""), "joint_constraints\\[0\\] has no 'position'"),
        (("joint_name: j2", "joint_name: j1"), "joint 'j1' is named twice"),
        (("[0.1, -0.2]", "[0.1, .inf]"), "start_state.joint_state\\[1\\] \\('j2'\\): position inf is not finite"),
    ],
)
def test_a_bad_request_is_refused_by_its_field(tmp_path, change, says):
    (tmp_path / "r.yaml").write_text(REQUEST.replace(*change))
    with pytest.raises(ValueError, match=says):
        load_moveit_request(tmp_path / "r.yaml")
