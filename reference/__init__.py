"""Ray-traced ground truth (Embree): what every pixel sees and which lights reach it."""

from __future__ import annotations

import time
from collections.abc import Iterator
from concurrent.futures import Executor

from shadowproof.scenes.model import Scene

from .area import SoftLightVisibility, SoftSettings, soft_settings
from .cache import ReferenceCache, cache_key
from .embree import make_pool
from .frame import LightVisibility, ReferenceFrame
from .parallel import trace_parallel
from .sequence import SequenceTracer

__all__ = [
    "LightVisibility",
    "ReferenceCache",
    "ReferenceFrame",
    "Reference",
    "SequenceTracer",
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

    def frame(
        self,
        scene: Scene,
        tracer: SequenceTracer | None = None,
        following: Scene | None = None,
    ) -> ReferenceFrame:
        """The reference frame of ``scene``. ``frame.cache['status']`` is ``hit``,
        ``miss``, ``corrupt`` (the entry was bad and has been recomputed) or ``off``.

        ``tracer``: a frame not in the cache is traced by it, reusing what it shares with
        the frame that tracer traced last (:mod:`reference.sequence`; the same bits);
        ``following`` is the frame it will be asked for next, when known."""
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
        if tracer is None:
            frame = trace_parallel(scene, self.pool, self.workers, soft)
        else:
            frame = tracer.trace(scene, self.pool, self.workers, soft, following)
        frame.reference_ms = (time.perf_counter() - start) * 1e3
        if self.cache is not None:
            self.cache.store(key, frame)
        frame.cache = {"status": status, "key": key}
        return frame

    def sequence(
        self, scene: Scene, tracer: SequenceTracer | None = None
    ) -> Iterator[ReferenceFrame]:
        """Every frame's reference of ``scene`` (an animated scene's ``scene.frame(k)`` in
        order; a still scene's one), each as :meth:`frame` gives it; the frames not in the
        cache are traced by one :class:`SequenceTracer` (``tracer``, default a new one),
        each reusing what it shares with the one traced before it."""
        tracer = SequenceTracer() if tracer is None else tracer
        frames = [scene.frame(k) for k in range(scene.frame_count)]
        for k, still in enumerate(frames):
            following = frames[k + 1] if k + 1 < len(frames) else None
            yield self.frame(still, tracer, following)
