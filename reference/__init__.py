"""Ray-traced ground truth (Embree): what every pixel sees and which lights reach it."""

from __future__ import annotations

import time
from concurrent.futures import Executor

from shadowproof.scenes.model import Scene

from .area import SoftLightVisibility, SoftSettings, soft_settings
from .cache import ReferenceCache, cache_key
from .embree import make_pool
from .frame import LightVisibility, ReferenceFrame
from .parallel import trace_parallel

__all__ = [
    "LightVisibility",
    "ReferenceCache",
    "ReferenceFrame",
    "Reference",
    "SoftLightVisibility",
    "SoftSettings",
    "make_pool",
    "soft_settings",
]


class Reference:
    """Computes reference frames, reading and filling a cache when one is given.

    Parameters
    ----------
    cache : ReferenceCache or None
        ``None`` disables caching.
    pool : concurrent.futures.Executor or None
        Tracing threads (:func:`make_pool`); ``None`` traces in the calling thread.
    samples, target_stderr : int, float or None
        Area-light sampling overrides (``--reference-samples``, ``--reference-stderr``):
        the cap of samples per pixel, and the target standard error (``reference.area``).
    uniform : bool
        Give every receiving pixel exactly the cap (the brute-force reference).
    """

    def __init__(
        self,
        cache: ReferenceCache | None = None,
        pool: Executor | None = None,
        *,
        samples: int | None = None,
        target_stderr: float | None = None,
        uniform: bool = False,
    ):
        self.cache, self.pool = cache, pool
        self.samples, self.target_stderr, self.uniform = samples, target_stderr, uniform
        self.workers = pool._max_workers if pool is not None else 1

    def frame(self, scene: Scene) -> ReferenceFrame:
        """The reference frame of ``scene``. ``frame.cache['status']`` is ``hit``,
        ``miss``, ``corrupt`` (the entry was bad and has been recomputed) or ``off``."""
        soft = soft_settings(scene.reference, self.samples, self.target_stderr, self.uniform)
        # The key hashes every vertex (milliseconds for a large mesh): only for a cache.
        key = cache_key(scene, soft) if self.cache is not None else None
        status = "off"
        if self.cache is not None:
            frame, status = self.cache.load(key, (scene.camera.width, scene.camera.height))
            if frame is not None:
                frame.cache = {"status": status, "key": key}
                return frame
        start = time.perf_counter()
        frame = trace_parallel(scene, self.pool, self.workers, soft)
        frame.reference_ms = (time.perf_counter() - start) * 1e3
        if self.cache is not None:
            self.cache.store(key, frame)
        frame.cache = {"status": status, "key": key}
        return frame
