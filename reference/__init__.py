"""Ray-traced ground truth (Embree): what every pixel sees and which lights reach it."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import time

from scenes.model import Scene

from .cache import ReferenceCache, cache_key
from .embree import make_pool
from .frame import LightVisibility, ReferenceFrame
from .parallel import trace_parallel

__all__ = ["LightVisibility", "ReferenceCache", "ReferenceFrame", "Reference", "make_pool"]


class Reference:
    """Computes reference frames, reading and filling a cache when one is given.

    Parameters
    ----------
    cache : ReferenceCache or None
        ``None`` disables caching.
    pool : ProcessPoolExecutor or None
        Tracing processes; ``None`` traces in this process.
    """

    def __init__(self, cache: ReferenceCache | None = None,
                 pool: ProcessPoolExecutor | None = None):
        self.cache, self.pool = cache, pool
        self.workers = pool._max_workers if pool is not None else 1

    def frame(self, scene: Scene) -> ReferenceFrame:
        """The reference frame of ``scene``. ``frame.cache['status']`` is ``hit``,
        ``miss``, ``corrupt`` (the entry was bad and has been recomputed) or ``off``."""
        key = cache_key(scene)
        status = "off"
        if self.cache is not None:
            frame, status = self.cache.load(key)
            if frame is not None:
                frame.cache = {"status": status, "key": key}
                return frame
        start = time.perf_counter()
        frame = trace_parallel(scene, key, self.pool, self.workers)
        frame.reference_ms = (time.perf_counter() - start) * 1e3
        if self.cache is not None:
            self.cache.store(key, frame)
        frame.cache = {"status": status, "key": key}
        return frame
