"""Obstacle scenes: keep-out boxes, spheres and posed primitives, and keep-in boxes for sampling.

A scene is read from a JSON file with the keys (all optional)

    "obstacle_boxes", "keepout_zones": [{"corner1": [x, y, z], "corner2": [x, y, z]}, ...]
    "obstacle_spheres":                [{"center": [x, y, z], "radius": r}, ...]
    "keepin_zones":                    [{"corner1": ..., "corner2": ...}, ...]
    "objects": [{"type": "box", "size": [sx, sy, sz], "position": [x, y, z],
                 "orientation": [w, x, y, z]},
                {"type": "cylinder", "radius": r, "length": l, "position": ..., "orientation": ...},
                {"type": "sphere", "radius": r, "position": ...}, ...]

The first three keys are the format of the E-SCP authors' ISS corner (the packaged scene
``iss_corner``): axis-aligned boxes by their corners. ``objects`` are primitives at a pose, as
MoveIt's planning scenes have them. A box is centred on its position with its edges along the
rotated axes. A cylinder's axis is the rotated z axis. The orientation is a quaternion (w, x, y, z)
of any non-zero norm, normalised when read, and defaults to the identity. Keep-out geometry becomes
anchored SceneGraph collision geometry, and with it signed-distance penalties whose gradients come
by the same chain rule for every shape (robots/collision.py). Keep-in boxes only say where starts
and goals may be sampled.
"""

from __future__ import annotations

import importlib.resources
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import numpy as np

# the models and scenes ship inside the package (escp_drake/data), so a wheel finds them too
MODELS_DIR = Path(os.environ.get("ESCP_DRAKE_MODELS", str(importlib.resources.files("escp_drake") / "data")))
SCENES_DIR = MODELS_DIR / "scenes"


PRIMITIVES = ("box", "cylinder", "sphere")


@dataclass
class Primitive:
    """A box (``size``: its three edge lengths), a cylinder (``size``: radius, length) or a sphere
    (``size``: radius) at ``position`` with ``orientation`` (a unit quaternion w, x, y, z)."""

    kind: str
    size: np.ndarray
    position: np.ndarray
    orientation: np.ndarray

    @classmethod
    def from_dict(cls, data, where: str) -> "Primitive":
        if not isinstance(data, dict) or data.get("type") not in PRIMITIVES:
            got = data.get("type") if isinstance(data, dict) else data
            raise ValueError(f"{where}: type must be one of {PRIMITIVES}, got {got!r}")
        kind = data["type"]
        keys = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",)}[kind]
        allowed = {"type", "position", "orientation", "name", *keys}
        unknown = set(data) - allowed
        if unknown:
            raise ValueError(f"{where}: unknown keys {sorted(unknown)} for a {kind} (it takes {sorted(allowed)})")
        try:
            size = np.concatenate([np.atleast_1d(np.asarray(data[k], dtype=float)) for k in keys])
            position = np.asarray(data.get("position", [0.0, 0.0, 0.0]), dtype=float)
            q = np.asarray(data.get("orientation", [1.0, 0.0, 0.0, 0.0]), dtype=float)
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"{where}: a {kind} needs {', '.join(keys)} (numbers), got {data!r}") from None
        if size.shape != ({"box": 3, "cylinder": 2, "sphere": 1}[kind],) or not np.all(np.isfinite(size) & (size > 0)):
            raise ValueError(f"{where}: the {kind}'s {', '.join(keys)} must be finite and > 0, got {size.tolist()}")
        if position.shape != (3,) or not np.isfinite(position).all():
            raise ValueError(f"{where}: position must be 3 finite numbers, got {data.get('position')!r}")
        if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-12:
            raise ValueError(f"{where}: orientation must be a non-zero quaternion (w, x, y, z), got {q.tolist()}")
        return cls(kind, size, position, q / np.linalg.norm(q))

    def to_dict(self) -> dict:
        d = {"type": self.kind, "position": self.position.tolist(), "orientation": self.orientation.tolist()}
        if self.kind == "box":
            d["size"] = self.size.tolist()
        elif self.kind == "cylinder":
            d["radius"], d["length"] = float(self.size[0]), float(self.size[1])
        else:
            d["radius"] = float(self.size[0])
        return d

    def shape(self):
        from pydrake.geometry import Box, Cylinder, Sphere

        if self.kind == "box":
            return Box(*self.size)
        return Cylinder(*self.size) if self.kind == "cylinder" else Sphere(float(self.size[0]))

    def pose(self):
        from pydrake.common.eigen_geometry import Quaternion
        from pydrake.math import RigidTransform

        return RigidTransform(Quaternion(self.orientation), self.position)

    def corners(self) -> np.ndarray:
        """Two opposite corners of an axis-aligned box around it (for a camera to frame)."""
        reach = float(np.linalg.norm(self.size[:3] if self.kind == "box" else [self.size[0]] * 2 + [self.size[-1]]))
        return np.vstack([self.position - reach, self.position + reach])


@dataclass
class Scene:
    name: str
    boxes: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # (lower corner, upper corner)
    spheres: list[tuple[np.ndarray, float]] = field(default_factory=list)
    keepin: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    objects: list[Primitive] = field(default_factory=list)  # posed boxes, cylinders and spheres

    @classmethod
    def from_dict(cls, data: dict, name: str = "scene") -> "Scene":
        def boxes(key):
            out = []
            for i, b in enumerate(data.get(key, [])):
                try:
                    c1, c2 = np.asarray(b["corner1"], dtype=float), np.asarray(b["corner2"], dtype=float)
                except (KeyError, TypeError, ValueError):
                    raise ValueError(f"scene {name!r}: {key}[{i}] needs corner1 and corner2, got {b!r}") from None
                if c1.shape != (3,) or c2.shape != (3,) or not (np.isfinite(c1).all() and np.isfinite(c2).all()):
                    raise ValueError(f"scene {name!r}: {key}[{i}] corners must be 3 finite numbers, got {b!r}")
                lo, hi = np.minimum(c1, c2), np.maximum(c1, c2)
                if np.any(hi - lo <= 0):
                    raise ValueError(f"scene {name!r}: {key}[{i}] is flat: corners {c1}, {c2}")
                out.append((lo, hi))
            return out

        spheres = []
        for i, s in enumerate(data.get("obstacle_spheres", [])):
            try:
                c, r = np.asarray(s["center"], dtype=float), float(s["radius"])
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"scene {name!r}: obstacle_spheres[{i}] needs center and radius, got {s!r}") from None
            if c.shape != (3,) or not np.isfinite(c).all() or not np.isfinite(r) or r <= 0:
                raise ValueError(
                    f"scene {name!r}: obstacle_spheres[{i}] must have a 3-vector center and radius > 0, got {s!r}"
                )
            spheres.append((c, r))
        objects = data.get("objects", [])
        if not isinstance(objects, list):
            raise ValueError(f"scene {name!r}: objects must be a list, got {type(objects).__name__}")
        objects = [Primitive.from_dict(o, f"scene {name!r}: objects[{i}]") for i, o in enumerate(objects)]
        unknown = set(data) - {
            "obstacle_boxes",
            "keepout_zones",
            "obstacle_spheres",
            "keepin_zones",
            "objects",
            "name",
            "description",
        }
        if unknown:
            raise ValueError(f"scene {name!r}: unknown keys {sorted(unknown)}")
        return cls(
            name=str(data.get("name", name)),
            boxes=boxes("keepout_zones") + boxes("obstacle_boxes"),
            spheres=spheres,
            keepin=boxes("keepin_zones"),
            objects=objects,
        )

    def usable_keepin(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The keep-in boxes not swallowed whole by a keep-out box (the authors' ISS corner has
        one: its central module lies inside keep-out zone 0, so nothing can pass through it)."""
        inside = lambda k, o: np.all(k[0] >= o[0]) and np.all(k[1] <= o[1])
        return [k for k in self.keepin if not any(inside(k, o) for o in self.boxes)]

    def keepin_route(self, a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> Optional[np.ndarray]:
        """A polyline from a to b through the usable keep-in boxes: (P, 3) points, a and b included.

        The boxes touching or overlapping one another form a graph; the route visits the fewest
        boxes (breadth-first), passing through the centre of each pair's common face (or
        overlap). With a or b outside every usable keep-in box it is the segment; with both
        inside but in parts of the graph that do not connect, None (no route).
        """
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        boxes = self.usable_keepin()
        inside = lambda p: [i for i, (lo, hi) in enumerate(boxes) if np.all(p >= lo - tol) and np.all(p <= hi + tol)]
        ia, ib = inside(a), inside(b)
        if not ia or not ib or set(ia) & set(ib):
            return np.array([a, b])
        n = len(boxes)
        meets = lambda i, j: np.all(np.maximum(boxes[i][0], boxes[j][0]) <= np.minimum(boxes[i][1], boxes[j][1]) + tol)
        prev = {i: None for i in ia}
        frontier = list(ia)
        while frontier and not any(i in prev for i in ib):
            nxt = []
            for i in frontier:
                for j in range(n):
                    if j not in prev and meets(i, j):
                        prev[j] = i
                        nxt.append(j)
            frontier = nxt
        end = next((i for i in ib if i in prev), None)
        if end is None:
            return None
        chain = [end]
        while prev[chain[-1]] is not None:
            chain.append(prev[chain[-1]])
        chain.reverse()
        vias = [
            0.5 * (np.maximum(boxes[i][0], boxes[j][0]) + np.minimum(boxes[i][1], boxes[j][1]))
            for i, j in zip(chain[:-1], chain[1:])
        ]
        return np.array([a, *vias, b])

    def to_dict(self) -> dict:
        box = lambda b: {"corner1": b[0].tolist(), "corner2": b[1].tolist()}
        return {
            "name": self.name,
            "obstacle_boxes": [box(b) for b in self.boxes],
            "obstacle_spheres": [{"center": c.tolist(), "radius": r} for c, r in self.spheres],
            "keepin_zones": [box(b) for b in self.keepin],
            "objects": [o.to_dict() for o in self.objects],
        }


def scene_names() -> list[str]:
    return sorted(p.stem for p in SCENES_DIR.glob("*.json"))


def load_scene(name_or_path: Union[str, os.PathLike]) -> Scene:
    """A scene by name (a file in escp_drake/data/scenes/) or by path to a JSON file."""
    path = Path(name_or_path)
    if path.suffix != ".json":
        path = SCENES_DIR / f"{name_or_path}.json"
        if not path.exists():
            raise ValueError(f"scene {str(name_or_path)!r} is not a known scene name {scene_names()} nor a .json file")
    if not path.exists():
        raise ValueError(f"scene file {str(path)!r} does not exist")
    if not path.is_file():
        raise ValueError(f"scene file {str(path)!r} is not a file")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"scene file {str(path)!r} is not valid JSON: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"scene file {str(path)!r} cannot be read: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"scene file {str(path)!r}: the top level must be a JSON object, got {type(data).__name__}")
    return Scene.from_dict(data, name=path.stem)


def add_scene_geometry(plant, scene: Scene, color=(0.55, 0.6, 0.7, 0.45)) -> None:
    """Register the scene's keep-out boxes and spheres as anchored collision and visual geometry
    (translucent by default, so that a robot inside a closed module stays visible)."""
    from pydrake.geometry import Box, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction

    friction = CoulombFriction(0.5, 0.5)
    world = plant.world_body()
    rgba = np.asarray(color, dtype=float)
    for i, (lo, hi) in enumerate(scene.boxes):
        X = RigidTransform(0.5 * (lo + hi))
        shape = Box(*(hi - lo))
        plant.RegisterCollisionGeometry(world, X, shape, f"{scene.name}_box{i}", friction)
        plant.RegisterVisualGeometry(world, X, shape, f"{scene.name}_box{i}_visual", rgba)
    for i, (c, r) in enumerate(scene.spheres):
        X = RigidTransform(c)
        plant.RegisterCollisionGeometry(world, X, Sphere(r), f"{scene.name}_sphere{i}", friction)
        plant.RegisterVisualGeometry(world, X, Sphere(r), f"{scene.name}_sphere{i}_visual", rgba)
    for i, o in enumerate(scene.objects):
        X, shape = o.pose(), o.shape()
        plant.RegisterCollisionGeometry(world, X, shape, f"{scene.name}_{o.kind}{i}", friction)
        plant.RegisterVisualGeometry(world, X, shape, f"{scene.name}_{o.kind}{i}_visual", rgba)


def add_random_clutter(
    scene: Scene,
    seed: int,
    region: tuple[np.ndarray, np.ndarray],
    num_boxes: int = 3,
    num_spheres: int = 2,
    size: tuple[float, float] = (0.05, 0.2),
    keep_clear: tuple[np.ndarray, float] | None = None,
) -> Scene:
    """A copy of ``scene`` with random axis-aligned boxes and spheres inside ``region`` (seeded).

    Box half-sizes and sphere radii are uniform in ``size``; an obstacle that would come within
    the ball ``keep_clear = (center, radius)`` (e.g. the arm's base) is drawn again.
    """
    rng = np.random.default_rng(seed)
    lo, hi = (np.asarray(v, dtype=float) for v in region)
    boxes, spheres = list(scene.boxes), list(scene.spheres)

    def clear(center, extent):
        return keep_clear is None or np.linalg.norm(center - keep_clear[0]) > keep_clear[1] + extent

    while len(boxes) < len(scene.boxes) + num_boxes:
        half = rng.uniform(*size, 3)
        c = rng.uniform(lo, hi)
        if clear(c, np.linalg.norm(half)):
            boxes.append((c - half, c + half))
    while len(spheres) < len(scene.spheres) + num_spheres:
        r = float(rng.uniform(*size))
        c = rng.uniform(lo, hi)
        if clear(c, r):
            spheres.append((c, r))
    return Scene(f"{scene.name}+clutter{seed}", boxes, spheres, list(scene.keepin), list(scene.objects))
