"""Collision meshes Drake 1.51 can take: STL files converted to OBJ.

Drake makes a convex hull of every collision mesh, from OBJ, VTK or glTF only; a model whose
collision geometry is an STL file is refused when it is parsed. :func:`stl_to_obj` writes the
same triangles as an OBJ file (vertices merged exactly), and :func:`convert_stl_meshes` writes a
copy of a model file whose ``.stl`` references point at converted OBJ files beside the originals.
"""

from __future__ import annotations

import re
import struct
from pathlib import Path


def _read_stl(path: Path) -> list[tuple[tuple[float, float, float], ...]]:
    """The triangles of a binary or ASCII STL file."""
    data = path.read_bytes()
    if len(data) >= 84:
        n = struct.unpack_from("<I", data, 80)[0]
        if 84 + 50 * n == len(data):  # binary: a header, a count, 50 bytes per triangle
            tris = []
            for i in range(n):
                v = struct.unpack_from("<12f", data, 84 + 50 * i)
                tris.append((tuple(v[3:6]), tuple(v[6:9]), tuple(v[9:12])))
            return tris
    text = data.decode("ascii", errors="replace")
    verts = [tuple(float(x) for x in m.groups()) for m in re.finditer(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", text)]
    if not verts or len(verts) % 3:
        raise ValueError(f"{path}: not a binary or ASCII STL file")
    return [tuple(verts[i : i + 3]) for i in range(0, len(verts), 3)]


def stl_to_obj(path, out=None) -> Path:
    """Write the STL file ``path`` as OBJ (``out``, by default beside it with the suffix .obj)."""
    path = Path(path)
    out = Path(out) if out is not None else path.with_suffix(".obj")
    index: dict = {}
    faces = []
    for tri in _read_stl(path):
        faces.append([index.setdefault(v, len(index)) + 1 for v in tri])
    lines = [f"v {x!r} {y!r} {z!r}" for (x, y, z) in index]
    lines += [f"f {a} {b} {c}" for a, b, c in faces]
    out.write_text("\n".join(lines) + "\n")
    return out


def convert_stl_meshes(model, out=None, package_paths: dict | None = None) -> Path:
    """A copy of the model file ``model`` (URDF or SDFormat) whose ``*.stl`` mesh references point at
    OBJ files converted beside each STL file; ``out`` by default ``<model>.obj_meshes<suffix>``
    beside it. References are file paths (relative to the model), ``file://`` URIs, or
    ``package://NAME/...`` URIs with NAME in ``package_paths`` ({name: folder}); other packages'
    are left as they are."""
    model = Path(model)
    text = model.read_text()
    folder = model.parent
    packages = {k: Path(v) for k, v in (package_paths or {}).items()}

    def convert(match):
        ref = match.group(1)
        if ref.startswith("package://"):
            name, _, rest = ref.removeprefix("package://").partition("/")
            if name not in packages:
                return match.group(0)
            stl = (packages[name] / rest).resolve()
        else:
            stl = (folder / ref.removeprefix("file://")).resolve()
        obj = stl_to_obj(stl)
        return match.group(0).replace(ref, str(obj))

    new = re.sub(r"""["'>\s]([^"'<>\s]+\.[sS][tT][lL])(?=["'<\s])""", convert, text)
    out = Path(out) if out is not None else model.with_name(model.stem + ".obj_meshes" + model.suffix)
    out.write_text(new)
    return out
