"""What ``shadowproof scenes`` lists of a scene, read from its TOML without building it.

:func:`read_summary` reads a scene file's light types and description, and counts the
triangles the loader would build without building them: a primitive's by
:func:`.primitives.primitive_triangle_count`, an OBJ file's from its ``v`` and ``f`` lines
(:func:`obj_triangle_count`). Neither needs trimesh (and through it scipy, about a second
of start-up). Other mesh formats (glTF, PLY, STL, OFF) are read by trimesh, so a scene that
names one is loaded to be counted: exact, at trimesh's cost. So is a file the quick reading
does not understand, and the loader then says what is wrong with it.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import BUILTIN_DIR, builtin_scene_names, limits
from .errors import SceneError
from .mesh_files import _degenerate
from .primitives import primitive_triangle_count


@dataclass(frozen=True)
class SceneSummary:
    """What the scene listing prints of one scene, besides its name.

    Attributes
    ----------
    light_types : tuple of str
        Each light's ``type``, in the file's order.
    description : str
        The scene's ``description`` ("" when it has none).
    triangle_count : int
        What the loaded scene's :attr:`~.model.Scene.triangle_count` is.
    """

    light_types: tuple[str, ...]
    description: str
    triangle_count: int


def builtin_summary(name: str) -> SceneSummary:
    """:func:`read_summary` of the built-in scene ``name`` (its mesh files may live
    anywhere in the package, as for :func:`~shadowproof.scenes.load_builtin`).

    Raises
    ------
    SceneError
        ``name`` is not a built-in scene.
    """
    if name not in builtin_scene_names():
        raise SceneError(name, "", "not a built-in scene")
    return read_summary(BUILTIN_DIR / f"{name}.toml", allow_outside=True)


def read_summary(path, *, allow_outside: bool = False) -> SceneSummary:
    """The summary of the scene file ``path``, from its TOML where it can be counted so,
    else from the scene :func:`~.loader.load_scene` loads.

    The TOML is not validated as the loader validates it: read from the TOML, a scene that
    the loader would refuse (a bad camera, too many triangles) still has a summary.

    Raises
    ------
    SceneError
        As :func:`~.loader.load_scene`, where the file has to be loaded and cannot be.
    """
    path = Path(path)
    quick = _summary_from_toml(path, allow_outside)
    if quick is not None:
        return quick
    from .loader import load_scene  # builds every mesh: trimesh for mesh files

    scene = load_scene(path, allow_outside=allow_outside)
    return SceneSummary(
        light_types=tuple(light.type for light in scene.lights),
        description=scene.description,
        triangle_count=scene.triangle_count,
    )


def _summary_from_toml(path: Path, allow_outside: bool) -> SceneSummary | None:
    """The summary read from the TOML and OBJ text alone; None where that is not enough."""
    try:
        if path.stat().st_size > limits.MAX_SCENE_FILE_BYTES:  # the loader refuses it
            return None
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        folder = path.resolve().parent  # what mesh paths resolve against, as in the loader
        counts = [_object_triangles(t["mesh"], folder, allow_outside) for t in data["objects"]]
        light_types = tuple(light["type"] for light in data["lights"])
        description = data.get("description", "")
        if None in counts or not all(isinstance(s, str) for s in (*light_types, description)):
            return None
        return SceneSummary(light_types, description, triangle_count=sum(counts))
    # Anything unexpected (a missing key, a bad value, a file that will not read): the
    # loader says what is wrong, or reads what this reading does not.
    except (KeyError, TypeError, ValueError, OSError):
        return None


def _object_triangles(mesh: dict, folder: Path, allow_outside: bool) -> int | None:
    """Triangles of one object's ``mesh`` table; None when only loading it can tell."""
    if "primitive" in mesh:
        params = {k: v for k, v in mesh.items() if k != "primitive"}
        return primitive_triangle_count(mesh["primitive"], params)
    file = (folder / mesh["file"]).resolve()
    if file.suffix.lower() != ".obj" or not (allow_outside or file.is_relative_to(folder)):
        return None
    if file.stat().st_size > limits.MAX_MESH_FILE_BYTES:  # the loader refuses it
        return None
    return obj_triangle_count(file)


#: A vertex's coordinates; a face line; a triangle's three corners, each a 1-based vertex
#: index and what may follow it (``/vt``, ``/vt/vn``, ``//vn``), which is not read.
_VERTEX_LINE = re.compile(rb"^v[ \t]+([^\r\n]*)", re.MULTILINE)
_FACE_LINE = re.compile(rb"^f[ \t]", re.MULTILINE)
_CORNER = rb"[ \t]+(\d+)(?:/\S*)?"
_TRIANGLE_LINE = re.compile(rb"^f" + 3 * _CORNER + rb"[ \t]*\r?$", re.MULTILINE)
#: A ``v`` or ``f`` line that trimesh may read otherwise than the count does: indented,
#: or holding a comment or a line continuation.
_INDENTED = re.compile(rb"^[ \t]+[vf][ \t]", re.MULTILINE)
_ANNOTATED = re.compile(rb"^[vf][ \t][^\r\n#\\]*[#\\]", re.MULTILINE)


def obj_triangle_count(path) -> int | None:
    """Triangles the scene loader keeps of an OBJ file, read without trimesh; None for a
    file whose faces only trimesh's own reading can tell.

    Counted: a file of ``v`` and triangle ``f`` lines (corners ``v``, ``v/vt``, ``v/vt/vn``
    or ``v//vn``, 1-based), whatever else it holds (normals, texture coordinates, groups,
    materials, comment lines); its degenerate triangles go, as :mod:`.mesh_files` drops
    them. Not counted (None): polygons (trimesh splits quads otherwise than larger
    polygons), negative indices, and ``v`` and ``f`` lines indented, continued or with a
    comment.

    Raises
    ------
    ValueError
        A ``v`` or ``f`` line that does not parse, or a corner naming no vertex.
    OSError
        The file cannot be read.
    """
    text = Path(path).read_bytes()
    if _not_plain(text):
        return None
    triangles = _TRIANGLE_LINE.findall(text)
    # a polygon, a negative index, ...; or no face at all (the loader refuses the file)
    if not triangles or len(triangles) != len(_FACE_LINE.findall(text)):
        return None
    rows = _VERTEX_LINE.findall(text)
    words = b" ".join(rows).split()
    if len(words) != 3 * len(rows):  # some vertex has a w or a colour: its first three
        words = [w for row in rows for w in row.split()[:3]]
    vertices = np.array(words, bytes).astype(np.float64).reshape(-1, 3)
    faces = np.array(triangles, bytes).astype(np.int64).reshape(-1, 3) - 1
    if faces.size and faces.min() < 0:  # index 0: a malformed file, the loader's to report
        return None
    if faces.size and faces.max() >= len(vertices):
        raise ValueError(f"{path}: a face names vertex {faces.max() + 1} of {len(vertices)}")
    return int(np.count_nonzero(~_degenerate(vertices[faces])))


def _not_plain(text: bytes) -> bool:
    """Whether a ``v`` or ``f`` line is indented, or holds a comment or a continuation
    (the regular expressions only run where the characters they look for occur)."""
    indented = text[:1] in (b" ", b"\t") or b"\n " in text or b"\n\t" in text
    annotated = b"#" in text or b"\\" in text
    return bool((indented and _INDENTED.search(text)) or (annotated and _ANNOTATED.search(text)))
