"""MotionBenchMaker (MBM) problems as benchmark instances: ``escp-drake bench mbm --problems DIR``.

MBM (Chamzas et al., RA-L 2022) is the field's problem set for arm motion planning: scenes of a
Panda among boxes, cylinders and spheres, 100 start/goal pairs each, as MoveIt planning scenes
and requests (``sceneNNNN.yaml``, ``requestNNNN.yaml``, one folder per scene). DIR holds one or
more such folders (or is one); trial i of a run is the i-th problem in name order of the scenes
taken in name order, the first ``trials`` of each.

Each problem becomes a kinematic plant-path problem (``plant_problem``) of the model (by default
``panda_spherized.urdf``, VAMP's conservative 59 spheres, with ``panda.srdf``'s pairs filtered,
both from DIR's parent), with the scene's objects as obstacles and its joint-space goal. The
choices a user would make, and why:
- margin MBM_MARGIN (5 mm), or half the start's or the goal's clearance where that is less, at
  least MBM_MARGIN_MIN (2 mm, which covers the chords' gap to the replayed path;
  ``problem_margin``): MBM's validity is no contact of the conservative spheres, its start states
  have self pairs 1.5 cm apart (link 5 and link 7), which the plant path's 2 cm default refuses,
  and some goals have pairs 3 mm apart; a margin keeps the answers strictly clear;
- horizon: MBM_SLACK times the time the slowest joint needs at its velocity limit to go straight
  from start to goal, at least 1 s: the guess's route is longer than the line, and the Panda's
  limits (2.4-2.9 rad/s) bound the speeds;
- MBM_KNOTS knots, with the rows between them; the guess from OMPL's RRT-Connect wherever the
  straight line is not clear (``initialization="auto"``).
The fingers are fixed in the spherized model at MBM's 6.5 cm; in a model where they move they
are welded at the request's start values. Every answer is validated on the plant (kinematic
mode) on the Simulator's grid, as for every robot.
"""

from __future__ import annotations

import dataclasses
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

MBM_MARGIN = 0.005
# the least margin: the rows hold on the chords between the knots, the replay follows the held
# joint speeds, and the two part by O(dq^3) (transcription/between_knots.py), which the margin
# must cover: at 40 knots an answer with a 0.7 mm margin crossed 0.1 mm into contact between them
MBM_MARGIN_MIN = 0.002
MBM_SLACK = 3.0
MBM_KNOTS = 40
MBM_GROUP_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))


@dataclass(frozen=True)
class MbmSource:
    """Where a run's problems and model are: the problems' folder, the model file, its SRDF."""

    problems: str
    model: str
    srdf: Optional[str]


@dataclass(frozen=True)
class MbmProblem:
    scene: str  # the scene folder's name
    index: int  # NNNN of sceneNNNN.yaml / requestNNNN.yaml
    scene_file: str
    request_file: str


def scene_folders(problems: str) -> list[Path]:
    """The folders of ``problems`` holding sceneNNNN.yaml files (``problems`` itself if it does),
    in name order; ValueError naming the folder when there are none."""
    root = Path(problems)
    if not root.is_dir():
        raise ValueError(f"--problems {problems!r} is not a folder")
    folders = [root] if any(root.glob("scene[0-9]*.yaml")) else []
    folders += sorted(p for p in root.iterdir() if p.is_dir() and any(p.glob("scene[0-9]*.yaml")))
    if not folders:
        raise ValueError(f"--problems {problems!r} holds no MBM scene folder (sceneNNNN.yaml with requestNNNN.yaml)")
    return folders


def list_problems(problems: str, trials: int) -> list[MbmProblem]:
    """The first ``trials`` problems of each scene folder, scene by scene, in name order."""
    out = []
    for folder in scene_folders(problems):
        numbered = sorted(
            (int(m.group(1)), p) for p in folder.glob("scene*.yaml") if (m := re.fullmatch(r"scene(\d+)\.yaml", p.name))
        )
        for index, scene_file in numbered[:trials]:
            request = folder / f"request{index:04d}.yaml"
            if not request.is_file():
                raise ValueError(f"--problems: {scene_file} has no {request.name} beside it")
            out.append(MbmProblem(folder.name, index, str(scene_file), str(request)))
    return out


def default_source(problems: str, model: Optional[str], srdf: Optional[str]) -> MbmSource:
    """``model`` and ``srdf``, or ``panda_spherized.urdf`` and ``panda.srdf`` in the problems'
    parent folder; ValueError naming what is missing."""
    scene_folders(problems)
    parent = Path(problems).resolve().parent
    if model is None:
        candidate = parent / "panda_spherized.urdf"
        if not candidate.is_file():
            raise ValueError(f"--model: not given, and {candidate} is not there")
        model = str(candidate)
    elif not Path(model).is_file():
        raise ValueError(f"--model {model!r} is not a file")
    if srdf is None:
        candidate = parent / "panda.srdf"
        srdf = str(candidate) if candidate.is_file() else None
    elif not Path(srdf).is_file():
        raise ValueError(f"--srdf {srdf!r} is not a file")
    return MbmSource(str(Path(problems).resolve()), str(Path(model).resolve()), srdf and str(Path(srdf).resolve()))


def _welded_model(model: str, values: dict) -> str:
    """``model`` (a URDF) with each movable joint named in ``values`` but not in the planning group
    turned fixed at that value along its axis (the fingers, at the request's start), and no
    ``mimic`` on a fixed joint; ``model`` itself when nothing changes. The copy goes to the
    package's cache (``mesh_cache()/models``, named by its text), never beside the user's file,
    with its relative mesh paths made absolute."""
    import hashlib

    from ..robots.meshes import write_atomically, mesh_cache

    tree = ET.parse(model)
    changed = False
    for joint in tree.getroot().iter("joint"):
        name, kind = joint.get("name"), joint.get("type")
        for child in [c for c in joint if c.tag == "safety_controller"]:
            joint.remove(child)  # Drake warns at every load that it ignores these
            changed = True
        if kind == "fixed" and joint.find("mimic") is not None:
            # a fixed finger that mimics another (VAMP's model): Drake warns at every load and ignores it
            joint.remove(joint.find("mimic"))
            changed = True
            continue
        if name in MBM_GROUP_JOINTS or name not in values or kind not in ("prismatic", "revolute", "continuous"):
            continue
        if kind != "prismatic":
            raise ValueError(f"--model: joint {name!r} outside the group is {kind}; only prismatic ones are welded")
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
        axis = joint.find("axis")
        a = np.array([float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()])
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()]) + float(values[name]) * a
        origin.set("xyz", " ".join(f"{v:.9g}" for v in xyz))
        joint.set("type", "fixed")
        for child in list(joint):
            if child.tag in ("limit", "mimic", "dynamics", "safety_controller"):
                joint.remove(child)
        changed = True
    if not changed:
        return model
    folder = Path(model).resolve().parent
    for mesh in tree.getroot().iter("mesh"):
        name = mesh.get("filename", "")
        if name and "://" not in name and not Path(name).is_absolute():
            mesh.set("filename", str(folder / name))
    text = ET.tostring(tree.getroot(), encoding="unicode")
    out = mesh_cache() / "models" / f"{Path(model).stem}-welded-{hashlib.sha1(text.encode()).hexdigest()[:16]}.urdf"
    if not out.is_file():
        write_atomically(out, lambda tmp: tmp.write_text(text))
    return str(out)


def problem_margin(model, q0: np.ndarray, qf: np.ndarray) -> float:
    """MBM_MARGIN, or half the clearance of the start or the goal where that is less, but never
    below MBM_MARGIN_MIN: MBM's validity is no contact, and some of its goals put two links 3 mm
    apart. ValueError when the start or the goal is in contact (the problem itself is invalid);
    a start or goal closer than MBM_MARGIN_MIN is refused by the problem's own check, by name."""
    at_start, at_goal = (model.collision.min_distance(q, MBM_MARGIN + 0.05) for q in (q0, qf))
    clearance = min(at_start, at_goal)
    if clearance <= 0.0:
        which = "start" if at_start <= 0.0 else "goal"
        raise ValueError(f"the request's {which} is in collision (signed distance {clearance:.4f} m)")
    return max(MBM_MARGIN_MIN, min(MBM_MARGIN, 0.5 * clearance))


def check_problems(source: MbmSource, trials: int) -> list[MbmProblem]:
    """The run's problems, each of their files read and checked before any trial: the SRDF, every
    scene and request (robots/moveit.py names the file, the field and the value), and every joint
    a request names, against the model. ValueError at the first fault: an input error is the
    user's, and a run of trials that each fail on it would say nothing else."""
    from ..robots.collision_filters import srdf_pairs
    from ..robots.moveit import load_moveit_request, load_moveit_scene
    from ..robots.plant_system import load_plant

    if source.srdf is not None:
        srdf_pairs(source.srdf)
    problems = list_problems(source.problems, trials)
    folder = Path(source.model).parent
    packages = {"meshes": str(folder / "meshes")} if (folder / "meshes").is_dir() else {}
    plant = load_plant(_welded_model(source.model, {}), packages, weld_base="panda_link0").plant
    for problem in problems:
        load_moveit_scene(problem.scene_file)
        request = load_moveit_request(problem.request_file)
        missing = [j for j in MBM_GROUP_JOINTS if j not in request.goal or j not in request.start]
        if missing:
            raise ValueError(f"{problem.request_file}: no start or goal for {missing}")
        for which, values in (("start_state", request.start), ("goal_constraints", request.goal)):
            unknown = sorted(j for j in values if not plant.HasJointNamed(j))
            if unknown:
                raise ValueError(f"{problem.request_file}: {which} names joints the model lacks: {unknown}")
    return problems


def mbm_instance(source: MbmSource, problem: MbmProblem):
    """The benchmark Instance of one MBM problem (the module's docstring)."""
    from ..model.instance import InstanceDescription
    from ..robots.moveit import load_moveit_request, load_moveit_scene
    from ..robots.plant_problem import plant_problem
    from ..robots.plant_system import load_plant
    from .instances import Instance

    scene = load_moveit_scene(problem.scene_file)
    request = load_moveit_request(problem.request_file)
    missing = [j for j in MBM_GROUP_JOINTS if j not in request.goal or j not in request.start]
    if missing:
        raise ValueError(f"{problem.request_file}: no start or goal for {missing}")
    folder = str(Path(source.model).parent)
    packages = {"meshes": str(Path(folder) / "meshes")} if (Path(folder) / "meshes").is_dir() else {}
    model_file = _welded_model(source.model, request.start)
    model = load_plant(
        model_file, packages, scene=scene.scene, weld_base="panda_link0", srdf=source.srdf, margin=MBM_MARGIN
    )
    plant = model.plant
    index = [plant.GetJointByName(j).position_start() for j in MBM_GROUP_JOINTS]
    if plant.num_positions() != len(index):
        raise ValueError(f"--model: {plant.num_positions()} positions beyond the 7 arm joints are not welded")
    q0, qf = np.empty(len(index)), np.empty(len(index))
    q0[index] = [request.start[j] for j in MBM_GROUP_JOINTS]
    qf[index] = [request.goal[j] for j in MBM_GROUP_JOINTS]
    speeds = plant.GetVelocityUpperLimits()
    horizon = max(1.0, MBM_SLACK * float(np.max(np.abs(qf - q0) / speeds)))
    margin = problem_margin(model, q0, qf)
    prob = plant_problem(model, "kinematic", q0, qf, horizon, MBM_KNOTS, margin=margin, seed=problem.index)
    described = InstanceDescription("mbm", problem.index, f"{problem.scene}/{problem.index:04d}", q0, qf, "auto")
    return Instance("mbm", problem.index, dataclasses.replace(prob, instance=described), model, plant_mode="kinematic")
