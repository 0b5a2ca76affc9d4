"""Tracing a frame in bands of rows across threads.

Every band is traced end to end by :func:`reference.frame.trace_rows` over the same soup
and Embree scenes (built once, before the bands start), straight into its rows of the
frame's arrays; the bands' area-light and mirror records are stacked as
:func:`reference.frame.merge_bands` stacks them. Each pixel's result depends only on the pixel (and,
for area lights, on its index in the whole image), so a frame traced in bands is
bit-identical to one traced whole (``tests/test_hard_cases.py``, ``test_soft_shadows.py``,
``test_reflections.py``).
"""

from __future__ import annotations

from concurrent.futures import Executor

import numpy as np

from shadowproof.scenes.model import Scene

from .area import soft_settings
from .embree import RayCaster
from .frame import (
    FrameArrays,
    ReferenceFrame,
    assemble,
    hard_lights,
    merge_records,
    trace_frame,
    trace_rows,
)
from .rays import triangle_table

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


def trace_parallel(scene: Scene, pool: Executor | None, workers: int, soft=None) -> ReferenceFrame:
    """Trace ``scene`` in row bands on ``pool`` (``workers`` threads) into one frame.

    ``soft``: area-light sampling settings (``reference.area.SoftSettings``; default from
    the scene)."""
    soup, everything, shadow = casters_for(scene)
    cam = scene.camera
    h, w = cam.height, cam.width
    if pool is None or workers <= 1 or w * h < PARALLEL_MIN_PIXELS:
        return trace_frame(scene, everything, shadow, soup, soft=soft)
    soft = soft or soft_settings(scene.reference)
    table = pool.submit(triangle_table, soup)  # beside the BVH builds
    everything.scene_pointer(), shadow.scene_pointer()  # built once, before the bands
    table = table.result()
    arrays = FrameArrays.empty(h * w, len(hard_lights(scene)))
    edges = np.linspace(0, h, workers * BANDS_PER_WORKER + 1).round().astype(int)
    bands = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    futures = [
        pool.submit(
            trace_rows,
            scene,
            everything,
            shadow,
            soup,
            table,
            band,
            arrays.pixels(band[0] * w, band[1] * w),
            soft,
        )
        for band in bands
    ]
    results = [f.result() for f in futures]
    rays = np.sum([r[0] for r in results], axis=0, dtype=np.int64)
    # Area-light and mirror records are per band: stacked as merge_bands stacks them.
    records = [merge_records([r[1][k] for r in results]) for k in range(len(scene.lights))]
    mirror = merge_records([r[2] for r in results])
    return assemble(scene, arrays, (h, w), rays, records, mirror)
