"""What every robot model of the package is, for the planner, the validation and the display.

A robot model builds its bodies and geometry into a MultibodyPlant with its SceneGraph (so that
the Simulator's diagram and Meshcat show the same robot the planner checked), keeps the
diagram whose signed distances the penalties query, and maps embedded states to the plant's
positions. ``ArmModel``, ``FlyerModel``, ``UnicycleModel`` and ``PlantModel`` are the four.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .collision import CollisionModel


@runtime_checkable
class RobotModel(Protocol):
    """The contract of a robot model.

    - ``collision``: the diagram kept alive for signed-distance queries (robots/collision.py);
    - ``add_to_plant(plant, scene_graph)``: add the same robot (and its scene) to another plant,
      before it is finalised;
    - ``after_finalize(plant, scene_graph)``: what must follow the finalisation there (the
      collision filters of a model file);
    - ``positions(X)``: embedded states (K, N) to the plant's positions (K, nq).
    """

    collision: CollisionModel

    def add_to_plant(self, plant, scene_graph) -> None: ...

    def after_finalize(self, plant, scene_graph) -> None: ...

    def positions(self, X: np.ndarray) -> np.ndarray: ...
