"""Tracing a frame in bands of rows across threads.

Every band is traced end to end by :func:`reference.frame.trace_frame` over the same soup
and Embree scenes (built once, before the bands start), and the bands are stacked by
:func:`reference.frame.merge_bands`. Each pixel's result depends only on the pixel (and,
for area lights, on its index in the whole image), so a frame traced in bands is
bit-identical to one traced whole (``tests/test_hard_cases.py``, ``test_soft_shadows.py``,
``test_reflections.py``).
"""

from __future__ import annotations

from concurrent.futures import Executor

import numpy as np

from shadowproof.scenes.model import Scene

from .embree import RayCaster
from .frame import ReferenceFrame, merge_bands, trace_frame

#: Bands per worker: more than one, so a band of cheap sky rows does not idle a core.
BANDS_PER_WORKER = 2
#: Below this many pixels a frame is traced whole in the calling thread: the bands'
#: per-band work (a triangle table each) would cost more than the overlap gains.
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
    return soup, everything, RayCaster(soup.caster_triangles,
                                       primitive_ids=np.flatnonzero(soup.casts_shadows))


def trace_parallel(scene: Scene, pool: Executor | None, workers: int,
                   soft=None) -> ReferenceFrame:
    """Trace ``scene`` in row bands on ``pool`` (``workers`` threads) and merge them.

    ``soft``: area-light sampling settings (``reference.area.SoftSettings``; default from
    the scene)."""
    soup, everything, shadow = casters_for(scene)
    h = scene.camera.height
    if pool is None or workers <= 1 or scene.camera.width * h < PARALLEL_MIN_PIXELS:
        return trace_frame(scene, everything, shadow, soup, soft=soft)
    edges = np.linspace(0, h, workers * BANDS_PER_WORKER + 1).round().astype(int)
    futures = [pool.submit(trace_frame, scene, everything, shadow, soup, (int(a), int(b)), soft)
               for a, b in zip(edges[:-1], edges[1:]) if b > a]
    return merge_bands([f.result() for f in futures])
