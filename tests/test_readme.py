"""The README's worked examples (and the one in docs/design.md) run as written and do what they say."""

import pathlib
import re

import numpy as np

from escp_drake import Status

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_runs_and_converges():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    block = next(b for b in blocks if "def pointing" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    result, pf, arc, T = scope["result"], scope["pf"], scope["arc"], scope["T"]
    assert result.status is Status.CONVERGED
    assert result.manifold_error < 1e-10
    assert np.allclose(result.states[-1], pf, atol=1e-7)
    assert abs(result.cost / (arc**2 / T) - 1.0) < 1e-3
    assert np.max(np.linalg.norm(result.controls, axis=1)) <= 0.5 + 1e-7


def test_readme_test_command_is_the_ci_command():
    ci = (README.parent / ".ci" / "run").read_text()
    cmd = "python3 -m venv .venv && .venv/bin/pip install -q -e '.[test]' && .venv/bin/python -m pytest -q"
    assert cmd in README.read_text() and cmd in ci


def test_readme_scene_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    scene_block = next(b for b in blocks if "arm_problem" in b)
    scope: dict = {}
    exec(compile(scene_block, "README.md", "exec"), scope)
    assert scope["result"].status is Status.CONVERGED
    assert scope["problem2"].penalties and scope["craft"].system.state_dim == 13


def test_readme_shooting_example_finishes_by_shooting(capsys):
    """The shooting example of docs/design.md (moved there from the README) runs as written."""
    text = README.read_text() + (README.parent / "docs" / "design.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    block = next(b for b in blocks if "ShootingParameters()" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    result = scope["result"]
    assert result.status is Status.CONVERGED and result.finished_by == "shooting"
    assert capsys.readouterr().out.startswith(f"shooting {result.iterations}")


def test_readme_unicycle_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    block = next(b for b in blocks if "unicycle_problem" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    result = scope["result"]
    assert result.status is Status.CONVERGED and result.manifold_error < 1e-12
    assert np.allclose(result.states[-1, :2], [6.0, 1.0], atol=1e-8)
    assert scope["field"].penalties[0].between_knots == 1


def test_readme_parameters_example_runs_gusto_alone():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    first = next(b for b in blocks if "def pointing" in b)
    groups = next(b for b in blocks if "finishes=()" in b)
    scope: dict = {}
    exec(compile(first, "README.md", "exec"), scope)
    with_newton = scope["result"]
    exec(compile(groups, "README.md", "exec"), scope)
    alone = scope["result"]
    assert with_newton.finished_by == "newton" and alone.finished_by == "scp"
    assert alone.finishes == [] and alone.iterations <= 30
    assert alone.converged and abs(alone.cost - with_newton.cost) <= 1e-6 * with_newton.cost


def test_readme_plant_example_validates_on_the_plant(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    block = next(b for b in blocks if "load_plant" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    assert scope["result"].converged and "validation        passed" in capsys.readouterr().out
