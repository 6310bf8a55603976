"""The benchmark's robots and their seeded instances: the registry the bench, the tests and the
scripts draw from (``make_instance``), each robot's model built once per process and scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from ..model.problem import Problem
from ..robots.robot_model import RobotModel


@dataclass
class Instance:
    """A benchmark instance: its problem (whose ``instance`` field describes what was drawn) and robot."""

    robot_kind: str
    seed: int
    problem: Problem
    robot: RobotModel
    plant_mode: str = "torque"  # how a robot that is a PlantModel is validated on its plant


_ROBOTS: dict = {}  # robot models are built once per process and scene


SWING_UPS = ("acrobot", "cart-pole", "pendulum")  # torque-driven plants of Drake's wheel, robots/drake_models.py
ROBOT_KINDS = ("manipulator", "spacecraft", "unicycle", "manipulator-torque") + SWING_UPS
INITIALIZATIONS = ("roadmap", "plan", "straight")  # bench --init: every method of a run starts from the same guess


def check_robot_and_guess(robot_kind: str, init: Optional[str]) -> None:
    """ValueError unless ``robot_kind`` is a built-in robot (or "mbm") and ``init`` a guess it has
    (None: its default)."""
    if robot_kind == "mbm":
        if init is not None:
            raise ValueError(f"--init {init}: MBM problems start from RRT-Connect where the straight line is not clear")
        return
    if robot_kind not in ROBOT_KINDS:
        raise ValueError(f"robot {robot_kind!r} is not one of {ROBOT_KINDS}")
    if init is not None and init not in INITIALIZATIONS:
        raise ValueError(f"--init must be one of {INITIALIZATIONS}, got {init!r}")
    if robot_kind == "unicycle" and init in ("roadmap", "plan"):
        raise ValueError(f"--init {init}: the unicycle starts from the straight line only (no route helps it)")
    if init == "plan":
        from ..robots.sampling_planner import INSTALL_HINT, available

        if not available():
            raise ValueError(f"--init plan: {INSTALL_HINT}")
    if robot_kind == "manipulator-torque" and init is not None:
        raise ValueError(f"--init {init}: the torque-driven arm starts from its roadmap route, gravity held, only")
    if robot_kind in SWING_UPS and init is not None:
        raise ValueError(f"--init {init}: the {robot_kind} swing-up starts from its zero-control guess only")


def _cached(robot_kind: str, scene: str, build):
    """The robot model (or scene) of ``robot_kind`` in ``scene``, built once per process."""
    key = (robot_kind, scene)
    if key not in _ROBOTS:
        _ROBOTS[key] = build(scene)
    return _ROBOTS[key]


def make_instance(robot_kind: str, seed: int, scene: Optional[str] = None, init: Optional[str] = None) -> Instance:
    """Instance ``seed`` of a robot; ``init`` the initial guess ("roadmap", the arm's and the flyer's
    default, "plan", OMPL's RRT-Connect, or "straight"; the unicycle has only "straight", the
    swing-ups only their zero-control guess, ``init`` None)."""
    check_robot_and_guess(robot_kind, init)
    if robot_kind == "mbm":  # scene: (MbmSource, MbmProblem), benchmark/mbm.py
        from .mbm import mbm_instance

        return mbm_instance(*scene)
    guess = {} if init is None else {"initialization": init}
    if robot_kind in SWING_UPS:
        from ..robots.drake_models import example_problem

        problem, model = example_problem(robot_kind, seed=seed)
        return Instance(robot_kind, seed, problem, model)
    if robot_kind == "unicycle":
        from ..robots.scene import load_scene
        from ..robots.unicycle import unicycle_scene_problem

        # each instance adds its own discs to the scene
        problem, model = unicycle_scene_problem(_cached(robot_kind, scene or "unicycle_field", load_scene), seed=seed)
        return Instance(robot_kind, seed, problem, model)
    if robot_kind == "manipulator-torque":
        from ..robots.arm import build_arm, torque_arm_problem

        arm = _cached("manipulator", scene or "table_shelves", build_arm)
        problem, arm = torque_arm_problem(seed=seed, arm=arm)
        return Instance(robot_kind, seed, problem, arm.plant_model)
    if robot_kind == "manipulator":
        from ..robots.arm import arm_problem, build_arm

        problem, arm = arm_problem(seed=seed, arm=_cached(robot_kind, scene or "table_shelves", build_arm), **guess)
        return Instance(robot_kind, seed, problem, arm)
    from ..robots.spacecraft import build_flyer, spacecraft_problem

    problem, flyer = spacecraft_problem(
        seed=seed, flyer=_cached(robot_kind, scene or "iss_module", build_flyer), **guess
    )
    return Instance(robot_kind, seed, problem, flyer)
