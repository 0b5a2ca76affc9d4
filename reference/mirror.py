"""The planar-reflection reference: mirror rays from every pixel that sees a mirror.

A pixel's primary hit is a *mirror* when its triangle belongs to an object whose material
has ``mirror = true``. From each such hit a mirror ray is traced: the primary direction
``d`` reflected about the mirror's geometric normal ``n`` (turned to face the camera),
``r = d - 2 (d . n) n``, a perfect specular bounce. Its origin is stepped off the mirror
with the same ULP-scaled normal offset as shadow rays (:func:`reference.rays.offset_origins`),
so the ray cannot hit the mirror it leaves.

The reflected surface is the first triangle that ray hits (every triangle: casters or not,
as for primary rays). When that triangle is itself a mirror and the scene allows more
bounces (``[reference] mirror_bounces``, default 1), the ray is reflected again; the record
keeps the surface the last traced ray hit, so with one bounce a mirror seen in a mirror is
recorded as that mirror. From each reflected point, shadow rays go to every hard light,
exactly as from primary hits (:func:`reference.hard.trace_hard_light`): the reflected
surface's visibility, whether it receives the light, and the occluder distance ``t_occ``
are what the ``reflected_`` hard-shadow metrics score.

Mirror rays have no far limit: the raster passes draw the mirrored scene with the camera's
near and far planes, whose depth along a folded path is not a ray distance, and no
built-in scene comes near its far plane. Area lights are not traced from reflected points:
soft shadows seen in a mirror are not simulated (their ``visibility`` there is NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowproof.scenes.model import Scene, TriangleSoup

from .embree import RayCaster
from .hard import LightVisibility, trace_hard_light
from .rays import TriangleTable, offset_origins, surface_points


@dataclass(eq=False)
class MirrorReflection:
    """What every mirror pixel reflects, for a band of rows or a whole frame.

    Arrays are (H, W, ...) so that :func:`reference.frame.merge_bands` can stack bands.

    Attributes
    ----------
    is_mirror : (H, W) bool
        The primary ray hit a mirror (the spec's ``reflection_pixels``).
    primitive_id : (H, W) int32
        Triangle the mirror ray hit (index into the scene's soup); -1 where it missed or
        the pixel is not a mirror.
    position : (H, W, 3) float64
        World-space reflected point; NaN where none.
    normal : (H, W, 3) float32
        Unit geometric normal of the reflected surface, turned towards the incoming mirror
        ray; NaN where none.
    bounces : (H, W) int8
        Mirror rays traced for the pixel (0 for non-mirror pixels).
    visibility : (H, W, L) float32
        Per scene light: 1 lit, 0 shadowed or not receiving, at the reflected point; NaN
        where there is no reflected point or the light is an area light.
    receives : (H, W, L) bool
        The reflected surface faces the light and lies in its domain.
    occluder_distance : (H, W, L) float32
        ``t_occ`` of the reflected point's shadow ray; NaN where unblocked.
    reflection_rays : int
        Mirror rays traced (all bounces).
    shadow_rays : int
        Shadow rays traced from reflected points.
    """

    is_mirror: np.ndarray
    primitive_id: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    bounces: np.ndarray
    visibility: np.ndarray
    receives: np.ndarray
    occluder_distance: np.ndarray
    reflection_rays: int
    shadow_rays: int

    #: The array fields, in the order the cache stores them.
    ARRAY_FIELDS = (
        "is_mirror",
        "primitive_id",
        "position",
        "normal",
        "bounces",
        "visibility",
        "receives",
        "occluder_distance",
    )

    def light(self, k: int) -> LightVisibility:
        """Light ``k``'s visibility at the reflected points, as a LightVisibility ((H, W) each;
        ``occluder_primitive`` is not kept for reflections and is -1)."""
        return LightVisibility(
            visibility=self.visibility[..., k],
            receives=self.receives[..., k],
            occluder_distance=self.occluder_distance[..., k],
            occluder_primitive=np.full(self.is_mirror.shape, -1, np.int32),
            shadow_rays=0,
        )


def mirror_triangles(scene: Scene, soup: TriangleSoup) -> np.ndarray:
    """(T,) bool: which soup triangles belong to a mirror object."""
    is_mirror_object = np.array([o.material.mirror for o in scene.objects], bool)
    return is_mirror_object[soup.object_index]


def trace_mirrors(
    scene: Scene,
    caster_all: RayCaster,
    caster_shadow: RayCaster,
    soup: TriangleSoup,
    table: TriangleTable,
    primitive: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    directions: np.ndarray,
    magnitude: np.ndarray,
    shape: tuple[int, int],
) -> MirrorReflection:
    """Trace mirror rays (and shadow rays from where they land) for one band of pixels.

    Parameters
    ----------
    table : TriangleTable
        ``reference.rays.triangle_table(soup)``.
    primitive : (H * W,) int32
        Primary hit triangle per pixel; -1 where the primary ray missed.
    points, normals : (N, 3) float64
        Camera-relative primary hit points and camera-facing unit normals of the ``N``
        pixels whose primary ray hit, in pixel order.
    directions : (N, 3) float64
        Their primary ray directions.
    magnitude : (N,) float64
        Largest coordinate magnitude per hit point (for the ray offset).
    shape : (H, W)
    """
    n_pixels = primitive.size
    hit = primitive >= 0
    is_mirror_tri = mirror_triangles(scene, soup)
    on_mirror = is_mirror_tri[primitive[hit]]
    is_mirror = np.zeros(n_pixels, bool)
    is_mirror[np.flatnonzero(hit)[on_mirror]] = True
    start = (points[on_mirror], normals[on_mirror], directions[on_mirror], magnitude[on_mirror])
    landing = _trace_bounces(
        caster_all,
        table,
        is_mirror_tri,
        np.flatnonzero(is_mirror),
        start,
        n_pixels=n_pixels,
        max_bounces=scene.reference.mirror_bounces,
    )
    visibility, receives, t_occ, shadow_rays = _reflected_lights(
        scene, landing, caster_shadow, soup.origin
    )

    h, w = shape
    lights = len(scene.lights)
    world = landing.position + soup.origin
    return MirrorReflection(
        is_mirror=is_mirror.reshape(h, w),
        primitive_id=landing.primitive.reshape(h, w),
        position=world.reshape(h, w, 3),
        normal=landing.normal.astype(np.float32).reshape(h, w, 3),
        bounces=landing.bounces.reshape(h, w),
        visibility=visibility.reshape(h, w, lights),
        receives=receives.reshape(h, w, lights),
        occluder_distance=t_occ.reshape(h, w, lights),
        reflection_rays=int(landing.rays),
        shadow_rays=int(shadow_rays),
    )


@dataclass(eq=False)
class _Landings:
    """Where each pixel's last mirror ray landed, per pixel of the band (camera-relative).

    Attributes
    ----------
    primitive : (P,) int32
        Triangle the last mirror ray hit; -1 where it missed or none was traced.
    position, normal : (P, 3) float64
        Camera-relative landing point and the unit geometric normal there, turned towards
        the incoming ray; NaN where none.
    magnitude : (P,) float64
        Largest coordinate magnitude of the landing point (for the shadow-ray offset).
    bounces : (P,) int8
        Mirror rays traced for the pixel.
    rays : int
        Mirror rays traced, all pixels and bounces.
    """

    primitive: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    magnitude: np.ndarray
    bounces: np.ndarray
    rays: int = 0


def _trace_bounces(
    caster_all: RayCaster,
    table: TriangleTable,
    is_mirror_tri: np.ndarray,
    pixel: np.ndarray,
    start: tuple,
    *,
    n_pixels: int,
    max_bounces: int,
) -> _Landings:
    """Mirror rays from the mirror pixels ``pixel`` (of ``n_pixels``), reflected again while
    they land on a mirror, ``max_bounces`` rays at most per pixel. ``start`` holds the
    pixels' primary hits: ``(points, normals, directions, magnitude)``."""
    refl_prim = np.full(n_pixels, -1, np.int32)
    refl_pos = np.full((n_pixels, 3), np.nan)
    refl_normal = np.full((n_pixels, 3), np.nan)
    bounces = np.zeros(n_pixels, np.int8)
    magnitude_out = np.zeros(n_pixels)

    p, n, d, mag = start
    rays = 0
    for bounce in range(max_bounces):
        if not len(pixel):
            break
        r = d - 2.0 * np.einsum("ij,ij->i", d, n)[:, None] * n
        r /= np.linalg.norm(r, axis=1, keepdims=True)
        o = offset_origins(p, n, mag)
        hits = caster_all.intersect(o, r, np.full(len(o), np.inf))
        rays += len(o)
        got = hits.hit
        bounces[pixel] = bounce + 1
        refl_prim[pixel] = -1
        refl_pos[pixel] = np.nan
        refl_normal[pixel] = np.nan
        landing = surface_points(table, hits, got, r[got])
        prim, hp, hn, hmag = landing.primitive, landing.points, landing.normals, landing.magnitude
        landed = pixel[got]
        refl_prim[landed] = prim
        refl_pos[landed] = hp
        refl_normal[landed] = hn
        magnitude_out[landed] = hmag
        again = is_mirror_tri[prim]
        pixel, p, n, d, mag = landed[again], hp[again], hn[again], r[got][again], hmag[again]
    return _Landings(refl_prim, refl_pos, refl_normal, magnitude_out, bounces, rays)


def _reflected_lights(scene: Scene, landing: _Landings, caster_shadow: RayCaster, origin):
    """Shadow rays from the landing points to every hard light: ``(visibility, receives,
    occluder_distance, shadow_rays)``, the arrays (P, L) (NaN, False and NaN for area
    lights and where nothing was reflected)."""
    n_pixels = len(landing.primitive)
    reflected = landing.primitive >= 0
    lights = len(scene.lights)
    visibility = np.full((n_pixels, lights), np.nan, np.float32)
    receives = np.zeros((n_pixels, lights), bool)
    t_occ = np.full((n_pixels, lights), np.nan, np.float32)
    shadow_rays = 0
    for k, light in enumerate(scene.lights):
        if light.is_area:
            continue  # soft shadows in mirrors: not simulated (module docstring)
        lv = trace_hard_light(
            light,
            landing.position[reflected],
            landing.normal[reflected],
            landing.magnitude[reflected],
            reflected,
            caster_shadow,
            origin,
            (n_pixels,),
        )
        visibility[:, k], receives[:, k], t_occ[:, k] = (
            lv.visibility,
            lv.receives,
            lv.occluder_distance,
        )
        shadow_rays += lv.shadow_rays
    return visibility, receives, t_occ, shadow_rays
