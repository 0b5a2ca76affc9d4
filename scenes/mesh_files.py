"""The ``mesh`` table of a scene object: a built-in primitive or a mesh file, in its
local frame (scene-format.md).

A mesh file's path resolves against the scene file's folder and must stay inside it
(symlinks and an OBJ's ``mtllib`` included) unless the scene allows outside paths; its size
and triangle count are checked before it is parsed, and its triangles are validated
(finite, in range) with the degenerate ones dropped. A glTF or GLB is checked in full
first (:mod:`.gltf_files`: the files it names, its sizes, its node graph and its
triangles after instancing) and read from what that check read.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from . import gltf_files, limits
from .errors import SceneError
from .limits import MAX_COORDINATE
from .primitives import ParameterError, build_primitive, primitive_triangle_count
from .toml_readers import key_path, read_string, read_table, show

#: A triangle is degenerate (dropped) when its height over its longest edge is at most
#: this: 1e-12 is a few thousand float64 ULPs, so only triangles that are flat to rounding
#: error go, never a thin sliver someone modelled.
DEGENERATE_HEIGHT_SHARE = 1e-12


def read_mesh(src, key, value, budget: int) -> tuple[np.ndarray, np.ndarray, str]:
    """Local-frame geometry of one ``mesh`` table, and a label for messages.

    ``budget`` is how many triangles the scene may still add (of MAX_TRIANGLES); a mesh
    over it is refused before it is built or read.
    """
    if not isinstance(value, dict):
        raise src.error(key, f"got {show(value)}; expected a table")
    if ("primitive" in value) == ("file" in value):
        raise src.error(key, "expected exactly one of 'primitive' or 'file'")
    if "file" in value:
        read_table(src, value, key, ("file",), what=" for a mesh file")
        file_key = key_path(key, "file")
        return (
            *_mesh_file(src, file_key, read_string(src, file_key, value["file"]), budget),
            value["file"],
        )
    name = value["primitive"]
    params = {k: v for k, v in value.items() if k != "primitive"}
    try:
        count = primitive_triangle_count(name, params)
        if count > budget:
            raise src.error(
                key,
                f"{name} with {_show_params(params)} has {count} triangles; {_over_budget(budget)}",
            )
        vertices, faces = build_primitive(name, params)
    except ParameterError as exc:
        raise src.error(key_path(key, exc.parameter), str(exc)) from None
    return vertices, faces, name


def _show_params(params: dict) -> str:
    return ", ".join(f"{k} = {show(v)}" for k, v in params.items()) or "its defaults"


def _over_budget(budget: int) -> str:
    used = limits.MAX_TRIANGLES - budget
    return (
        f"a scene may hold at most {limits.MAX_TRIANGLES} triangles (MAX_TRIANGLES, what "
        f"a run can hold in memory) and the objects before it hold {used}"
    )


def _inside_path(src, key, name: str, base: Path, label: str = "") -> Path:
    """``name`` resolved against ``base``; refused outside the scene's folder (unless allowed).

    ``label`` starts every message (``"'a.obj': mtllib "`` for a material library).
    """
    if "\0" in name:
        raise src.error(key, f"{label}{show(name)} contains a NUL byte; expected a file path")
    try:
        path = (base / name).resolve()
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop (Python < 3.13)
        raise src.error(
            key,
            f"{label}{show(name)}: cannot resolve the path: "
            f"{getattr(exc, 'strerror', None) or exc}",
        ) from None
    if not src.allow_outside and not path.is_relative_to(src.folder):
        raise src.error(
            key,
            f"{label}{name!r} resolves to {path}, outside the scene's folder "
            f"{src.folder}; move the mesh next to the scene, or allow it "
            "explicitly (--allow-outside-paths)",
        )
    return path


def _mesh_file(src, key, name: str, budget: int) -> tuple[np.ndarray, np.ndarray]:
    path = _inside_path(src, key, name, src.folder)
    try:
        if not path.is_file():
            raise src.error(key, f"{name!r}: no such file ({path})")
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(limits.MAX_MESH_FILE_BYTES + 1 if path.suffix.lower() == ".obj" else 1)
    except OSError as exc:
        raise src.error(key, f"{name!r}: cannot read {path}: {exc.strerror or exc}") from None
    if size > limits.MAX_MESH_FILE_BYTES:
        raise src.error(
            key,
            f"{name!r} is {size} bytes; a mesh file may be at most "
            f"{limits.MAX_MESH_FILE_BYTES} bytes (128 MiB, about MAX_TRIANGLES "
            "triangles of OBJ text)",
        )
    if path.suffix.lower() == ".obj":
        _check_material_libraries(src, key, name, path, head)
    try:
        if path.suffix.lower() in GLTF_SUFFIXES:
            mesh = _gltf_mesh(src, key, name, path, budget)
        else:
            import trimesh  # deferred: only scenes that name mesh files pay for the import

            mesh = trimesh.load(path, force="mesh", process=False)
    except SceneError:
        raise
    except Exception as exc:  # noqa: BLE001 -- trimesh's parsers raise any type on bad input
        raise src.error(
            key, f"{name!r}: cannot read {path} as a mesh: {type(exc).__name__}: {exc}"
        ) from None
    faces = getattr(mesh, "faces", None)  # None: trimesh found only points
    if faces is None or len(faces) == 0:
        raise src.error(
            key,
            f"{name!r} contains no triangles; expected a triangle mesh "
            "(OBJ, PLY, STL, OFF, GLB/glTF)",
        )
    if len(faces) > budget:
        raise src.error(key, f"{name!r} has {len(faces)} triangles; {_over_budget(budget)}")
    if len(mesh.vertices) > 3 * limits.MAX_TRIANGLES:
        raise src.error(
            key,
            f"{name!r} has {len(mesh.vertices)} vertices; a mesh may have at "
            f"most {3 * limits.MAX_TRIANGLES} (3 per triangle of MAX_TRIANGLES)",
        )
    vertices = np.asarray(mesh.vertices, np.float64)
    return _clean_mesh(src, key, name, vertices, np.asarray(faces, np.int64))


#: Suffixes of glTF mesh files, checked by :mod:`.gltf_files` before trimesh reads them.
GLTF_SUFFIXES = (".gltf", ".glb")


def _gltf_mesh(src, key, name: str, path: Path, budget: int):
    """A glTF's mesh, after its layout is checked (:func:`.gltf_files.read_layout`) and
    its triangles after instancing are held to ``budget``, before any buffer is read."""
    try:
        layout = gltf_files.read_layout(path, folder=src.folder, allow_outside=src.allow_outside)
    except gltf_files.GltfError as exc:
        raise src.error(key, f"{name!r}: {exc}") from None
    if layout.triangles > budget:
        raise src.error(
            key,
            f"{name!r}: {path}: nodes: {layout.instancing}: {layout.triangles} triangles "
            f"after instancing; {_over_budget(budget)}",
        )
    if layout.vertices > 3 * limits.MAX_TRIANGLES:
        raise src.error(
            key,
            f"{name!r}: {path}: nodes: {layout.vertices} vertices after instancing; a mesh "
            f"may have at most {3 * limits.MAX_TRIANGLES} (3 per triangle of MAX_TRIANGLES)",
        )
    try:
        return gltf_files.load_mesh(layout)
    except gltf_files.GltfError as exc:
        raise src.error(key, f"{name!r}: {exc}") from None


#: An OBJ statement naming a material library: ``mtllib a.mtl b.mtl``.
_MTLLIB = re.compile(rb"^[ \t]*mtllib[ \t]+(.+?)[ \t]*$", re.MULTILINE)


def _check_material_libraries(src, key, name, path: Path, text: bytes) -> None:
    """Refuse an OBJ whose ``mtllib`` names a file outside the scene's folder.

    The mesh reader would open it (relative to the OBJ's own folder), so it is an outside
    path like any other.
    """
    for match in _MTLLIB.finditer(text):
        library = match.group(1).decode("utf-8", "replace")
        _inside_path(src, key, library, path.parent, label=f"{name!r}: mtllib ")


def _clean_mesh(src, key, name, vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Validate a loaded mesh, drop degenerate triangles and unused vertices.

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (M, 3) int64

    Returns
    -------
    vertices : (N', 3) float64
        Only the vertices some kept triangle uses.
    faces : (M', 3) int64
        The non-degenerate triangles, re-indexed.
    """
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise src.error(
            key,
            f"{name!r}: vertex {i} is {vertices[i].tolist()}; every vertex "
            f"must be finite ({int(bad.sum())} of {len(vertices)} are not)",
        )
    big = (np.abs(vertices) > MAX_COORDINATE).any(axis=1)
    if big.any():
        i = int(np.flatnonzero(big)[0])
        raise src.error(
            key,
            f"{name!r}: vertex {i} is {vertices[i].tolist()}; every "
            f"coordinate must be in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] "
            f"({int(big.sum())} of {len(vertices)} vertices are not)",
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise src.error(
            key,
            f"{name!r}: a face indexes vertex {int(faces.max())} of "
            f"{len(vertices)}; face indices must be in range",
        )
    keep = ~_degenerate(vertices[faces])
    if not keep.any():
        raise src.error(
            key,
            f"{name!r}: all {len(faces)} triangles are degenerate "
            "(zero area); expected a mesh with some area",
        )
    used, faces = np.unique(faces[keep], return_inverse=True)
    return vertices[used], faces.reshape(-1, 3).astype(np.int64)


def _degenerate(triangles: np.ndarray) -> np.ndarray:
    """Which of ``triangles`` (T, 3, 3) have zero area to rounding error, (T,) bool."""
    edges = triangles[:, [1, 2, 0]] - triangles  # (T, 3, 3)
    longest = np.linalg.norm(edges, axis=2).max(axis=1)
    twice_area = np.linalg.norm(np.cross(edges[:, 0], edges[:, 1]), axis=1)  # longest * height
    return twice_area <= DEGENERATE_HEIGHT_SHARE * longest**2
