"""The ray-traced truth of one camera frame: what each pixel sees and which lights reach it.

:func:`trace_frame` composes the pieces: the primary rays and their surface points
(:mod:`reference.rays`, where the hit-point reconstruction and the shadow-ray offset are
written and argued once), hard lights (:mod:`reference.hard`), area lights
(:mod:`reference.area`) and mirrors (:mod:`reference.mirror`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from shadowproof.scenes.model import Scene, TriangleSoup

from .area import SoftLightVisibility, SoftSettings, soft_settings, trace_area_light
from .embree import RayCaster
from .hard import LightVisibility, trace_hard_light
from .mirror import trace_mirrors
from .rays import offset_origins, primary_rays, surface_points, triangle_table

__all__ = ["LightVisibility", "ReferenceFrame", "merge_bands", "offset_origins", "trace_frame"]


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
    origins, dirs, tfar = primary_rays(cam, rows=(r0, r1))
    hits = caster_all.intersect(origins, dirs, tfar)
    hit = hits.hit
    prim = np.where(hit, hits.primitive, -1).astype(np.int32)
    table = triangle_table(soup)
    seen = surface_points(table, hits, hit, dirs[hit])
    points, normals, magnitude = seen.points, seen.normals, seen.magnitude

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
                                           first_pixel=r0 * w)
                          if "soft_shadows" in scene.effects else None)
            continue
        lights.append(trace_hard_light(light, points, normals, magnitude, hit,
                                       caster_shadow, soup.origin, (h, w))
                      if "hard_shadows" in scene.effects else None)  # only what is called for
    mirror = None
    if "planar_reflections" in scene.effects:  # only what the scene calls for
        mirror = trace_mirrors(scene, caster_all, caster_shadow, soup, table, prim, points,
                               normals, dirs[hit], magnitude, (h, w))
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
