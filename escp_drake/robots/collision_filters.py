"""Collision filters for a plant from a model file: an SRDF's ``disable_collisions`` pairs, and
the pairs found by sampling to be always within the margin.

MultibodyPlant filters only the geometry of a body against its parent's. Real arms have other
pairs that are always close, such as a wrist against its gripper's jaw 1 cm away, and with them
every configuration violates a 2 cm margin. MoveIt's setup assistant finds such pairs by sampling
and writes them to the robot's SRDF. Here both sources become Drake collision filters
(``CollisionFilterDeclaration.ExcludeBetween`` on the bodies' collision geometries), declared on
the model's SceneGraph before any context is made. A diagram that copies the model (the
Simulator's validation, a display) applies the same pairs (``PlantModel.after_finalize``), so the
planner and the replay agree on what may touch.

An SRDF is read for its ``<disable_collisions link1=... link2=...>`` elements; a link it names
that the plant does not have is an error naming it. The automatic filter (``always_close_pairs``)
samples configurations uniformly within the joint limits (+-pi for an unlimited revolute joint,
+-1 m for an unlimited prismatic one), and keeps the pairs of the plant's own bodies that are
closer than the margin at 95 % of the samples or more. These are MoveIt's "always in collision"
pairs (its setup assistant's default threshold). Pairs with the scene's obstacles are never
filtered.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

AUTO_FILTER_SAMPLES = 200  # configurations sampled by always_close_pairs (MoveIt's assistant: 10 000 in C++)
# the share of the samples at which a pair must be within the margin to be "always" close: MoveIt's
# setup assistant's default for its "always in collision" pairs. At 100 %, a pair within the margin
# nearly everywhere but a hair outside it at one sample (a UR10's base and upper arm) stayed in
AUTO_FILTER_FRACTION = 0.95


def srdf_pairs(path: os.PathLike) -> list[tuple[str, str]]:
    """The (link1, link2) of every ``disable_collisions`` element of the SRDF at ``path``."""
    if not os.path.isfile(path):
        raise ValueError(f"srdf = {str(path)!r} is not a file")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"srdf {str(path)!r} is not XML: {exc}") from None
    if root.find("link") is not None or root.find("joint[@type]") is not None:
        raise ValueError(f"srdf {str(path)!r} has <link> or typed <joint> elements: it is a URDF, not an SRDF")
    pairs = []
    for i, el in enumerate(root.iter("disable_collisions")):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise ValueError(f"srdf {str(path)!r}: disable_collisions element {i} lacks link1 or link2")
        pairs.append((a, b))
    return pairs


def apply_filters(plant, scene_graph, pairs: list[tuple[str, str]], context=None) -> None:
    """Exclude each pair of bodies' collision geometries from each other: on the model's SceneGraph
    (``context`` None, before any context exists) or in ``context``'s."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    manager = scene_graph.collision_filter_manager(*(() if context is None else (context,)))
    for a, b in pairs:
        for name in (a, b):
            if not plant.HasBodyNamed(name):
                raise ValueError(f"collision filter ({a!r}, {b!r}): the plant has no link {name!r}")
        ga = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(a))
        gb = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(b))
        if ga and gb:
            manager.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(ga), GeometrySet(gb)))


def _sample_positions(plant, rng: np.random.Generator) -> np.ndarray:
    lo, hi = plant.GetPositionLowerLimits().copy(), plant.GetPositionUpperLimits().copy()
    q = plant.GetDefaultPositions().copy()
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_positions() != 1:
            continue  # a floating or planar base keeps its default pose: self-collision does not depend on it
        i = joint.position_start()
        wide = np.pi if joint.type_name() == "revolute" else 1.0
        q[i] = rng.uniform(lo[i] if np.isfinite(lo[i]) else -wide, hi[i] if np.isfinite(hi[i]) else wide)
    return q


def always_close_pairs(
    diagram, plant, scene_graph, margin: float, samples: int = AUTO_FILTER_SAMPLES, seed: int = 0
) -> list[tuple[str, str]]:
    """The pairs of the plant's bodies closer than ``margin`` at AUTO_FILTER_FRACTION of ``samples``
    configurations drawn within the joint limits, by body name."""
    rng = np.random.default_rng(seed)
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sg_context = scene_graph.GetMyContextFromRoot(context)
    world = plant.world_body().index()

    def close_pairs() -> set:
        query = scene_graph.get_query_output_port().Eval(sg_context)
        inspector = query.inspector()
        found = set()
        for p in query.ComputeSignedDistancePairwiseClosestPoints(margin):
            bodies = [plant.GetBodyFromFrameId(inspector.GetFrameId(g)) for g in (p.id_A, p.id_B)]
            if any(b is None or b.index() == world for b in bodies):
                continue  # the scene's obstacles are never filtered
            found.add(tuple(sorted(b.name() for b in bodies)))
        return found

    counts: dict = {}
    need = int(np.ceil(AUTO_FILTER_FRACTION * samples))
    for i in range(samples):
        plant.SetPositions(plant_context, _sample_positions(plant, rng))
        for pair in close_pairs():
            counts[pair] = counts.get(pair, 0) + 1
        left = samples - i - 1
        counts = {pair: n for pair, n in counts.items() if n + left >= need}  # those that can still make it
        if not counts and i >= samples - need:
            return []  # a pair first seen now could not reach ``need`` any more
    return sorted(pair for pair, n in counts.items() if n >= need)
