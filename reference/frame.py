"""The ray-traced truth of one camera frame: what each pixel sees and which lights reach it.

Everything is traced camera-relative (the eye at the origin, geometry rebased in float64
before rounding to float32), so a scene far from the world origin traces exactly like the
same scene near it.

Shadow-ray origins (the self-intersection problem)
--------------------------------------------------
A shadow ray that starts exactly on its surface may hit that surface again through
rounding: false self-shadowing ("ray-tracing acne"), worst at grazing light. We

1. recompute the hit point from the barycentrics in float64 (not ``o + t d``, whose error
   grows with the hit distance ``t``), and
2. push it off the surface along the geometric normal, on the side the light is on, by
   ``SHADOW_RAY_OFFSET_ULPS`` float32 ULPs of the largest coordinate magnitude involved:
   the point itself and the vertices of its triangle.

Embree's float32 ray-triangle test is exact up to a few ULPs of the coordinates it works
with, so a step of many ULPs of the largest of them always lands on the lit side, at any
scene scale, while staying far below any real occluder distance (about 4e-6 of the
coordinate magnitude). This follows Wächter and Binder, "A Fast and Robust Method for
Avoiding Self-Intersection" (Ray Tracing Gems, ch. 6), with the triangle's own vertices
added to the magnitude, which that method (built for tracers that keep hit points in
object space) leaves out.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from shadowproof.scenes.model import Light, Scene, TriangleSoup

from .area import SoftLightVisibility, SoftSettings, soft_settings, trace_area_light
from .embree import RayCaster

#: Normal offset of shadow-ray origins, in float32 ULPs of the largest coordinate involved.
SHADOW_RAY_OFFSET_ULPS = 32.0


@dataclass(eq=False)
class LightVisibility:
    """Visibility of one hard light, per pixel.

    Attributes
    ----------
    visibility : (H, W) float32
        1 lit, 0 shadowed or not receiving; NaN where the primary ray missed.
    receives : (H, W) bool
        The seen surface faces the light (``N . L > 0``) and lies inside its domain.
    occluder_distance : (H, W) float32
        ``t_occ``: distance along the shadow ray to the first occluder; NaN where none.
    occluder_primitive : (H, W) int32
        The triangle that blocks the light; -1 where none.
    shadow_rays : int
    """

    visibility: np.ndarray
    receives: np.ndarray
    occluder_distance: np.ndarray
    occluder_primitive: np.ndarray
    shadow_rays: int


@dataclass(eq=False)
class ReferenceFrame:
    """Primary hits and per-light visibility of a scene's camera.

    Attributes
    ----------
    primitive_id : (H, W) int32
        Index of the seen triangle in the scene's soup; -1 where the ray missed.
    position : (H, W, 3) float64
        World-space hit point; NaN where the ray missed.
    normal : (H, W, 3) float32
        Unit geometric normal, turned to face the camera; NaN where missed.
    lights : list, one per scene light
        LightVisibility for hard lights, SoftLightVisibility for area lights (None for an
        area light when the scene does not simulate ``soft_shadows``).
    primary_rays : int
    reference_ms : float
        Wall time it took to trace this frame.
    mirror : MirrorReflection or None
        What mirror pixels reflect (:mod:`reference.mirror`); None when the scene does not
        simulate ``planar_reflections``.
    """

    primitive_id: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    lights: list
    primary_rays: int
    reference_ms: float = 0.0
    cache: dict = field(default_factory=dict)
    mirror: object = None

    @property
    def reflection_rays(self) -> int:
        return int(self.mirror.reflection_rays) if self.mirror is not None else 0

    @property
    def hit(self) -> np.ndarray:
        return self.primitive_id >= 0

    @property
    def shadow_rays(self) -> int:
        return int(sum(lv.shadow_rays for lv in self.lights if lv is not None))

    @property
    def area_light_samples(self) -> int:
        return int(sum(lv.area_light_samples for lv in self.lights
                       if isinstance(lv, SoftLightVisibility)))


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


def _light_directions(light: Light, points: np.ndarray, origin: np.ndarray):
    """Unit directions to a hard light and the distance to it, per point (camera-relative)."""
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
    facing = np.einsum("ij,ij->i", normals, to_light) > 0.0
    if light.type == "spot":
        cos_cone = np.cos(np.radians(light.cone_half_angle))
        axis = np.asarray(light.direction, np.float64)
        facing &= np.einsum("ij,j->i", -to_light, axis) >= cos_cone
    return facing


def trace_frame(scene: Scene, caster_all: RayCaster, caster_shadow: RayCaster,
                soup: TriangleSoup, rows: tuple[int, int] | None = None,
                soft: SoftSettings | None = None) -> ReferenceFrame:
    """Trace primary rays and shadow rays of every light for ``scene``'s camera.

    ``caster_all`` holds every triangle (primitive IDs index ``soup``); ``caster_shadow``
    holds the triangles that cast shadows. ``rows = (start, stop)`` traces only that band
    of image rows (see :func:`merge_bands`). ``soft`` says how area lights are sampled
    (default: from ``scene.reference``; see :mod:`reference.area`).
    """
    start = time.perf_counter()
    cam = scene.camera
    r0, r1 = rows or (0, cam.height)
    h, w = r1 - r0, cam.width
    dirs = cam.ray_directions(rows=(r0, r1)).reshape(-1, 3)
    f, _, _ = cam.basis()
    cos_axis = dirs @ f
    # The raster passes clip at the near and far planes (view depth), so the reference
    # searches exactly that slab of each ray: from depth `near` to depth `far`.
    t_near = cam.near / cos_axis
    t_far = cam.far / cos_axis - t_near
    hits = caster_all.intersect(dirs * t_near[:, None], dirs, t_far)
    hit = hits.hit
    prim = np.where(hit, hits.primitive, -1).astype(np.int32)

    seen = prim[hit]
    tri = soup.triangles[seen].astype(np.float64)
    u = hits.u[hit].astype(np.float64)[:, None]
    v = hits.v[hit].astype(np.float64)[:, None]
    points = tri[:, 0] + u * (tri[:, 1] - tri[:, 0]) + v * (tri[:, 2] - tri[:, 0])
    normals = soup.normals[seen].astype(np.float64)
    normals *= np.where(np.einsum("ij,ij->i", normals, dirs[hit]) > 0, -1.0, 1.0)[:, None]
    triangle_magnitude = np.abs(soup.triangles).max(axis=(1, 2))
    magnitude = np.maximum(np.abs(points).max(axis=1), triangle_magnitude[seen])

    position = np.full((h * w, 3), np.nan)
    position[hit] = points + soup.origin
    normal = np.full((h * w, 3), np.nan, np.float32)
    normal[hit] = normals

    lights = []
    soft = soft or soft_settings(scene.reference)
    for k, light in enumerate(scene.lights):
        if light.is_area:
            lights.append(trace_area_light(light, k, points, normals, magnitude, hit,
                                           caster_shadow, soup.origin, (h, w), soft,
                                           offset_origins, first_pixel=r0 * w)
                          if "soft_shadows" in scene.effects else None)
            continue
        lights.append(_trace_hard_light(light, points, normals, magnitude, hit,
                                        caster_shadow, soup.origin, (h, w))
                      if "hard_shadows" in scene.effects else None)  # only what is called for
    mirror = None
    if "planar_reflections" in scene.effects:  # only what the scene calls for
        from .mirror import trace_mirrors  # imports this module: import when needed
        mirror = trace_mirrors(scene, caster_all, caster_shadow, soup, prim, points, normals,
                               dirs[hit], magnitude, (h, w))
    return ReferenceFrame(
        primitive_id=prim.reshape(h, w),
        position=position.reshape(h, w, 3),
        normal=normal.reshape(h, w, 3),
        lights=lights,
        primary_rays=h * w,
        reference_ms=(time.perf_counter() - start) * 1e3,
        mirror=mirror,
    )


def merge_bands(bands: list) -> ReferenceFrame:
    """Stack frames traced for consecutive row bands into one frame.

    Array fields are concatenated along the rows, integer counters added; per-light records
    (any dataclass of arrays and counters) are merged the same way.
    """
    def merge(records):
        if records[0] is None:
            return None
        values = {}
        for f in dataclasses.fields(records[0]):
            parts = [getattr(r, f.name) for r in records]
            if isinstance(parts[0], np.ndarray):
                values[f.name] = np.concatenate(parts, axis=0)
            elif isinstance(parts[0], (int, np.integer)):
                values[f.name] = int(sum(parts))
            elif isinstance(parts[0], float):
                values[f.name] = max(parts)
            else:
                values[f.name] = parts[0]
        return type(records[0])(**values)

    first = bands[0]
    lights = [merge([b.lights[k] for b in bands]) for k in range(len(first.lights))]
    return ReferenceFrame(
        primitive_id=np.concatenate([b.primitive_id for b in bands]),
        position=np.concatenate([b.position for b in bands]),
        normal=np.concatenate([b.normal for b in bands]),
        lights=lights,
        primary_rays=int(sum(b.primary_rays for b in bands)),
        mirror=merge([b.mirror for b in bands]),
    )


def _trace_hard_light(light, points, normals, magnitude, hit, caster, origin, shape):
    to_light, dist = _light_directions(light, points, origin)
    receives = receives_light(light, normals, to_light)
    o = offset_origins(points[receives], normals[receives], magnitude[receives])
    if light.type == "directional":
        d, tmax = to_light[receives], np.full(len(o), np.inf)
    else:
        delta = (np.asarray(light.position, np.float64) - origin) - o
        tmax = np.linalg.norm(delta, axis=1)
        d = delta / tmax[:, None]
    shadow = caster.intersect(o, d, tmax)
    n = hit.size
    vis = np.full(n, np.nan, np.float32)
    vis[hit] = 0.0
    rec = np.zeros(n, bool)
    rec_idx = np.flatnonzero(hit)[receives]
    rec[rec_idx] = True
    vis[rec_idx] = np.where(shadow.hit, 0.0, 1.0)
    t_occ = np.full(n, np.nan, np.float32)
    t_occ[rec_idx] = np.where(shadow.hit, shadow.distance, np.nan)
    occ_prim = np.full(n, -1, np.int32)
    occ_prim[rec_idx] = shadow.primitive
    return LightVisibility(vis.reshape(shape), rec.reshape(shape), t_occ.reshape(shape),
                           occ_prim.reshape(shape), int(len(o)))
