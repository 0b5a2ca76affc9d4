"""Tracing a frame in bands of rows across threads.

Every band is traced end to end by :func:`reference.frame.trace_rows` over the same soup
and Embree scenes, built once before the bands start (:class:`Geometry`, which the frames
of a sequence with the same soup share: :mod:`reference.sequence`), straight into its
rows of the frame's arrays; the bands' area-light and mirror records are stacked as
:func:`reference.frame.merge_bands` stacks them. Each pixel's result depends only on the
pixel (and, for area lights, on its index in the whole image), so a frame traced in bands
is bit-identical to one traced whole (``tests/test_hard_cases.py``,
``test_soft_shadows.py``, ``test_reflections.py``).
"""

from __future__ import annotations

from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from shadowproof.scenes.model import Scene, TriangleSoup

from .area import SoftSettings, soft_settings
from .embree import RayCaster
from .frame import (
    FrameArrays,
    KeptPoints,
    ReferenceFrame,
    assemble,
    hard_lights,
    merge_records,
    trace_rows,
)
from .rays import TriangleTable, triangle_table

#: Bands per worker: several, so a band of cheap sky rows does not idle a core.
BANDS_PER_WORKER = 8
#: Below this many pixels a frame is traced whole in the calling thread: the bands'
#: per-band work (their row buffers, a task each) would cost more than the overlap gains.
PARALLEL_MIN_PIXELS = 1 << 14


def casters_for(scene: Scene):
    """The scene's soup and its two ray casters: every triangle, and the shadow casters.

    When every triangle casts shadows the two are one caster (one BVH build): the same
    triangles in the same order, so the same hits and primitive IDs.
    """
    soup = scene.camera_relative_soup()
    everything = RayCaster(soup.triangles)
    if soup.casts_shadows.all():
        return soup, everything, everything
    return (
        soup,
        everything,
        RayCaster(soup.caster_triangles, primitive_ids=np.flatnonzero(soup.casts_shadows)),
    )


@dataclass(eq=False)
class Geometry:
    """What every frame of the same camera-relative soup shares: the soup, its two ray
    casters (their Embree BVHs built) and its triangle table."""

    soup: TriangleSoup
    everything: RayCaster
    shadow: RayCaster
    table: TriangleTable


def build_geometry(scene: Scene, pool: Executor | None = None) -> Geometry:
    """``scene``'s soup, casters and triangle table, the BVHs built (the table made on
    ``pool`` beside the builds, when there is one)."""
    soup, everything, shadow = casters_for(scene)
    table = pool.submit(triangle_table, soup) if pool is not None else None
    everything.scene_pointer(), shadow.scene_pointer()  # built once, before the bands
    table = table.result() if table is not None else triangle_table(soup)
    return Geometry(soup, everything, shadow, table)


def row_bands(scene: Scene, pool: Executor | None, workers: int) -> list[tuple[int, int]]:
    """The bands of image rows a frame of ``scene`` is traced in: one, in the calling
    thread, without a pool or for a small frame; else :data:`BANDS_PER_WORKER` a worker."""
    h, w = scene.camera.height, scene.camera.width
    if pool is None or workers <= 1 or w * h < PARALLEL_MIN_PIXELS:
        return [(0, h)]
    edges = np.linspace(0, h, workers * BANDS_PER_WORKER + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def run_bands(pool: Executor | None, task, bands: list) -> list:
    """``task(band)`` of every band, on ``pool`` when there are several, in band order."""
    if pool is None or len(bands) == 1:
        return [task(band) for band in bands]
    return [f.result() for f in [pool.submit(task, band) for band in bands]]


def trace_bands(
    scene: Scene,
    geometry: Geometry,
    pool: Executor | None,
    workers: int,
    soft: SoftSettings,
    kept: KeptPoints | None = None,
) -> ReferenceFrame:
    """Trace ``scene`` over ``geometry`` in row bands on ``pool`` into one frame.

    ``kept``: when given, (H W) pixels' room for the frame's surface points
    (:func:`reference.frame.trace_rows`)."""
    cam = scene.camera
    h, w = cam.height, cam.width
    arrays = FrameArrays.empty(h * w, len(hard_lights(scene)))

    def band_task(band):
        start, stop = band[0] * w, band[1] * w
        return trace_rows(
            scene,
            geometry.everything,
            geometry.shadow,
            geometry.soup,
            geometry.table,
            band,
            arrays.pixels(start, stop),
            soft,
            kept.pixels(start, stop) if kept is not None else None,
        )

    results = run_bands(pool, band_task, row_bands(scene, pool, workers))
    rays = np.sum([r[0] for r in results], axis=0, dtype=np.int64)
    if len(results) == 1:
        records, mirror = results[0][1], results[0][2]
    else:  # area-light and mirror records are per band: stacked as merge_bands stacks them
        records = [merge_records([r[1][k] for r in results]) for k in range(len(scene.lights))]
        mirror = merge_records([r[2] for r in results])
    return assemble(scene, arrays, (h, w), rays, records, mirror)


def trace_parallel(scene: Scene, pool: Executor | None, workers: int, soft=None) -> ReferenceFrame:
    """Trace ``scene`` in row bands on ``pool`` (``workers`` threads) into one frame.

    ``soft``: area-light sampling settings (``reference.area.SoftSettings``; default from
    the scene)."""
    soft = soft or soft_settings(scene.reference)
    return trace_bands(scene, build_geometry(scene, pool), pool, workers, soft)
