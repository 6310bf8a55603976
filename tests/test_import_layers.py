"""The package's import graph runs one way, from the model to the command line: a module imports
only from its own layer or the layers before it, at module level and inside functions alike, and
every module it names exists."""

import ast
import importlib.util
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "escp_drake"
# each layer may import the ones before it (the README's layout, in the order of the data flow)
LAYERS = [
    "model",
    "transcription",
    "finish",
    "scp",
    "systems",
    "examples",
    "robots",
    "sim",
    "control",
    "benchmark",
    "cli",
]


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        package = parts[:-1] if path.name != "__init__.py" else parts[:-1]
        name = ".".join(parts[:-1] if path.name == "__init__.py" else parts)
        yield name, package, path


def _imports(package: tuple, path: Path):
    """(line, module) of every escp_drake module ``path`` imports, relative imports resolved."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1])
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            if not target.startswith("escp_drake"):
                continue
            names = [target] if node.module or not node.level else [f"{target}.{a.name}" for a in node.names]
            for name in names:
                yield node.lineno, name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("escp_drake"):
                    yield node.lineno, alias.name


def _layer(module: str):
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def test_no_module_imports_from_a_later_layer_and_every_import_exists():
    upward, missing = [], []
    for name, package, path in _modules():
        own = _layer(name)
        for line, target in _imports(package, path):
            if importlib.util.find_spec(target) is None and importlib.util.find_spec(target.rsplit(".", 1)[0]) is None:
                missing.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {target}, which does not exist")
            theirs = _layer(target)
            if own is not None and theirs is not None and theirs > own:
                upward.append(f"{path.relative_to(PACKAGE.parent)}:{line} ({LAYERS[own]}) imports {target}")
    assert not missing, "\n".join(missing)
    assert not upward, "imports against the data flow:\n" + "\n".join(upward)


def test_the_walker_sees_function_level_and_relative_imports(tmp_path):
    """The check above could pass by reading nothing: here it must find both kinds."""
    src = tmp_path / "m.py"
    src.write_text("from ..robots.scene import Scene\n\ndef f():\n    from ...cli import main\n")
    found = [t for _, t in _imports(("escp_drake", "model", "sub"), src)]
    assert found == ["escp_drake.model.robots.scene", "escp_drake.cli"]
