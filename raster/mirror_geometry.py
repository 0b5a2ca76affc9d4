"""The mirrors of a scene as planes, and the matrices the ``planar_reflection`` technique
draws their reflections with (:mod:`raster.planar_reflection`): numpy only, no GL.

A mirror's plane is ``n . p + d = 0``, camera-relative, ``n`` towards the camera; the
reflection about it is ``M p = p - 2 (n . p + d) n`` (:func:`reflection_matrix`), and the
texture method's clip is the projection's near plane moved onto it
(:func:`oblique_projection`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .technique import TechniqueError

#: A mirror's vertices may lie this share of its extent off their best-fit plane: far above
#: float64 rounding of transformed vertices (1e-15), far below any bend that would show.
MIRROR_PLANARITY_SHARE = 1e-6


@dataclass(frozen=True, eq=False)
class MirrorPlane:
    """One mirror object of a scene and its plane, camera-relative.

    Attributes
    ----------
    name : str
    first, count : int
        Its triangles in the soup: ``first`` to ``first + count`` (an object's triangles are
        contiguous).
    plane : (4,) float64
        ``(n, d)`` with ``n . p + d = 0`` on the mirror, ``n`` towards the camera (``d > 0``).
    reflection : (4, 4) float64
        ``M``: reflection about the plane (its own inverse, determinant -1).
    planarity : float
        Largest distance of a vertex from the plane, scene units.
    distance : float
        Distance from the eye to the mirror's centroid (mirrors are drawn farthest first).
    """

    name: str
    first: int
    count: int
    plane: np.ndarray
    reflection: np.ndarray
    planarity: float
    distance: float

    @property
    def mirrored_eye(self) -> np.ndarray:
        """The eye (the origin) reflected about the plane, camera-relative."""
        return -2.0 * self.plane[3] * self.plane[:3]


def reflection_matrix(plane: np.ndarray) -> np.ndarray:
    """``M`` for the plane ``(n, d)`` (unit ``n``): ``M p = p - 2 (n . p + d) n``."""
    n, d = np.asarray(plane[:3], np.float64), float(plane[3])
    m = np.eye(4)
    m[:3, :3] -= 2.0 * np.outer(n, n)
    m[:3, 3] = -2.0 * d * n
    return m


def oblique_projection(projection: np.ndarray, clip_plane: np.ndarray) -> np.ndarray:
    """``projection`` with its near plane replaced by ``clip_plane`` (Lengyel, "Oblique View
    Frustum Depth Projection and Clipping", JGT 2005).

    Parameters
    ----------
    projection : (4, 4) float64
        An OpenGL perspective matrix.
    clip_plane : (4,) float64
        Eye-space plane; points ``e`` with ``clip_plane . e >= 0`` are kept. The eye must lie
        on its negative side (``clip_plane[3] < 0``).

    Returns
    -------
    (4, 4) float64
        Only the third row changes: x, y and w (hence the pixels sampled) stay exact.
    """
    p = np.array(projection, np.float64)
    c = np.asarray(clip_plane, np.float64)
    corner = np.array(
        [
            (np.sign(c[0]) + p[0, 2]) / p[0, 0],
            (np.sign(c[1]) + p[1, 2]) / p[1, 1],
            -1.0,
            (1.0 + p[2, 2]) / p[2, 3],
        ]
    )
    scaled = c * (2.0 / (c @ corner))
    p[2] = scaled - p[3]
    return p


def mirror_planes(scene, soup) -> list[MirrorPlane]:
    """Every mirror object of ``scene`` with its plane, farthest from the eye first.

    Raises
    ------
    TechniqueError
        When a mirror object is not planar within ``MIRROR_PLANARITY_SHARE`` of its extent.
    """
    origin = np.asarray(soup.origin, np.float64)
    mirrors = []
    for k, obj in enumerate(scene.objects):
        if not obj.material.mirror:
            continue
        index = np.flatnonzero(soup.object_index == k)
        if not len(index):
            continue
        points = np.asarray(obj.vertices, np.float64)[np.unique(obj.faces)] - origin
        centroid = points.mean(axis=0)
        normal = np.linalg.svd(points - centroid)[2][-1]
        off_plane = float(np.abs((points - centroid) @ normal).max())
        extent = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
        tolerance = MIRROR_PLANARITY_SHARE * extent
        if off_plane > tolerance:
            raise TechniqueError(
                f"technique planar_reflection: object {obj.name!r} is a mirror but not planar: "
                f"its vertices lie up to {off_plane:.3g} scene units off their best-fit plane "
                f"(tolerance {tolerance:.3g}); planar reflections need a flat mirror (for "
                'example mesh = { primitive = "plane" }), or set material.mirror = false'
            )
        d = -float(normal @ centroid)
        if d < 0.0:  # the camera (the origin) on the positive side
            normal, d = -normal, -d
        plane = np.array([*normal, d])
        mirrors.append(
            MirrorPlane(
                name=obj.name,
                first=int(index[0]),
                count=len(index),
                plane=plane,
                reflection=reflection_matrix(plane),
                planarity=off_plane,
                distance=float(np.linalg.norm(centroid)),
            )
        )
    return sorted(mirrors, key=lambda m: -m.distance)


def mirror_pixels(mirrors: list[MirrorPlane], triangles: int, primitive: np.ndarray) -> np.ndarray:
    """Which pixels show a mirror: ``primitive`` (the visible triangle per pixel, -1 for
    none, of a soup of ``triangles``) is one of a mirror's; bool, ``primitive``'s shape."""
    is_mirror_triangle = np.zeros(triangles + 1, bool)
    for m in mirrors:
        is_mirror_triangle[m.first : m.first + m.count] = True
    return is_mirror_triangle[primitive]  # index -1: the padding entry (False)


def only_on_mirrors(shows_mirror: np.ndarray, reflected: tuple) -> tuple:
    """The reflected surface's ``(primitive_id, visibility, footprint)`` where a mirror
    shows (``shows_mirror``), -1, NaN and NaN elsewhere."""
    reflected_primitive, reflected_visibility, reflected_footprint = reflected
    reflected_primitive = np.where(shows_mirror, reflected_primitive, -1).astype(np.int32)
    reflected_visibility = np.where(shows_mirror, reflected_visibility, np.nan)
    reflected_footprint = np.where(shows_mirror, reflected_footprint, np.nan)
    return reflected_primitive, reflected_visibility, reflected_footprint


def mirror_diagnostics(mirrors: list[MirrorPlane], origin: np.ndarray) -> list[dict]:
    """Each mirror's name, world-space plane (unit ``normal`` and ``offset``: ``normal . p +
    offset = 0``) and planarity (scene units), as the technique's diagnostics list them."""
    return [
        {
            "name": m.name,
            "normal": [float(v) for v in m.plane[:3]],
            "offset": float(m.plane[3] - m.plane[:3] @ origin),
            "planarity": m.planarity,
        }
        for m in mirrors
    ]
