"""Collision meshes Drake 1.51 can take: STL files converted to OBJ, once, into a user cache.

Drake makes a convex hull of every collision mesh, from OBJ, VTK or glTF only; a model whose
collision geometry is an STL file is refused when it is parsed. :func:`stl_to_obj` writes the
same triangles as an OBJ file (vertices merged exactly). :func:`convert_stl_meshes` writes a copy
of a model file whose ``.stl`` references point at converted OBJ files (a collision mesh's as its
convex hull, :func:`hull_obj`: Drake's proximity engine uses only the hull, and parsing the whole
mesh took most of the load), and whose other relative file references are made absolute (the
copy need not sit beside the model).

The cache (``mesh_cache()``: ``$ESCP_DRAKE_CACHE``, else ``$XDG_CACHE_HOME/escp_drake``, else
``~/.cache/escp_drake``) holds each converted mesh and model copy under a key of the source's
resolved path, size and modification time: a second load converts nothing, and nothing is written
into the package folders the models come from (site-packages).
"""

from __future__ import annotations

import hashlib
import os
import re
import struct
from pathlib import Path

import numpy as np

STL_REFERENCE = re.compile(r"""["'>\s]([^"'<>\s]+\.[sS][tT][lL])(?=["'<\s])""")


def mesh_cache() -> Path:
    """The folder converted meshes and model copies are kept in (the module's docstring)."""
    root = os.environ.get("ESCP_DRAKE_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(base, "escp_drake")
    return Path(root)


def _key(path: Path, *extra: str) -> str:
    st = path.stat()
    text = "|".join([str(path.resolve()), str(st.st_size), str(st.st_mtime_ns), *extra])
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def write_atomically(path: Path, write) -> None:
    """``write(tmp)`` to a file beside ``path``, then renamed onto it: a reader never sees half a file,
    and a second process converting the same mesh writes the same text."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write(tmp)
    tmp.replace(path)


def hull_obj(stl, out) -> Path:
    """Write the convex hull of the STL file ``stl``'s vertices as OBJ (``out``): what Drake's
    proximity engine makes of a collision mesh anyway, with far fewer vertices to read."""
    from scipy.spatial import ConvexHull

    points = np.unique(np.array([v for tri in _read_stl(Path(stl)) for v in tri], dtype=float), axis=0)
    hull = ConvexHull(points)
    index = {int(v): i + 1 for i, v in enumerate(hull.vertices)}
    centre = points[hull.vertices].mean(axis=0)
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in points[hull.vertices]]
    for a, b, c in hull.simplices:
        # outward: the face's normal away from the hull's centre
        if np.dot(np.cross(points[b] - points[a], points[c] - points[a]), points[a] - centre) < 0:
            b, c = c, b
        lines.append(f"f {index[int(a)]} {index[int(b)]} {index[int(c)]}")
    Path(out).write_text("\n".join(lines) + "\n")
    return Path(out)


def cached_obj(stl, hull: bool = False) -> Path:
    """The OBJ of the STL file ``stl`` (its convex hull with ``hull``) in the cache, converted on
    the first call only."""
    stl = Path(stl)
    out = mesh_cache() / "meshes" / f"{stl.stem}-{_key(stl, 'hull' if hull else 'mesh')}.obj"
    if not out.exists():
        write_atomically(out, lambda tmp: (hull_obj if hull else stl_to_obj)(stl, tmp))
    return out


def has_stl_meshes(model) -> bool:
    """Whether the model file refers to any STL file."""
    return STL_REFERENCE.search(Path(model).read_text(errors="replace")) is not None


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
    cached OBJ conversions (:func:`cached_obj`) and whose other relative file references are made
    absolute. ``out``: where the copy goes, by default the cache (reused while the model and its
    packages are unchanged). References are file paths (relative to the model), ``file://`` URIs,
    or ``package://NAME/...`` URIs with NAME in ``package_paths`` ({name: folder}); a ``package://``
    STL of another package is an error naming it (Drake would refuse the STL anyway)."""
    model = Path(model)
    packages = {k: Path(v) for k, v in (package_paths or {}).items()}
    if out is None:
        extra = [f"{k}={Path(v).resolve()}" for k, v in sorted(packages.items())]
        out = mesh_cache() / "models" / f"{model.stem}-{_key(model, *extra)}{model.suffix}"
        if out.exists():
            return out
    text = model.read_text()
    folder = model.parent

    def convert(match, hull: bool = False):
        ref = match.group(1)
        if ref.startswith("package://"):
            name, _, rest = ref.removeprefix("package://").partition("/")
            if name not in packages:
                raise ValueError(
                    f"model {str(model)!r} refers to {ref!r}: give package_paths={{{name!r}: folder}} "
                    f"(--package-path {name}=DIR) so that its STL meshes can be converted"
                )
            stl = (packages[name] / rest).resolve()
        else:
            stl = (folder / ref.removeprefix("file://")).resolve()
        return match.group(0).replace(ref, str(cached_obj(stl, hull)))

    def absolute(match):
        ref = match.group(2)
        if "://" in ref or os.path.isabs(ref):
            return match.group(0)
        return match.group(1) + str((folder / ref).resolve())

    # collision meshes become their convex hulls (Drake's own use of them), visual ones stay whole
    new = re.sub(
        r"<collision\b.*?</collision>",
        lambda block: STL_REFERENCE.sub(lambda m: convert(m, hull=True), block.group(0)),
        text,
        flags=re.DOTALL,
    )
    new = STL_REFERENCE.sub(convert, new)
    new = re.sub(r"""(filename=["']|<uri>\s*)([^"'<>\s]+)""", absolute, new)
    write_atomically(Path(out), lambda tmp: tmp.write_text(new))
    return Path(out)
