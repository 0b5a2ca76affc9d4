"""Built-in mesh primitives, each in the local frame that scene-format.md fixes.

Every primitive is a function of its parameters alone, so a scene names a shape and the
same triangles come out on every machine. Closed primitives are wound so that their
normals (``cross(b - a, c - a)``) face outwards; the plane is an open, single-sided mesh
whose normal is +Z.

The table :data:`PRIMITIVES` lists every primitive with its parameters and defaults;
the scene loader reads it to validate ``mesh`` tables, and :func:`build_primitive`
checks the same table, so the two cannot drift apart.

trimesh, which builds most of them, is imported by the builders alone: counting a
primitive's triangles (:func:`primitive_triangle_count`, what ``shadowproof scenes`` lists)
does not pull in trimesh and scipy (about a second).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .limits import MAX_COORDINATE, MIN_LENGTH

#: Upper bound on icosphere subdivisions: each step multiplies the 20 base triangles by 4,
#: so 7 gives 327,680 triangles; beyond that a "sphere" is a memory accident, not a test.
MAX_SUBDIVISIONS = 7
#: Upper bound on sections / segments / rings: 4096 around a circle is far below a pixel
#: of silhouette error at any resolution we accept, and keeps meshes a few million triangles.
MAX_SECTIONS = 4096
#: Tessellation of the capsule: (latitude lines pole to pole, longitude sections), matching
#: the 32 sections of the cylinder and cone defaults.
CAPSULE_COUNT = (16, 32)
#: Tessellation of the torus: sections around the axis, and around the tube.
TORUS_MAJOR_SECTIONS = 64
TORUS_MINOR_SECTIONS = 32


class ParameterError(ValueError):
    """A primitive parameter is unknown or has a bad value.

    ``parameter`` is the offending key inside the ``mesh`` table (``"primitive"`` when the
    primitive itself is unknown), so the loader can report ``objects[i].mesh.<parameter>``.
    """

    def __init__(self, parameter: str, message: str):
        self.parameter = parameter
        super().__init__(message)


@dataclass(frozen=True)
class Parameter:
    """One primitive parameter: its default and what values are valid.

    ``kind`` is ``"length"`` (a finite number > 0), ``"count"`` (an integer in
    ``[minimum, maximum]``) or ``"lengths"`` (an array of ``len(default)`` lengths).
    """

    default: object
    kind: str
    minimum: int = 0
    maximum: int = MAX_SECTIONS

    @property
    def expected(self) -> str:
        if self.kind == "length":
            return "a finite number > 0"
        if self.kind == "count":
            return f"an integer in [{self.minimum}, {self.maximum}]"
        return f"an array of {len(self.default)} finite numbers > 0"

    def check(self, value):
        """``value`` in canonical form (float, int or tuple of floats), else ValueError."""
        value = self._check_type(value)
        if self.kind != "count":
            lengths = value if isinstance(value, tuple) else (value,)
            if not all(MIN_LENGTH <= x <= MAX_COORDINATE for x in lengths):
                raise ValueError(
                    f"got {value!r}; expected {len(lengths)} length(s) in "
                    f"[{MIN_LENGTH:g}, {MAX_COORDINATE:g}] scene units"
                )
        return value

    def _check_type(self, value):
        if self.kind == "length" and _is_length(value):
            return float(value)
        if self.kind == "count" and _is_int(value) and self.minimum <= value <= self.maximum:
            return int(value)
        if (
            self.kind == "lengths"
            and isinstance(value, (list, tuple))
            and len(value) == len(self.default)
            and all(_is_length(x) for x in value)
        ):
            return tuple(float(x) for x in value)
        raise ValueError(f"got {value!r}; expected {self.expected}")


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_length(value) -> bool:
    try:
        return (
            isinstance(value, (int, float))
            and not isinstance(value, bool)
            and math.isfinite(value)
            and value > 0
        )
    except OverflowError:  # an integer too large for a float64
        return False


_LENGTH_1 = Parameter(1.0, "length")
_LENGTH_HALF = Parameter(0.5, "length")
_SECTIONS = Parameter(32, "count", minimum=3)

#: Every primitive and its parameters with defaults, exactly as scene-format.md lists them.
PRIMITIVES: dict[str, dict[str, Parameter]] = {
    "box": {"extents": Parameter((1.0, 1.0, 1.0), "lengths")},
    "sphere": {
        "radius": _LENGTH_1,
        "subdivisions": Parameter(3, "count", maximum=MAX_SUBDIVISIONS),
    },
    "uv_sphere": {
        "radius": _LENGTH_1,
        "segments": _SECTIONS,
        "rings": Parameter(16, "count", minimum=2),
    },
    "cylinder": {"radius": _LENGTH_HALF, "height": _LENGTH_1, "sections": _SECTIONS},
    "cone": {"radius": _LENGTH_HALF, "height": _LENGTH_1, "sections": _SECTIONS},
    "capsule": {"radius": _LENGTH_HALF, "height": _LENGTH_1},
    "torus": {"major_radius": _LENGTH_1, "minor_radius": Parameter(0.25, "length")},
    "plane": {"size": Parameter((1.0, 1.0), "lengths")},
}


def build_primitive(name: str, params: dict) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate one primitive in its local frame.

    Parameters
    ----------
    name : str
        A key of :data:`PRIMITIVES`.
    params : dict
        Parameter values; missing ones take the defaults of :data:`PRIMITIVES`.

    Returns
    -------
    vertices : (N, 3) float64
        Local-frame positions, scene units.
    faces : (M, 3) int64
        Vertex indices per triangle, wound outwards (the plane: normal +Z).

    Raises
    ------
    ParameterError
        Unknown primitive or parameter, or a value outside what :data:`PRIMITIVES` allows.
    """
    values = resolve_parameters(name, params)
    vertices, faces = _BUILDERS[name](**values)
    return np.ascontiguousarray(vertices, np.float64), np.ascontiguousarray(faces, np.int64)


def primitive_triangle_count(name: str, params: dict) -> int:
    """How many triangles :func:`build_primitive` would make, without building them.

    The loader checks this against the scene's triangle budget first, so a primitive that
    would not fit in memory is refused before any of it is allocated.

    Raises
    ------
    ParameterError
        As :func:`resolve_parameters`.
    """
    v = resolve_parameters(name, params)
    counts = {
        "box": lambda: 12,
        "sphere": lambda: 20 * 4 ** v["subdivisions"],
        "uv_sphere": lambda: 2 * v["segments"] * (v["rings"] - 1),
        "cylinder": lambda: 4 * v["sections"],  # side quads and two fans of caps
        "cone": lambda: 2 * v["sections"],  # side fan and base fan
        "capsule": lambda: 2 * CAPSULE_COUNT[0] * CAPSULE_COUNT[1],
        "torus": lambda: 2 * TORUS_MAJOR_SECTIONS * TORUS_MINOR_SECTIONS,
        "plane": lambda: 2,
    }
    return counts[name]()


def resolve_parameters(name: str, params: dict) -> dict:
    """Validate ``params`` for primitive ``name`` and fill in the defaults.

    Raises
    ------
    ParameterError
        Naming the offending parameter and listing what is valid.
    """
    if not isinstance(name, str) or name not in PRIMITIVES:
        raise ParameterError(
            "primitive", f"unknown primitive {name!r}; valid primitives: {', '.join(PRIMITIVES)}"
        )
    table = PRIMITIVES[name]
    for key in params:
        if key not in table:
            valid = ", ".join(table) or "none"
            raise ParameterError(
                key, f"unknown parameter for primitive {name!r}; valid parameters: {valid}"
            )
    values = {}
    for key, spec in table.items():
        try:
            values[key] = spec.check(params[key]) if key in params else spec.default
        except ValueError as exc:
            raise ParameterError(key, str(exc)) from None
    if name == "torus" and values["minor_radius"] >= values["major_radius"]:
        raise ParameterError(
            "minor_radius",
            f"got {values['minor_radius']!r}; expected a "
            f"number below major_radius ({values['major_radius']!r}), "
            "else the tube intersects itself",
        )
    return values


def _box(extents):
    import trimesh  # deferred (module docstring)

    m = trimesh.creation.box(extents=extents)
    return m.vertices, m.faces


def _sphere(radius, subdivisions):
    import trimesh  # deferred (module docstring)

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return m.vertices, m.faces


def _uv_sphere(radius, segments, rings):
    """Latitude-longitude sphere: ``rings`` bands pole to pole, ``segments`` around Z.

    Built here rather than with trimesh, whose ``count`` is rounded up to even numbers and
    doubled, so ``segments`` and ``rings`` mean exactly what they say.
    """
    polar = np.pi * np.arange(1, rings) / rings  # the rings - 1 inner latitude circles
    azimuth = 2.0 * np.pi * np.arange(segments) / segments
    s, c = np.sin(polar)[:, None], np.cos(polar)[:, None]
    circles = np.stack(
        [s * np.cos(azimuth), s * np.sin(azimuth), np.broadcast_to(c, (rings - 1, segments))],
        axis=-1,
    )
    vertices = radius * np.concatenate(
        [[[0.0, 0.0, 1.0]], circles.reshape(-1, 3), [[0.0, 0.0, -1.0]]]
    )
    north, south = 0, len(vertices) - 1
    ring = np.arange(segments)
    nxt = (ring + 1) % segments

    def index(k, j):  # vertex j of inner circle k (0 = nearest the north pole)
        return 1 + k * segments + j

    faces = [np.stack([np.full(segments, north), index(0, ring), index(0, nxt)], axis=1)]
    for k in range(rings - 2):
        a, b = index(k, ring), index(k, nxt)
        c_, d = index(k + 1, ring), index(k + 1, nxt)
        faces += [np.stack([a, c_, d], axis=1), np.stack([a, d, b], axis=1)]
    last = rings - 2
    faces.append(np.stack([index(last, ring), np.full(segments, south), index(last, nxt)], axis=1))
    return vertices, np.concatenate(faces)


def _centred_on_z(vertices):
    """Shift along Z so the z-extent is centred on 0 (trimesh versions differ here)."""
    v = np.array(vertices, np.float64)
    v[:, 2] -= 0.5 * (v[:, 2].min() + v[:, 2].max())
    return v


def _cylinder(radius, height, sections):
    import trimesh  # deferred (module docstring)

    m = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    return _centred_on_z(m.vertices), m.faces


def _cone(radius, height, sections):
    import trimesh  # deferred (module docstring)

    m = trimesh.creation.cone(radius=radius, height=height, sections=sections)
    v = np.array(m.vertices, np.float64)
    v[:, 2] -= v[:, 2].min()  # base at z = 0, apex at z = height
    return v, m.faces


def _capsule(radius, height):
    """Capsule along Z: ``height`` is the distance between the hemisphere centres
    (trimesh's convention), so the total length is ``height + 2 * radius``."""
    import trimesh  # deferred (module docstring)

    m = trimesh.creation.capsule(height=height, radius=radius, count=CAPSULE_COUNT)
    return _centred_on_z(m.vertices), m.faces


def _torus(major_radius, minor_radius):
    import trimesh  # deferred (module docstring)

    m = trimesh.creation.torus(
        major_radius=major_radius,
        minor_radius=minor_radius,
        major_sections=TORUS_MAJOR_SECTIONS,
        minor_sections=TORUS_MINOR_SECTIONS,
    )
    return m.vertices, m.faces


def _plane(size):
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    vertices = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])  # counter-clockwise seen from +Z
    return vertices, faces


_BUILDERS = {
    "box": _box,
    "sphere": _sphere,
    "uv_sphere": _uv_sphere,
    "cylinder": _cylinder,
    "cone": _cone,
    "capsule": _capsule,
    "torus": _torus,
    "plane": _plane,
}
