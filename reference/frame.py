"""The ray-traced truth of one camera frame: what each pixel sees and which lights reach it.

:func:`trace_frame` composes the pieces: the primary rays, their surface points and the
hard lights' shadow rays in one pass per pixel (:mod:`reference.kernels`, the per-pixel
form of :mod:`reference.rays` and :mod:`reference.hard`, where the hit-point reconstruction
and the shadow-ray offset are written and argued once), then area lights
(:mod:`reference.area`) and mirrors (:mod:`reference.mirror`) from the surface points.
:func:`trace_rows` fills rows of arrays that may belong to a larger frame
(:mod:`reference.parallel` has threads fill one frame's arrays band by band).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from shadowproof.scenes.model import Effect, Scene, TriangleSoup

from .area import SoftLightVisibility, SoftSettings, soft_settings, trace_area_light
from .embree import RayCaster
from .hard import LightVisibility
from .mirror import trace_mirrors
from .rays import offset_origins, triangle_table

__all__ = [
    "FrameArrays",
    "KeptPoints",
    "LightVisibility",
    "ReferenceFrame",
    "assemble",
    "merge_bands",
    "offset_origins",
    "trace_frame",
    "trace_rows",
]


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
        return int(
            sum(lv.area_light_samples for lv in self.lights if isinstance(lv, SoftLightVisibility))
        )


@dataclass(eq=False)
class FrameArrays:
    """The per-pixel arrays :func:`reference.kernels.trace_band` fills, for ``rows`` rows
    of ``width`` pixels and ``lights`` hard lights (row-major, flat over pixels)."""

    primitive: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    visibility: np.ndarray
    receives: np.ndarray
    occluder_distance: np.ndarray
    occluder_primitive: np.ndarray

    @classmethod
    def empty(cls, pixels: int, lights: int) -> FrameArrays:
        return cls(
            primitive=np.empty(pixels, np.int32),
            position=np.empty((pixels, 3)),
            normal=np.empty((pixels, 3), np.float32),
            visibility=np.empty((lights, pixels), np.float32),
            receives=np.empty((lights, pixels), bool),
            occluder_distance=np.empty((lights, pixels), np.float32),
            occluder_primitive=np.empty((lights, pixels), np.int32),
        )

    def pixels(self, start: int, stop: int) -> FrameArrays:
        """Views of pixels ``start:stop``."""
        span = slice(start, stop)
        return FrameArrays(
            self.primitive[span],
            self.position[span],
            self.normal[span],
            self.visibility[:, span],
            self.receives[:, span],
            self.occluder_distance[:, span],
            self.occluder_primitive[:, span],
        )


@dataclass(eq=False)
class KeptPoints:
    """What :func:`reference.kernels.trace_band` keeps of each pixel's hit, for the work
    that starts from the surface points (area lights, mirrors, and the shadow rays of a
    later frame that shares the camera: :mod:`reference.sequence`); row-major, flat over
    pixels, written only where the primary ray hit.

    Attributes
    ----------
    points : (n, 3) float64
        Camera-relative surface point.
    normals : (n, 3) float64
        Unit geometric normal, turned to face the camera.
    magnitude : (n,) float64
        Largest coordinate magnitude of the point and its triangle (:mod:`reference.rays`).
    directions : (n, 3) float64
        Unit direction of the primary ray.
    """

    points: np.ndarray
    normals: np.ndarray
    magnitude: np.ndarray
    directions: np.ndarray

    @classmethod
    def empty(cls, pixels: int) -> KeptPoints:
        """Room for ``pixels`` pixels (0: keep nothing)."""
        return cls(
            np.empty((pixels, 3)), np.empty((pixels, 3)), np.empty(pixels), np.empty((pixels, 3))
        )

    def pixels(self, start: int, stop: int) -> KeptPoints:
        """Views of pixels ``start:stop``."""
        span = slice(start, stop)
        return KeptPoints(
            self.points[span], self.normals[span], self.magnitude[span], self.directions[span]
        )


def shadow_primitive_ids(caster_shadow: RayCaster) -> np.ndarray:
    """The soup index of each of the shadow caster's triangles, as the kernels take it
    (empty: the identity, when every triangle casts shadows)."""
    if caster_shadow.primitive_ids is not None:
        return caster_shadow.primitive_ids
    return np.zeros(0, np.int64)


def hard_lights(scene: Scene) -> list[int]:
    """Indices of the scene's lights the hard reference traces (none unless the scene
    simulates ``hard_shadows``)."""
    if Effect.HARD_SHADOWS not in scene.effects:
        return []
    return [k for k, light in enumerate(scene.lights) if not light.is_area]


def traced_effects(scene: Scene) -> tuple[list[int], list[int], bool]:
    """The hard lights, the area lights and whether mirrors are traced: only what the
    scene calls for."""
    hard = hard_lights(scene)
    area = [
        k
        for k, light in enumerate(scene.lights)
        if light.is_area and Effect.SOFT_SHADOWS in scene.effects
    ]
    mirrors = Effect.PLANAR_REFLECTIONS in scene.effects
    return hard, area, mirrors


def trace_rows(
    scene: Scene,
    caster_all: RayCaster,
    caster_shadow: RayCaster,
    soup: TriangleSoup,
    table,
    rows: tuple[int, int],
    out: FrameArrays,
    soft: SoftSettings,
    kept: KeptPoints | None = None,
) -> tuple[np.ndarray, list, object]:
    """Trace image rows ``rows`` into ``out`` (arrays of exactly those pixels).

    Returns the shadow rays per hard light (:func:`hard_lights`), and the band's records of
    the scene's area lights (one per scene light, None for hard ones) and mirrors.
    ``kept``, when given, receives the band's surface points (:class:`KeptPoints` of
    exactly those pixels); otherwise they are kept only while area lights or mirrors need
    them.
    """
    cam = scene.camera
    r0, r1 = rows
    h, w = r1 - r0, cam.width
    hard, area, mirrors = traced_effects(scene)
    if kept is None:
        kept = KeptPoints.empty(h * w if (area or mirrors) else 0)
    points, normals, magnitude, directions = (
        kept.points,
        kept.normals,
        kept.magnitude,
        kept.directions,
    )
    from . import kernels  # numba: imported when a frame is first traced

    intersect_fn, intersect16_fn, occluded16_fn = kernels.addresses()
    shadow_ids = shadow_primitive_ids(caster_shadow)
    rays = kernels.trace_band(
        intersect_fn,
        intersect16_fn,
        occluded16_fn,
        caster_all.scene_pointer(),
        caster_shadow.scene_pointer(),
        shadow_ids,
        kernels.camera_row(cam),
        w,
        cam.height,
        r0,
        r1,
        table.corner,
        table.edge1,
        table.edge2,
        table.normals,
        table.magnitude,
        soup.origin,
        kernels.light_rows([scene.lights[k] for k in hard], soup.origin),
        out.primitive,
        out.position,
        out.normal,
        out.visibility,
        out.receives,
        out.occluder_distance,
        out.occluder_primitive,
        points,
        normals,
        magnitude,
        directions,
    )
    if not (area or mirrors):
        return rays, [None] * len(scene.lights), None
    records, mirror = _trace_kept_points(
        scene,
        caster_all,
        caster_shadow,
        soup,
        table,
        out,
        soft=soft,
        area=area,
        mirrors=mirrors,
        kept=(points, normals, magnitude, directions),
        shape=(h, w),
        first_row=r0,
    )
    return rays, records, mirror


def _trace_kept_points(
    scene: Scene,
    caster_all: RayCaster,
    caster_shadow: RayCaster,
    soup: TriangleSoup,
    table,
    out: FrameArrays,
    *,
    soft: SoftSettings,
    area: list[int],
    mirrors: bool,
    kept: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    shape: tuple[int, int],
    first_row: int,
) -> tuple[list, object]:
    """The band's records of the area lights ``area`` and of its mirrors, traced from
    the hit points the band kernel kept.

    ``kept`` is the points, normals, magnitudes and directions the kernel wrote for every
    pixel of the band. Returns a record per scene light (None but for ``area``'s) and the
    mirrors' record (None unless ``mirrors``).
    """
    points, normals, magnitude, directions = kept
    h, w = shape
    records = [None] * len(scene.lights)
    mirror = None
    hit = out.primitive >= 0
    points, normals, magnitude = points[hit], normals[hit], magnitude[hit]
    for k in area:
        records[k] = trace_area_light(
            scene.lights[k],
            k,
            points,
            normals,
            magnitude,
            hit,
            caster_shadow,
            soup.origin,
            (h, w),
            soft,
            first_pixel=first_row * w,
        )
    if mirrors:
        mirror = trace_mirrors(
            scene,
            caster_all,
            caster_shadow,
            soup,
            table,
            out.primitive,
            points,
            normals,
            directions[hit],
            magnitude,
            (h, w),
        )
    return records, mirror


def assemble(
    scene: Scene,
    arrays: FrameArrays,
    shape: tuple[int, int],
    rays: np.ndarray,
    records: list,
    mirror,
) -> ReferenceFrame:
    """A :class:`ReferenceFrame` of ``shape`` (H, W) pixels from its traced arrays."""
    h, w = shape
    lights = list(records)
    for row, k in enumerate(hard_lights(scene)):
        lights[k] = LightVisibility(
            arrays.visibility[row].reshape(h, w),
            arrays.receives[row].reshape(h, w),
            arrays.occluder_distance[row].reshape(h, w),
            arrays.occluder_primitive[row].reshape(h, w),
            int(rays[row]),
        )
    return ReferenceFrame(
        primitive_id=arrays.primitive.reshape(h, w),
        position=arrays.position.reshape(h, w, 3),
        normal=arrays.normal.reshape(h, w, 3),
        lights=lights,
        primary_rays=h * w,
        mirror=mirror,
    )


def trace_frame(
    scene: Scene,
    caster_all: RayCaster,
    caster_shadow: RayCaster,
    soup: TriangleSoup,
    rows: tuple[int, int] | None = None,
    soft: SoftSettings | None = None,
    table=None,
) -> ReferenceFrame:
    """Trace primary rays and shadow rays of every light for ``scene``'s camera.

    ``caster_all`` holds every triangle (primitive IDs index ``soup``); ``caster_shadow``
    holds the triangles that cast shadows. ``rows = (start, stop)`` traces only that band
    of image rows (see :func:`merge_bands`). ``soft`` says how area lights are sampled
    (default: from ``scene.reference``; see :mod:`reference.area`). ``table`` is the soup's
    :func:`~reference.rays.triangle_table` when the caller keeps one (one per scene for
    many bands); default: made here.
    """
    start = time.perf_counter()
    cam = scene.camera
    r0, r1 = rows or (0, cam.height)
    arrays = FrameArrays.empty((r1 - r0) * cam.width, len(hard_lights(scene)))
    table = triangle_table(soup) if table is None else table
    rays, records, mirror = trace_rows(
        scene,
        caster_all,
        caster_shadow,
        soup,
        table,
        (r0, r1),
        arrays,
        soft or soft_settings(scene.reference),
    )
    frame = assemble(scene, arrays, (r1 - r0, cam.width), rays, records, mirror)
    frame.reference_ms = (time.perf_counter() - start) * 1e3
    return frame


def merge_records(records: list):
    """Stack records of consecutive row bands (any dataclass of arrays and counters: a
    light's visibility, a mirror record): arrays concatenated along the rows, integer
    counters added, float ones (times) their maximum; None stays None."""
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


def merge_bands(bands: list) -> ReferenceFrame:
    """Stack frames traced for consecutive row bands into one frame.

    Array fields are concatenated along the rows, integer counters added; per-light records
    (any dataclass of arrays and counters) are merged the same way.
    """
    first = bands[0]
    lights = [merge_records([b.lights[k] for b in bands]) for k in range(len(first.lights))]
    return ReferenceFrame(
        primitive_id=np.concatenate([b.primitive_id for b in bands]),
        position=np.concatenate([b.position for b in bands]),
        normal=np.concatenate([b.normal for b in bands]),
        lights=lights,
        primary_rays=int(sum(b.primary_rays for b in bands)),
        mirror=merge_records([b.mirror for b in bands]),
    )
