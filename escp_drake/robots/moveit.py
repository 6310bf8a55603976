"""MoveIt planning scenes and motion-plan requests, as MotionBenchMaker and MoveIt users save them.

``load_moveit_scene(path)`` reads a planning scene's YAML:
- ``world.collision_objects``: each object's ``primitives`` (box, cylinder, sphere) at its
  ``primitive_poses``, composed with the object's own ``pose`` when it has one. MoveIt's
  quaternions are (x, y, z, w), its cylinders' ``dimensions`` are [height, radius], and its boxes'
  are the full side lengths. They become the Scene's posed ``objects`` (robots/scene.py). An
  object given as a mesh or plane is refused by its id.
- ``allowed_collision_matrix``: the pairs of entries marked true, which MoveIt never checks. Pairs
  of two of the robot's links become collision filters (robots/collision_filters.py).

``load_moveit_request(path)`` reads a motion-plan request: the group, the start state's joint
positions by name, and the first goal's joint constraints by name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .scene import Primitive, Scene


def _yaml(path: os.PathLike, what: str) -> dict:
    import yaml

    if not os.path.isfile(path):
        raise ValueError(f"{what} {str(path)!r} is not a file")
    try:
        with open(path) as f:
            # libyaml's loader where PyYAML has it: MBM's scenes are read by the hundred
            data = yaml.load(f, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        raise ValueError(f"{what} {str(path)!r} is not YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{what} {str(path)!r}: the top level must be a mapping, got {type(data).__name__}")
    return data


def _quat_wxyz(xyzw, where: str) -> np.ndarray:
    q = np.asarray(xyzw, dtype=float)
    if q.shape != (4,):
        raise ValueError(f"{where}: orientation must be a quaternion (x, y, z, w), got {xyzw!r}")
    return np.array([q[3], q[0], q[1], q[2]])


def _compose(pose_a: tuple, pose_b: tuple) -> tuple[np.ndarray, np.ndarray]:
    """(position, quaternion w-first) of pose_a * pose_b."""
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RigidTransform

    X = RigidTransform(Quaternion(pose_a[1] / np.linalg.norm(pose_a[1])), pose_a[0]).multiply(
        RigidTransform(Quaternion(pose_b[1] / np.linalg.norm(pose_b[1])), pose_b[0])
    )
    return X.translation(), X.rotation().ToQuaternion().wxyz()


def _pose(data, where: str) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(data, dict):
        raise ValueError(f"{where}: a pose needs position and orientation, got {data!r}")
    return np.asarray(data.get("position", [0, 0, 0]), dtype=float), _quat_wxyz(
        data.get("orientation", [0, 0, 0, 1]), where
    )


@dataclass
class MoveItScene:
    """A planning scene's obstacles (``scene``) and its allowed-collision pairs (``allowed``)."""

    scene: Scene
    allowed: list[tuple[str, str]]

    def link_filters(self, plant) -> list[tuple[str, str]]:
        """The allowed pairs of which both entries are bodies of ``plant``."""
        return [(a, b) for a, b in self.allowed if plant.HasBodyNamed(a) and plant.HasBodyNamed(b)]


def load_moveit_scene(path: os.PathLike) -> MoveItScene:
    """The planning scene at ``path`` (the module's docstring)."""
    data = _yaml(path, "MoveIt scene")
    name = os.path.splitext(os.path.basename(path))[0]
    objects = []
    world = data.get("world") or {}
    for i, obj in enumerate(world.get("collision_objects") or []):
        oid = obj.get("id", f"#{i}")
        where = f"MoveIt scene {name!r}: collision object {oid!r}"
        for key in ("meshes", "planes"):
            if obj.get(key):
                raise ValueError(f"{where}: {key} are not supported (boxes, cylinders and spheres are)")
        base = _pose(obj["pose"], where) if "pose" in obj else None
        prims, poses = obj.get("primitives") or [], obj.get("primitive_poses") or []
        if len(prims) != len(poses):
            raise ValueError(f"{where}: {len(prims)} primitives but {len(poses)} primitive_poses")
        for j, (prim, pose) in enumerate(zip(prims, poses)):
            kind, dims = prim.get("type"), prim.get("dimensions")
            p = _pose(pose, f"{where}, primitive {j}")
            if base is not None:
                p = _compose(base, p)
            entry = {"type": kind, "position": p[0].tolist(), "orientation": p[1].tolist()}
            try:
                if kind == "box":
                    entry["size"] = list(dims)
                elif kind == "cylinder":
                    entry["length"], entry["radius"] = float(dims[0]), float(dims[1])
                elif kind == "sphere":
                    entry["radius"] = float(dims[0])
                else:
                    raise ValueError(f"{where}, primitive {j}: type {kind!r} is not a box, cylinder or sphere")
            except (TypeError, IndexError):
                raise ValueError(f"{where}, primitive {j}: dimensions {dims!r} do not fit a {kind}") from None
            objects.append(Primitive.from_dict(entry, f"{where}, primitive {j}"))
    acm = data.get("allowed_collision_matrix") or {}
    names, values = acm.get("entry_names") or [], acm.get("entry_values") or []
    if len(values) != len(names) or any(len(row) != len(names) for row in values):
        raise ValueError(f"MoveIt scene {name!r}: allowed_collision_matrix is not {len(names)} x {len(names)}")
    allowed = [(names[a], names[b]) for a in range(len(names)) for b in range(a + 1, len(names)) if values[a][b]]
    return MoveItScene(Scene(name=name, objects=objects), allowed)


@dataclass
class MoveItRequest:
    """A motion-plan request: its group, and the start and goal joint positions by joint name."""

    group: str
    start: dict
    goal: dict
    notes: list = field(default_factory=list)  # what ``positions`` passed over (welded joints), once each

    def positions(self, plant, which: str) -> np.ndarray:
        """The plant's positions with the start's or the goal's joints set (``which``), the
        plant's default positions elsewhere; a joint the plant lacks is an error naming it, and
        one it has welded (no positions: the shipped Pandas' fingers) is skipped, with a note in
        ``notes``."""
        q = plant.GetDefaultPositions().copy()
        values = dict(self.start)
        if which == "goal":
            values.update(self.goal)
        for joint, value in values.items():
            if not plant.HasJointNamed(joint):
                raise ValueError(f"MoveIt request: the plant has no joint {joint!r}")
            j = plant.GetJointByName(joint)
            if j.num_positions() == 0:
                note = f"joint {joint!r} is welded in the plant: its position {value} is not used"
                if note not in self.notes:
                    self.notes.append(note)
                continue
            if j.num_positions() != 1:
                raise ValueError(f"MoveIt request: joint {joint!r} has {j.num_positions()} positions, not 1")
            q[j.position_start()] = float(value)
        return q


def load_moveit_request(path: os.PathLike) -> MoveItRequest:
    """The motion-plan request at ``path`` (the module's docstring)."""
    data = _yaml(path, "MoveIt request")
    js = (data.get("start_state") or {}).get("joint_state") or {}
    names, values = js.get("name") or [], js.get("position") or []
    if len(names) != len(values):
        raise ValueError(
            f"MoveIt request {str(path)!r}: start_state has {len(names)} names and {len(values)} positions"
        )
    goals = data.get("goal_constraints") or []
    if not goals or not goals[0].get("joint_constraints"):
        raise ValueError(f"MoveIt request {str(path)!r}: no joint constraints in goal_constraints[0]")
    where = f"MoveIt request {str(path)!r}"
    start = _joint_values(names, values, f"{where}: start_state.joint_state")
    constraints = goals[0]["joint_constraints"]
    if not isinstance(constraints, list) or not all(isinstance(c, dict) for c in constraints):
        raise ValueError(f"{where}: goal_constraints[0].joint_constraints must be a list of mappings")
    for i, c in enumerate(constraints):
        for key in ("joint_name", "position"):
            if key not in c:
                raise ValueError(f"{where}: goal_constraints[0].joint_constraints[{i}] has no {key!r}")
    goal = _joint_values(
        [c["joint_name"] for c in constraints],
        [c["position"] for c in constraints],
        f"{where}: goal_constraints[0].joint_constraints",
    )
    return MoveItRequest(str(data.get("group_name", "")), start, goal)


def _joint_values(names: list, values: list, where: str) -> dict:
    """{joint: position}, each position a finite number and each joint named once."""
    out: dict = {}
    for i, (name, value) in enumerate(zip(names, values)):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{where}[{i}] ({name!r}): position {value!r} is not a number") from None
        if not np.isfinite(v):
            raise ValueError(f"{where}[{i}] ({name!r}): position {value!r} is not finite")
        if name in out:
            raise ValueError(f"{where}[{i}]: joint {name!r} is named twice")
        out[str(name)] = v
    return out
