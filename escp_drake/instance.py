"""What a robot's problem builder drew for one instance: start, goal, seed, scene and guess.

The builders (``arm_problem``, ``spacecraft_problem``, ``unicycle_scene_problem``) put one in
``Problem.instance``; the benchmark's methods that rebuild a problem in other coordinates (the
joint-angle and MRP charts) read the start and the goal from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class InstanceDescription:
    """One drawn instance.

    Args:
        robot: "manipulator", "spacecraft" or "unicycle".
        seed: the seed it was drawn from.
        scene: the scene's name.
        start, goal: in the robot's own coordinates: joint angles for the arm, the embedded
            state for the flyer (r, v, q, w) and for the unicycle (x, y, cos th, sin th).
        initialization: the initial guess it was given ("roadmap", "keepin" or "straight").
    """

    robot: str
    seed: int
    scene: str
    start: np.ndarray
    goal: np.ndarray
    initialization: str
