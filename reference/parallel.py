"""Tracing a frame in bands of rows across worker processes.

Each worker receives the scene once per band (a few hundred kB for most scenes), builds
the triangle soup and the Embree scenes once per scene and keeps them for later bands.
"""

from __future__ import annotations

import numpy as np

from shadowproof.scenes.model import Scene

from .embree import RayCaster
from .frame import ReferenceFrame, merge_bands, trace_frame

#: Bands per worker: more than one, so a band of cheap sky rows does not idle a core.
BANDS_PER_WORKER = 2
#: Below this many pixels a frame is traced in-process: starting bands costs more.
PARALLEL_MIN_PIXELS = 1 << 16

_worker_state: dict = {}


def casters_for(scene: Scene):
    """The scene's soup and its two ray casters: every triangle, and the shadow casters."""
    soup = scene.camera_relative_soup()
    return soup, RayCaster(soup.triangles), RayCaster(
        soup.caster_triangles, primitive_ids=np.flatnonzero(soup.casts_shadows))


def _trace_band(scene: Scene, key: str, rows: tuple[int, int], soft=None) -> ReferenceFrame:
    if _worker_state.get("key") != key:
        _worker_state.clear()
        _worker_state.update(key=key, casters=casters_for(scene))
    soup, everything, shadow = _worker_state["casters"]
    return trace_frame(scene, everything, shadow, soup, rows=rows, soft=soft)


def trace_parallel(scene: Scene, key: str, pool, workers: int, soft=None) -> ReferenceFrame:
    """Trace ``scene`` in row bands on ``pool`` (``workers`` processes) and merge them.

    ``soft``: area-light sampling settings (``reference.area.SoftSettings``; default from
    the scene)."""
    h = scene.camera.height
    if pool is None or workers <= 1 or scene.camera.width * h < PARALLEL_MIN_PIXELS:
        soup, everything, shadow = casters_for(scene)
        return trace_frame(scene, everything, shadow, soup, soft=soft)
    edges = np.linspace(0, h, workers * BANDS_PER_WORKER + 1).round().astype(int)
    futures = [pool.submit(_trace_band, scene, key, (int(a), int(b)), soft)
               for a, b in zip(edges[:-1], edges[1:]) if b > a]
    return merge_bands([f.result() for f in futures])
