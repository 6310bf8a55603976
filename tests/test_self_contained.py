"""A user's clone has nothing beside it: the package, its tests, scripts and README read and name no
folder outside the repository, and every packaged scene loads by name."""

import pathlib

import pytest

from escp_drake.robots.scene import SCENES_DIR, load_scene, scene_names

ROOT = pathlib.Path(__file__).resolve().parents[1]
# spelled in two parts so that this file does not name it itself
OUTSIDE = ".." + "/shared"


def _project_files():
    for folder in ("escp_drake", "tests", "scripts", "diagrams", "docs", ".ci"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and path.suffix in {".py", ".md", ".json", ".sdf", ".toml", ".yaml", ""}:
                yield path
    yield ROOT / "README.md"
    yield ROOT / "pyproject.toml"


def test_no_project_file_names_the_folder_beside_the_checkout():
    offenders = [
        str(p.relative_to(ROOT)) for p in _project_files() if OUTSIDE in p.read_text(encoding="utf-8", errors="replace")
    ]
    assert offenders == []


@pytest.mark.parametrize("name", ["iss_corner", "iss_module", "table_shelves", "unicycle_field"])
def test_packaged_scene_loads_by_name(name):
    assert name in scene_names()
    scene = load_scene(name)
    assert (SCENES_DIR / f"{name}.json").is_file()
    assert scene.name == name


def test_iss_corner_is_the_authors_scene():
    # 26 keep-out zones, 4 boxes and 2 spheres of clutter, 16 keep-in zones (data/README.md)
    scene = load_scene("iss_corner")
    assert len(scene.keepin) == 16
    assert len(scene.boxes) == 26 + 4
    assert len(scene.spheres) == 2
