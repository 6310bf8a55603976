"""Posed boxes, cylinders and spheres in scenes: read and written, refused when malformed, and
their signed distances to a robot's sphere with gradients that match central differences."""

import json

import numpy as np
import pytest

from escp_drake.robots.plant_system import load_plant
from escp_drake.robots.scene import Scene, load_scene
from small_models import POINT

# a box turned 30 degrees about (1, 1, 0) and a cylinder turned 60 degrees about x
_half = lambda deg, axis: np.concatenate(
    [[np.cos(np.radians(deg) / 2)], np.sin(np.radians(deg) / 2) * np.asarray(axis)]
)
OBJECTS = [
    {
        "type": "box",
        "size": [0.4, 0.2, 0.3],
        "position": [1.0, 0.0, 0.5],
        "orientation": _half(30, [1, 1, 0] / np.sqrt(2)).tolist(),
    },
    {
        "type": "cylinder",
        "radius": 0.1,
        "length": 0.6,
        "position": [-1.0, 0.5, 0.4],
        "orientation": _half(60, [1, 0, 0]).tolist(),
    },
    {"type": "sphere", "radius": 0.2, "position": [0.0, -1.0, 0.3]},
]


@pytest.fixture(scope="module")
def point(tmp_path_factory):
    folder = tmp_path_factory.mktemp("prim")
    (folder / "point.urdf").write_text(POINT)
    (folder / "scene.json").write_text(json.dumps({"objects": OBJECTS}))
    return load_plant(str(folder / "point.urdf"), scene=str(folder / "scene.json")), folder


def test_a_scene_of_objects_round_trips_and_old_scenes_still_read(point, tmp_path):
    _, folder = point
    scene = load_scene(folder / "scene.json")
    assert [o.kind for o in scene.objects] == ["box", "cylinder", "sphere"]
    np.testing.assert_allclose(np.linalg.norm(scene.objects[0].orientation), 1.0)
    (tmp_path / "again.json").write_text(json.dumps(scene.to_dict()))
    again = load_scene(tmp_path / "again.json")
    for a, b in zip(scene.objects, again.objects):
        assert a.kind == b.kind
        np.testing.assert_allclose(a.size, b.size)
        np.testing.assert_allclose(a.position, b.position)
        np.testing.assert_allclose(a.orientation, b.orientation)
    assert load_scene("iss_corner").objects == [] and len(load_scene("iss_corner").boxes) > 0


@pytest.mark.parametrize(
    "obj, says",
    [
        ({"type": "cone", "radius": 1}, "type must be one of"),
        ({"type": "box", "size": [1, 1]}, "size must be finite and > 0"),
        ({"type": "cylinder", "radius": 0.1}, "needs radius, length"),
        ({"type": "sphere", "radius": 0.1, "orientation": [0, 0, 0, 0]}, "non-zero quaternion"),
        ({"type": "box", "size": [1, 1, 1], "position": [0, 0]}, "position must be 3 finite numbers"),
        ({"type": "sphere", "radius": 0.1, "colour": "red"}, "unknown keys ['colour']"),
    ],
)
def test_a_malformed_object_is_named(obj, says):
    with pytest.raises(ValueError, match=r"objects\[0\]") as err:
        Scene.from_dict({"objects": [obj]}, name="bad")
    assert says in str(err.value)


def test_signed_distances_to_each_primitive_and_their_gradients_match_central_differences(point):
    """The ball at points around each object (and inside the box): phi and d phi / dq from the chain
    rule of robots/collision.py against central differences of phi, pair by pair."""
    model, _ = point
    rng = np.random.default_rng(7)
    eps = 1e-6
    checked = set()
    for centre in (o["position"] for o in OBJECTS):
        for _ in range(6):
            q = np.asarray(centre) + rng.uniform(-0.35, 0.35, 3)
            dist, grad, ids = model.collision.signed_distances(q, 1.0)
            for i, pair in enumerate(ids):
                fd = np.zeros(3)
                for j in range(3):
                    dq = np.zeros(3)
                    dq[j] = eps
                    up = model.collision.pair_distance(q + dq, pair)[0]
                    down = model.collision.pair_distance(q - dq, pair)[0]
                    fd[j] = (up - down) / (2 * eps)
                np.testing.assert_allclose(grad[i], fd, atol=1e-5)
                checked.update(model.collision.geometry_name(g) for g in pair)
    for kind in ("box0", "cylinder1", "sphere2"):
        assert any(kind in n for n in checked), (kind, checked)
