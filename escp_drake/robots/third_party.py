"""Robots from packages nobody here wrote: the PyPI package ``example-robot-data`` (the optional extra
``pip install -e '.[robots]'``, a 131 MB wheel), whose URDFs reference STL collision meshes by
``package://example-robot-data/...``.
"""

from __future__ import annotations

import sysconfig
from pathlib import Path

from .plant_system import PlantModel, load_plant

PACKAGE = "example-robot-data"


def example_robot_data_folder() -> Path:
    """The package's share folder (the target of ``package://example-robot-data``)."""
    for key in ("purelib", "platlib"):
        folder = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share" / PACKAGE
        if folder.is_dir():
            return folder
    raise ValueError(f"{PACKAGE} is not installed: pip install -e '.[robots]' (or pip install {PACKAGE}==6.0.0)")


def load_example_robot(urdf: str, out_folder=None, scene=None, weld_base=None, **kwargs) -> PlantModel:
    """``urdf`` (relative to the package, e.g. "robots/ur_description/urdf/ur5_joint_limited_robot.urdf")
    loaded by :func:`load_plant` with the package's path: its STL collision meshes are converted
    once into the user cache (robots/meshes.py). ``out_folder`` is no longer needed (kept for old
    callers); ``weld_base`` and the other keywords are load_plant's."""
    folder = example_robot_data_folder()
    source = folder / urdf
    if not source.is_file():
        raise ValueError(f"{urdf!r} is not a file of {PACKAGE} ({folder})")
    return load_plant(str(source), {PACKAGE: str(folder)}, scene=scene, weld_base=weld_base, **kwargs)
