"""What a robot's problem builder drew for one instance: start, goal, seed, scene and guess.

The builders (``arm_problem``, ``spacecraft_problem``, ``unicycle_scene_problem``) put one in
``Problem.instance``; the benchmark's methods that rebuild a problem in other coordinates (the
joint-angle and MRP charts) read the start and the goal from it. The seeded instances of the
built-in robots are drawn by ``escp_drake.benchmark.instances.make_instance``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class InstanceDescription:
    """One drawn instance.

    Args:
        robot: "manipulator", "spacecraft", "unicycle", "manipulator-torque" (the arm's instance
            driven by its joint torques, robots/arm.py), or a swing-up of a model shipped with Drake
            ("acrobot", "cart-pole", "pendulum", robots/drake_models.py).
        seed: the seed it was drawn from.
        scene: the scene's name.
        start, goal: in the robot's own coordinates: joint angles for the arm, the embedded
            state for the flyer (r, v, q, w) and for the unicycle (x, y, cos th, sin th), the
            plant's (q, v) for the swing-ups and the torque-driven arm.
        initialization: the initial guess it was given ("roadmap", "keepin", "straight", or the
            swing-ups' "zero-control", the state held at the start).
    """

    robot: str
    seed: int
    scene: str
    start: np.ndarray
    goal: np.ndarray
    initialization: str
