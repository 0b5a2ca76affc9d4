"""The rays of the reference: primary rays, surface points, shadow-ray origins and directions.

Every function here is the one place its computation is written; :mod:`reference.frame`,
:mod:`reference.hard`, :mod:`reference.area`, :mod:`reference.mirror` and
``benchmarks/bench_reference.py`` all call it. :mod:`reference.kernels` does the same
per-pixel work in one pass for the hard lights, with the same float64 operations in the same
order, and is tested to give the same bits (``tests/test_reference_kernels.py``).

Everything is camera-relative (the eye at the origin, geometry rebased in float64 before
rounding to float32), so a scene far from the world origin traces exactly like the same
scene near it.

Shadow-ray origins (the self-intersection problem)
--------------------------------------------------
A shadow ray that starts exactly on its surface may hit that surface again through
rounding: false self-shadowing ("ray-tracing acne"), worst at grazing light. We

1. recompute the hit point from the barycentrics in float64 (not ``o + t d``, whose error
   grows with the hit distance ``t``; :func:`surface_points`), and
2. push it off the surface along the geometric normal, on the side the light is on, by
   ``SHADOW_RAY_OFFSET_ULPS`` float32 ULPs of the largest coordinate magnitude involved:
   the point itself and the vertices of its triangle (:func:`offset_origins`).

Embree's float32 ray-triangle test is exact up to a few ULPs of the coordinates it works
with, so a step of many ULPs of the largest of them always lands on the lit side, at any
scene scale, while staying far below any real occluder distance (about 4e-6 of the
coordinate magnitude). This follows Wächter and Binder, "A Fast and Robust Method for
Avoiding Self-Intersection" (Ray Tracing Gems, ch. 6), with the triangle's own vertices
added to the magnitude, which that method (built for tracers that keep hit points in
object space) leaves out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowproof.scenes.model import Camera, Light, TriangleSoup

#: Normal offset of shadow-ray origins, in float32 ULPs of the largest coordinate involved.
SHADOW_RAY_OFFSET_ULPS = 32.0


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products of (N, 3) vectors with (N, 3) or (3,) ones, summed ``(x + y) + z``.

    Written out so that :mod:`reference.kernels` computes exactly the same float64 values:
    ``a @ b`` goes through BLAS, whose order (and fused multiply-adds) depend on the
    machine, and ``einsum`` sums in an order of its own.
    """
    return (a[:, 0] * b[..., 0] + a[:, 1] * b[..., 1]) + a[:, 2] * b[..., 2]


def primary_rays(camera: Camera, rows: tuple[int, int] | None = None):
    """The camera's primary rays, searching exactly the slab the raster passes keep.

    The raster passes clip at the near and far planes (view depth), so each ray searches
    from depth ``near`` to depth ``far``: it starts at ``t = near / cos a`` (``a`` the
    angle to the view axis) and reaches ``far / cos a - near / cos a`` beyond that.

    Parameters
    ----------
    rows : (start, stop), optional
        Only this band of image rows (default: the whole image).

    Returns
    -------
    origins : (N, 3) float64
        Camera-relative ray origins on the near plane; one ray per pixel, row-major,
        row 0 on top.
    directions : (N, 3) float64
        Unit directions.
    tfar : (N,) float64
        Distance searched beyond the origin.
    """
    directions = camera.ray_directions(rows=rows).reshape(-1, 3)
    forward, _, _ = camera.basis()
    cos_axis = dot3(directions, forward)
    t_near = camera.near / cos_axis
    t_far = camera.far / cos_axis - t_near
    return directions * t_near[:, None], directions, t_far


@dataclass(eq=False)
class TriangleTable:
    """Per-triangle terms of the hit-point reconstruction, computed once per soup.

    Attributes
    ----------
    corner : (T, 3) float64
        First vertex ``v0`` (camera-relative).
    edge1, edge2 : (T, 3) float64
        ``v1 - v0`` and ``v2 - v0``, subtracted in float64 (exact as a float64 difference of
        float32 values, so gathering them per hit equals subtracting per hit).
    normals : (T, 3) float64
        Unit geometric normals (winding order).
    magnitude : (T,) float64
        Largest absolute vertex coordinate of the triangle.
    """

    corner: np.ndarray
    edge1: np.ndarray
    edge2: np.ndarray
    normals: np.ndarray
    magnitude: np.ndarray


def triangle_table(soup: TriangleSoup) -> TriangleTable:
    """The :class:`TriangleTable` of ``soup``'s triangles."""
    tri = soup.triangles.astype(np.float64)
    return TriangleTable(
        corner=np.ascontiguousarray(tri[:, 0]),
        edge1=tri[:, 1] - tri[:, 0],
        edge2=tri[:, 2] - tri[:, 0],
        normals=soup.normals.astype(np.float64),
        magnitude=np.abs(tri).max(axis=(1, 2)),
    )


@dataclass(eq=False)
class SurfacePoints:
    """Where a batch of rays landed, reconstructed in float64.

    Attributes
    ----------
    primitive : (N,) int32
        The hit triangle (index into the soup).
    points : (N, 3) float64
        Camera-relative hit points, from the barycentrics.
    normals : (N, 3) float64
        Unit geometric normals, turned to face the incoming ray.
    magnitude : (N,) float64
        Largest absolute coordinate involved per point: the point itself and the vertices
        of its triangle (for :func:`offset_origins`).
    """

    primitive: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    magnitude: np.ndarray


def _column_max_abs(a: np.ndarray) -> np.ndarray:
    """``np.abs(a).max(axis=1)`` of an (N, 3) array, column by column (the same values)."""
    return np.maximum(np.maximum(np.abs(a[:, 0]), np.abs(a[:, 1])), np.abs(a[:, 2]))


def surface_points(
    table: TriangleTable, hits, mask: np.ndarray, directions: np.ndarray
) -> SurfacePoints:
    """Reconstruct the hits ``mask`` selects (see the module docstring).

    ``p = v0 + u (v1 - v0) + v (v2 - v0)`` in float64, summed in that order.

    Parameters
    ----------
    table : TriangleTable
        Of the soup the rays were cast against (:func:`triangle_table`).
    hits : reference.embree.Hits
        Closest hits of a batch of rays.
    mask : (M,) bool
        Which of them to reconstruct (those that hit).
    directions : (N, 3) float64
        The directions of the selected rays (``N = mask.sum()``), to turn normals to them.
    """
    primitive = hits.primitive[mask]
    u = hits.u[mask].astype(np.float64)[:, None]
    v = hits.v[mask].astype(np.float64)[:, None]
    points = table.edge1[primitive]
    points *= u
    points += table.corner[primitive]
    along2 = table.edge2[primitive]
    along2 *= v
    points += along2
    normals = table.normals[primitive]
    normals *= np.where(dot3(normals, directions) > 0, -1.0, 1.0)[:, None]
    magnitude = np.maximum(_column_max_abs(points), table.magnitude[primitive])
    return SurfacePoints(primitive, points, normals, magnitude)


def offset_origins(points: np.ndarray, normals: np.ndarray, magnitude: np.ndarray) -> np.ndarray:
    """Step points off their surface along ``normals`` (see the module docstring).

    Parameters
    ----------
    points : (N, 3) float64
        Points on the surface, camera-relative.
    normals : (N, 3) float64
        Unit normals pointing to the side the ray leaves towards.
    magnitude : (N,) float64
        Largest absolute coordinate involved per point (point and triangle vertices).
    """
    ulp = np.spacing(magnitude.astype(np.float32)).astype(np.float64)
    return points + normals * (SHADOW_RAY_OFFSET_ULPS * ulp)[:, None]


def light_directions(light: Light, points: np.ndarray, origin: np.ndarray):
    """Unit directions to a hard light and the distance to it, per point.

    Parameters
    ----------
    points : (N, 3) float64
        Camera-relative points.
    origin : (3,) float64
        World position of the camera-relative frame's origin.

    Returns
    -------
    to_light : (N, 3) float64
    distance : (N,) float64
        ``inf`` for a directional light.
    """
    if light.type == "directional":
        to_light = np.broadcast_to(-np.asarray(light.direction, np.float64), points.shape)
        return to_light, np.full(len(points), np.inf)
    delta = (np.asarray(light.position, np.float64) - origin) - points
    dist = np.linalg.norm(delta, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return delta / dist[:, None], dist


def receives_light(light: Light, normals: np.ndarray, to_light: np.ndarray) -> np.ndarray:
    """Which surface points face the light and lie in its domain (spot cone).

    Parameters
    ----------
    normals, to_light : (N, 3) float64
        Camera-facing unit normals and unit directions towards the light.
    """
    facing = dot3(normals, to_light) > 0.0
    if light.type == "spot":
        cos_cone = np.cos(np.radians(light.cone_half_angle))
        axis = np.asarray(light.direction, np.float64)
        facing &= dot3(-to_light, axis) >= cos_cone
    return facing


def hard_shadow_rays(
    light: Light, points: np.ndarray, normals: np.ndarray, magnitude: np.ndarray, origin: np.ndarray
):
    """The shadow rays towards a hard light from the points that receive it.

    Parameters
    ----------
    points, normals : (N, 3) float64
        Camera-relative surface points and unit normals facing the side they are seen from.
    magnitude : (N,) float64
        Per point, as :attr:`SurfacePoints.magnitude`.
    origin : (3,) float64
        World position of the camera-relative frame's origin.

    Returns
    -------
    receives : (N,) bool
        The point faces the light and lies in its domain: it gets a shadow ray.
    origins, directions : (M, 3) float64
        Offset origins and unit directions of the ``M = receives.sum()`` shadow rays; for
        a point light the direction is re-aimed from the offset origin.
    tfar : (M,) float64
        Distance to the light (``inf`` for a directional light).
    """
    to_light, _ = light_directions(light, points, origin)
    receives = receives_light(light, normals, to_light)
    o = offset_origins(points[receives], normals[receives], magnitude[receives])
    if light.type == "directional":
        return receives, o, to_light[receives], np.full(len(o), np.inf)
    delta = (np.asarray(light.position, np.float64) - origin) - o
    tfar = np.linalg.norm(delta, axis=1)
    return receives, o, delta / tfar[:, None], tfar
