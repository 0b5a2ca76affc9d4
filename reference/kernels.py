"""The hard reference of a band of pixels in one pass: numba kernels over rays.py's formulas.

Per pixel :func:`trace_band` makes the camera ray, finds its closest hit, reconstructs the
point in float64, and for every hard light aims, offsets and casts the shadow ray (an
any-hit query, the closest hit only where it is blocked), writing straight into the
frame's arrays. It works a row at a time, arithmetic loops apart from query loops. It is
:func:`reference.rays.primary_rays`, :func:`~reference.rays.surface_points` and
:func:`~reference.rays.hard_shadow_rays` (with :func:`reference.hard.trace_hard_light`)
written per pixel: the same float64 operations in the same order (``dot3``'s
``(x + y) + z``, ``np.linalg.norm``'s ``sqrt((x^2 + y^2) + z^2)``), so the same bits, which
``tests/test_reference_kernels.py`` checks against the array code on real scenes. No
temporary arrays, no GIL (threads trace bands side by side), and Embree is called directly
(:mod:`reference.embree4`).

A light's shadow rays from one row's hits are :func:`_light_row`, which
:func:`trace_band` runs after the row's camera rays and :func:`shadow_band` runs alone,
from hits an earlier frame kept (a frame whose camera and geometry equal an earlier one's
traces only the lights that moved: :mod:`reference.sequence`), so both give the same bits.

Lights are passed as rows of :data:`LIGHT_FIELDS` (:func:`light_rows`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from shadowproof.scenes.model import Camera, Light

from .embree import embree
from .embree4 import (
    HIT_U,
    HIT_V,
    LANES,
    RAY_TFAR,
    call4,
    closest_hit,
    lane_primitive,
    packet_buffer,
    ray_buffer,
    set_lane,
    set_ray,
)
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


@njit(nogil=True, cache=True, error_model="numpy")
def _camera_rays(cam, xs, ys, d, t_near, t_far):
    """Unit directions ``d`` (W, 3), ``t_near`` and ``t_far`` of one image row, as
    :meth:`Camera.ray_directions` and :func:`reference.rays.primary_rays` compute them.
    ``xs`` holds ``x tan(fov/2) aspect`` per column, ``ys`` is ``y tan(fov/2)`` of the row.
    No query here: the loop is pure arithmetic, which the compiler vectorises."""
    near, far = cam[11], cam[12]
    for col in range(xs.shape[0]):
        dx = (cam[0] + xs[col] * cam[3]) + ys * cam[6]
        dy = (cam[1] + xs[col] * cam[4]) + ys * cam[7]
        dz = (cam[2] + xs[col] * cam[5]) + ys * cam[8]
        length = _norm3(dx, dy, dz)
        dx, dy, dz = dx / length, dy / length, dz / length
        cos_axis = (dx * cam[0] + dy * cam[1]) + dz * cam[2]
        t_near[col] = near / cos_axis
        t_far[col] = far / cos_axis - t_near[col]
        d[col, 0], d[col, 1], d[col, 2] = dx, dy, dz


@njit(nogil=True, cache=True, error_model="numpy")
def _surface_row(prim, u, v, d, corner, edge1, edge2, tri_normals, tri_magnitude, p, n, mag):
    """Hit points ``p``, camera-facing normals ``n`` and magnitudes ``mag`` of one row's
    hits, as :func:`reference.rays.surface_points` computes them (misses untouched)."""
    for col in range(prim.shape[0]):
        k = prim[col]
        if k < 0:
            continue
        uu, vv = np.float64(u[col]), np.float64(v[col])
        px = (edge1[k, 0] * uu + corner[k, 0]) + edge2[k, 0] * vv
        py = (edge1[k, 1] * uu + corner[k, 1]) + edge2[k, 1] * vv
        pz = (edge1[k, 2] * uu + corner[k, 2]) + edge2[k, 2] * vv
        nx, ny, nz = tri_normals[k, 0], tri_normals[k, 1], tri_normals[k, 2]
        side = -1.0 if (nx * d[col, 0] + ny * d[col, 1]) + nz * d[col, 2] > 0 else 1.0
        p[col, 0], p[col, 1], p[col, 2] = px, py, pz
        n[col, 0], n[col, 1], n[col, 2] = nx * side, ny * side, nz * side
        mag[col] = max(max(max(abs(px), abs(py)), abs(pz)), tri_magnitude[k])


@njit(nogil=True, cache=True, error_model="numpy")
def _shadow_row(light, prim, p, n, mag, receives, o, d, tfar):
    """One hard light's shadow rays from one row's hits, as
    :func:`reference.rays.hard_shadow_rays` makes them: ``receives`` (the point faces the
    light, inside its domain), and for those the offset origin ``o``, unit direction ``d``
    and distance ``tfar`` (float64, rounded to float32 when cast)."""
    kind = light[0]
    for col in range(prim.shape[0]):
        receives[col] = False
        if prim[col] < 0:
            continue
        px, py, pz = p[col, 0], p[col, 1], p[col, 2]
        nx, ny, nz = n[col, 0], n[col, 1], n[col, 2]
        if kind == DIRECTIONAL:
            lx, ly, lz = -light[4], -light[5], -light[6]
        else:
            ex, ey, ez = light[1] - px, light[2] - py, light[3] - pz
            dist = _norm3(ex, ey, ez)
            lx, ly, lz = ex / dist, ey / dist, ez / dist
        facing = (nx * lx + ny * ly) + nz * lz > 0.0
        if kind == SPOT:
            facing = facing and ((-lx * light[4] + -ly * light[5]) + -lz * light[6]) >= light[7]
        if not facing:
            continue
        receives[col] = True
        step = SHADOW_RAY_OFFSET_ULPS * np.float64(np.spacing(np.float32(mag[col])))
        ox, oy, oz = px + nx * step, py + ny * step, pz + nz * step
        if kind == DIRECTIONAL:
            tfar[col] = np.inf
        else:
            ex, ey, ez = light[1] - ox, light[2] - oy, light[3] - oz
            tfar[col] = _norm3(ex, ey, ez)
            lx, ly, lz = ex / tfar[col], ey / tfar[col], ez / tfar[col]
        o[col, 0], o[col, 1], o[col, 2] = ox, oy, oz
        d[col, 0], d[col, 1], d[col, 2] = lx, ly, lz


@njit(nogil=True, cache=True, error_model="numpy", inline="always")
def _light_row(light, k, first, prim, p, n, mag, queries, scratch, shadow_out):
    """Trace hard light ``k`` (its row ``light``) from one image row's hits and write its
    pixels ``first:first + W`` of ``shadow_out``; returns the shadow rays cast.

    ``prim``, ``p``, ``n`` and ``mag`` are the row's primitives, camera-relative points,
    camera-facing normals and magnitudes (as :func:`_surface_row` makes them);
    ``queries`` is ``(rtcIntersect1, rtcOccluded16, shadow scene, shadow_ids)``,
    ``scratch`` the ray and packet buffers and row buffers :func:`trace_band` allocates
    once, ``shadow_out`` the (L, n) visibility, receives, occluder distance and occluder
    primitive arrays. Any-hit queries sixteen receiving pixels at a time, the closest
    hit only for the blocked rays.
    """
    intersect_fn, occluded16_fn, scene_shadow, shadow_ids = queries
    f, fu, address, pf, pu, packet, valid, valid_address = scratch[:8]
    so, sd, stfar, lit, blocked, lanes = scratch[8:]
    visibility, receives, occluder_distance, occluder_primitive = shadow_out
    width = prim.shape[0]
    rays = 0
    _shadow_row(light, prim, p, n, mag, lit, so, sd, stfar)
    # Any-hit queries sixteen receiving pixels at a time.
    filled = 0
    for col in range(width + 1):
        if col < width and lit[col]:
            lanes[filled] = col
            set_lane(
                pf,
                pu,
                filled,
                np.float32(so[col, 0]),
                np.float32(so[col, 1]),
                np.float32(so[col, 2]),
                np.float32(sd[col, 0]),
                np.float32(sd[col, 1]),
                np.float32(sd[col, 2]),
                np.float32(stfar[col]),
            )
            filled += 1
        if filled == LANES or (col == width and filled > 0):
            for lane in range(LANES):
                valid[lane] = -1 if lane < filled else 0
            if scene_shadow != 0:  # no casters: nothing blocks (tfar stays)
                call4(occluded16_fn, valid_address, scene_shadow, packet, 0)
            for lane in range(filled):
                blocked[lanes[lane]] = pf[RAY_TFAR * LANES + lane] < 0.0
            filled = 0
    for col in range(width):
        i = first + col
        receives[k, i] = lit[col]
        occluder_distance[k, i] = np.nan
        occluder_primitive[k, i] = -1
        if not lit[col]:
            visibility[k, i] = np.nan if prim[col] < 0 else 0.0
            continue
        rays += 1
        visibility[k, i] = 1.0
        if not blocked[col]:
            continue
        # The closest hit (t_occ, the occluder) only for the blocked rays.
        set_ray(
            f,
            fu,
            np.float32(so[col, 0]),
            np.float32(so[col, 1]),
            np.float32(so[col, 2]),
            np.float32(sd[col, 0]),
            np.float32(sd[col, 1]),
            np.float32(sd[col, 2]),
            np.float32(stfar[col]),
        )
        blocker = closest_hit(intersect_fn, scene_shadow, f, fu, address)
        if blocker < 0:  # Embree's two queries disagree (a grazing ray): lit
            continue
        visibility[k, i] = 0.0
        occluder_distance[k, i] = f[RAY_TFAR]
        occluder_primitive[k, i] = shadow_ids[blocker] if shadow_ids.shape[0] else blocker
    return rays


@njit(nogil=True, cache=True, error_model="numpy")
def trace_band(
    intersect_fn,
    intersect16_fn,
    occluded16_fn,
    scene_all,
    scene_shadow,
    shadow_ids,
    cam,
    width,
    height,
    r0,
    r1,
    corner,
    edge1,
    edge2,
    tri_normals,
    tri_magnitude,
    origin,
    lights,
    primitive,
    position,
    normal,
    visibility,
    receives,
    occluder_distance,
    occluder_primitive,
    points,
    normals,
    magnitude,
    directions,
):
    """Trace rows ``r0:r1`` of the camera and every hard light; returns shadow rays per light.

    Outputs are per pixel of the band, row-major: ``primitive`` (n,) int32 (-1: missed),
    ``position`` (n, 3) float64 world (NaN: missed), ``normal`` (n, 3) float32 (NaN:
    missed), and per light ``l`` the rows ``visibility[l]`` float32 (NaN missed, 0 shadowed
    or not receiving, 1 lit), ``receives[l]`` bool, ``occluder_distance[l]`` float32 (NaN:
    none) and ``occluder_primitive[l]`` int32 (-1: none). ``points``, ``normals``,
    ``magnitude`` and ``directions`` receive the camera-relative surface points, their
    camera-facing normals, magnitudes and the ray directions (for area lights and mirrors)
    when they have ``n`` rows; pass empty arrays to skip them. ``shadow_ids`` maps the
    shadow scene's primitives to the soup's (empty: the identity). A scene pointer of 0
    stands for no triangles: its rays are not cast (camera rays miss, shadow rays reach
    the light).

    A row at a time: its rays are made in one loop and traced in the next, sixteen to a
    packet (camera rays side by side, then the receiving pixels' shadow rays), so that the
    arithmetic of many pixels overlaps instead of waiting on each query and Embree
    traverses its tree once for rays that run together. Packets give the same hits as
    single rays, bit for bit (``tests/test_reference_kernels.py`` checks them against
    embreex's single-ray loop on every built-in scene).
    """
    f, fu, address = ray_buffer()
    pf, pu, packet, valid, valid_address = packet_buffer()
    t, aspect = cam[9], cam[10]
    keep = points.shape[0] > 0
    xs = np.empty(width)
    for col in range(width):
        xs[col] = (2.0 * (col + 0.5) / width - 1.0) * t * aspect
    d, t_near, t_far = np.empty((width, 3)), np.empty(width), np.empty(width)
    prim = np.empty(width, np.int32)
    u, v = np.empty(width, np.float32), np.empty(width, np.float32)
    p, n, mag = np.empty((width, 3)), np.empty((width, 3)), np.empty(width)
    so, sd, stfar = np.empty((width, 3)), np.empty((width, 3)), np.empty(width)
    lit, blocked = np.empty(width, np.bool_), np.empty(width, np.bool_)
    lanes = np.empty(LANES, np.int64)
    rays = np.zeros(lights.shape[0], np.int64)
    queries = (intersect_fn, occluded16_fn, scene_shadow, shadow_ids)
    scratch = (f, fu, address, pf, pu, packet, valid, valid_address, so, sd, stfar, lit, blocked)
    scratch = scratch + (lanes,)
    shadow_out = (visibility, receives, occluder_distance, occluder_primitive)
    for row in range(r0, r1):
        first = (row - r0) * width
        _camera_rays(cam, xs, (1.0 - 2.0 * (row + 0.5) / height) * t, d, t_near, t_far)
        for start in range(0, width, LANES):  # the row's camera rays, sixteen at a time
            for k in range(LANES):
                col = start + k
                valid[k] = -1 if col < width else 0
                if col < width:
                    tn = t_near[col]
                    set_lane(
                        pf,
                        pu,
                        k,
                        np.float32(d[col, 0] * tn),
                        np.float32(d[col, 1] * tn),
                        np.float32(d[col, 2] * tn),
                        np.float32(d[col, 0]),
                        np.float32(d[col, 1]),
                        np.float32(d[col, 2]),
                        np.float32(t_far[col]),
                    )
            if scene_all != 0:  # no triangles: every ray misses (lanes stay invalid)
                call4(intersect16_fn, valid_address, scene_all, packet, 0)
            for k in range(min(LANES, width - start)):
                prim[start + k] = lane_primitive(pu, k)
                u[start + k], v[start + k] = pf[HIT_U * LANES + k], pf[HIT_V * LANES + k]
        _surface_row(prim, u, v, d, corner, edge1, edge2, tri_normals, tri_magnitude, p, n, mag)
        for col in range(width):
            i = first + col
            primitive[i] = prim[col]
            if prim[col] < 0:
                for c in range(3):
                    position[i, c] = np.nan
                    normal[i, c] = np.nan
                continue
            for c in range(3):
                position[i, c] = p[col, c] + origin[c]
                normal[i, c] = np.float32(n[col, c])
            if keep:
                for c in range(3):
                    points[i, c], normals[i, c], directions[i, c] = p[col, c], n[col, c], d[col, c]
                magnitude[i] = mag[col]
        for k in range(lights.shape[0]):
            rays[k] += _light_row(
                lights[k], k, first, prim, p, n, mag, queries, scratch, shadow_out
            )
    return rays


@njit(nogil=True, cache=True, error_model="numpy")
def shadow_band(
    intersect_fn,
    occluded16_fn,
    scene_shadow,
    shadow_ids,
    width,
    primitive,
    points,
    normals,
    magnitude,
    lights,
    visibility,
    receives,
    occluder_distance,
    occluder_primitive,
):
    """Trace the hard ``lights`` alone from hits :func:`trace_band` kept; returns shadow
    rays per light.

    The band's pixels, rows of ``width``: ``primitive`` as :func:`trace_band` wrote it,
    ``points``, ``normals`` and ``magnitude`` as it kept them (read only where
    ``primitive`` >= 0); outputs as :func:`trace_band`'s per-light ones. The same shadow
    rays row by row through the same code (:func:`_light_row`), so the same bits as
    tracing the whole frame again: a frame whose camera and geometry equal an earlier
    one's traces only the lights that moved (:mod:`reference.sequence`).
    """
    f, fu, address = ray_buffer()
    pf, pu, packet, valid, valid_address = packet_buffer()
    so, sd, stfar = np.empty((width, 3)), np.empty((width, 3)), np.empty(width)
    lit, blocked = np.empty(width, np.bool_), np.empty(width, np.bool_)
    lanes = np.empty(LANES, np.int64)
    rays = np.zeros(lights.shape[0], np.int64)
    queries = (intersect_fn, occluded16_fn, scene_shadow, shadow_ids)
    scratch = (f, fu, address, pf, pu, packet, valid, valid_address, so, sd, stfar, lit, blocked)
    scratch = scratch + (lanes,)
    shadow_out = (visibility, receives, occluder_distance, occluder_primitive)
    for first in range(0, primitive.shape[0], width):
        span = slice(first, first + width)
        prim, p, n, mag = primitive[span], points[span], normals[span], magnitude[span]
        for k in range(lights.shape[0]):
            rays[k] += _light_row(
                lights[k], k, first, prim, p, n, mag, queries, scratch, shadow_out
            )
    return rays


def addresses() -> tuple[int, int, int]:
    """``rtcIntersect1``, ``rtcIntersect16`` and ``rtcOccluded16``, for :func:`trace_band`'s
    first arguments."""
    address = embree().address
    return address["rtcIntersect1"], address["rtcIntersect16"], address["rtcOccluded16"]
