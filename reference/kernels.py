"""The hard reference of a band of pixels in one pass: numba kernels over rays.py's formulas.

Per pixel :func:`trace_band` makes the camera ray, finds its closest hit, reconstructs the
point in float64, and for every hard light aims, offsets and casts the shadow ray (an
any-hit query, the closest hit only where it is blocked), writing straight into the
frame's arrays. It is :func:`reference.rays.primary_rays`, :func:`~reference.rays.surface_points`
and :func:`~reference.rays.hard_shadow_rays` (with :func:`reference.hard.trace_hard_light`)
written per pixel: the same float64 operations in the same order (``dot3``'s
``(x + y) + z``, ``np.linalg.norm``'s ``sqrt((x^2 + y^2) + z^2)``), so the same bits, which
``tests/test_reference_kernels.py`` checks against the array code on real scenes. No
temporary arrays, no GIL (threads trace bands side by side), and Embree is called directly
(:mod:`reference.embree4`).

Lights are passed as rows of :data:`LIGHT_FIELDS` (:func:`light_rows`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from shadowproof.scenes.model import Camera, Light

from . import embree4
from .embree4 import HIT_U, HIT_V, RAY_TFAR, any_hit, closest_hit, ray_buffer, set_ray
from .rays import SHADOW_RAY_OFFSET_ULPS

POINT, SPOT, DIRECTIONAL = 0, 1, 2
_TYPES = {"point": POINT, "spot": SPOT, "directional": DIRECTIONAL}
#: One hard light as a float64 row: its type code, its position relative to the frame's
#: origin, its direction (spot axis, or where a directional light shines), the cosine of a
#: spot light's cone half-angle.
LIGHT_FIELDS = ("type", "x", "y", "z", "dx", "dy", "dz", "cos_cone")


def light_rows(lights: list[Light], origin: np.ndarray) -> np.ndarray:
    """The (L, 8) float64 rows of hard ``lights`` for :func:`trace_band` (see
    :data:`LIGHT_FIELDS`), computed as :mod:`reference.rays` computes them."""
    rows = np.zeros((len(lights), len(LIGHT_FIELDS)))
    for row, light in zip(rows, lights):
        row[0] = _TYPES[light.type]
        if light.type != "directional":
            row[1:4] = np.asarray(light.position, np.float64) - origin
        if light.type != "point":
            row[4:7] = np.asarray(light.direction, np.float64)
        if light.type == "spot":
            row[7] = np.cos(np.radians(light.cone_half_angle))
    return rows


def camera_row(camera: Camera) -> np.ndarray:
    """Forward, right and up vectors, ``tan(fov_y / 2)``, aspect, near and far, float64, as
    :meth:`Camera.ray_directions` and :func:`reference.rays.primary_rays` use them."""
    f, r, u = camera.basis()
    t = np.tan(np.radians(camera.fov_y) / 2.0)
    return np.concatenate([f, r, u, [t, camera.aspect, camera.near, camera.far]])


@njit(nogil=True, cache=True, inline="always")
def _norm3(x, y, z):
    return np.sqrt((x * x + y * y) + z * z)


@njit(nogil=True, cache=True, error_model="numpy")  # x / 0 gives inf or NaN, as numpy
def trace_band(intersect_fn, occluded_fn, scene_all, scene_shadow, shadow_ids, cam,
               width, height, r0, r1, corner, edge1, edge2, tri_normals, tri_magnitude,
               origin, lights, primitive, position, normal, visibility, receives,
               occluder_distance, occluder_primitive, points, normals, magnitude, directions):
    """Trace rows ``r0:r1`` of the camera and every hard light; returns shadow rays per light.

    Outputs are per pixel of the band, row-major: ``primitive`` (n,) int32 (-1: missed),
    ``position`` (n, 3) float64 world (NaN: missed), ``normal`` (n, 3) float32 (NaN:
    missed), and per light ``l`` the rows ``visibility[l]`` float32 (NaN missed, 0 shadowed
    or not receiving, 1 lit), ``receives[l]`` bool, ``occluder_distance[l]`` float32 (NaN:
    none) and ``occluder_primitive[l]`` int32 (-1: none). ``points``, ``normals``,
    ``magnitude`` and ``directions`` receive the camera-relative surface points, their
    camera-facing normals, magnitudes and the ray directions (for area lights and mirrors)
    when they have ``n`` rows; pass empty arrays to skip them. ``shadow_ids`` maps the
    shadow scene's primitives to the soup's (empty: the identity).
    """
    f, fu, address = ray_buffer()
    t, aspect, near, far = cam[9], cam[10], cam[11], cam[12]
    keep = points.shape[0] > 0
    rays = np.zeros(lights.shape[0], np.int64)
    for row in range(r0, r1):
        y = 1.0 - 2.0 * (row + 0.5) / height
        for col in range(width):
            i = (row - r0) * width + col
            x = 2.0 * (col + 0.5) / width - 1.0
            xs, ys = x * t * aspect, y * t
            dx = (cam[0] + xs * cam[3]) + ys * cam[6]
            dy = (cam[1] + xs * cam[4]) + ys * cam[7]
            dz = (cam[2] + xs * cam[5]) + ys * cam[8]
            length = _norm3(dx, dy, dz)
            dx, dy, dz = dx / length, dy / length, dz / length
            cos_axis = (dx * cam[0] + dy * cam[1]) + dz * cam[2]
            t_near = near / cos_axis
            t_far = far / cos_axis - t_near
            set_ray(f, fu, np.float32(dx * t_near), np.float32(dy * t_near),
                    np.float32(dz * t_near), np.float32(dx), np.float32(dy), np.float32(dz),
                    np.float32(t_far))
            prim = closest_hit(intersect_fn, scene_all, f, fu, address)
            primitive[i] = prim
            if prim < 0:
                for c in range(3):
                    position[i, c] = np.nan
                    normal[i, c] = np.nan
                for k in range(lights.shape[0]):
                    visibility[k, i] = np.nan
                    receives[k, i] = False
                    occluder_distance[k, i] = np.nan
                    occluder_primitive[k, i] = -1
                continue
            u, v = np.float64(f[HIT_U]), np.float64(f[HIT_V])
            px = (edge1[prim, 0] * u + corner[prim, 0]) + edge2[prim, 0] * v
            py = (edge1[prim, 1] * u + corner[prim, 1]) + edge2[prim, 1] * v
            pz = (edge1[prim, 2] * u + corner[prim, 2]) + edge2[prim, 2] * v
            nx, ny, nz = tri_normals[prim, 0], tri_normals[prim, 1], tri_normals[prim, 2]
            side = -1.0 if (nx * dx + ny * dy) + nz * dz > 0 else 1.0
            nx, ny, nz = nx * side, ny * side, nz * side
            mag = max(max(max(abs(px), abs(py)), abs(pz)), tri_magnitude[prim])
            position[i, 0], position[i, 1], position[i, 2] = (
                px + origin[0], py + origin[1], pz + origin[2])
            normal[i, 0], normal[i, 1], normal[i, 2] = (
                np.float32(nx), np.float32(ny), np.float32(nz))
            if keep:
                points[i, 0], points[i, 1], points[i, 2] = px, py, pz
                normals[i, 0], normals[i, 1], normals[i, 2] = nx, ny, nz
                magnitude[i] = mag
                directions[i, 0], directions[i, 1], directions[i, 2] = dx, dy, dz
            step = SHADOW_RAY_OFFSET_ULPS * np.float64(np.spacing(np.float32(mag)))
            for k in range(lights.shape[0]):
                kind = lights[k, 0]
                if kind == DIRECTIONAL:
                    lx, ly, lz = -lights[k, 4], -lights[k, 5], -lights[k, 6]
                else:
                    ex, ey, ez = lights[k, 1] - px, lights[k, 2] - py, lights[k, 3] - pz
                    dist = _norm3(ex, ey, ez)
                    lx, ly, lz = ex / dist, ey / dist, ez / dist
                facing = (nx * lx + ny * ly) + nz * lz > 0.0
                if kind == SPOT:
                    facing = facing and ((-lx * lights[k, 4] + -ly * lights[k, 5])
                                         + -lz * lights[k, 6]) >= lights[k, 7]
                receives[k, i] = facing
                occluder_distance[k, i] = np.nan
                occluder_primitive[k, i] = -1
                if not facing:
                    visibility[k, i] = 0.0
                    continue
                rays[k] += 1
                ox, oy, oz = px + nx * step, py + ny * step, pz + nz * step
                if kind == DIRECTIONAL:
                    tfar = np.inf
                else:
                    ex, ey, ez = lights[k, 1] - ox, lights[k, 2] - oy, lights[k, 3] - oz
                    tfar = _norm3(ex, ey, ez)
                    lx, ly, lz = ex / tfar, ey / tfar, ez / tfar
                set_ray(f, fu, np.float32(ox), np.float32(oy), np.float32(oz),
                        np.float32(lx), np.float32(ly), np.float32(lz), np.float32(tfar))
                if not any_hit(occluded_fn, scene_shadow, f, address):
                    visibility[k, i] = 1.0
                    continue
                f[RAY_TFAR] = np.float32(tfar)  # the any-hit query overwrote it
                blocker = closest_hit(intersect_fn, scene_shadow, f, fu, address)
                if blocker < 0:  # Embree's two queries disagree (a grazing ray): lit
                    visibility[k, i] = 1.0
                    continue
                visibility[k, i] = 0.0
                occluder_distance[k, i] = f[RAY_TFAR]
                occluder_primitive[k, i] = shadow_ids[blocker] if shadow_ids.shape[0] else blocker
    return rays


def addresses() -> tuple[int, int]:
    """``rtcIntersect1`` and ``rtcOccluded1``, for :func:`trace_band`'s first arguments."""
    address = embree4.embree().address
    return address["rtcIntersect1"], address["rtcOccluded1"]
