"""Embree ray casting over a triangle soup, and the pool of tracing threads.

Queries run in numba kernels that call Embree 4 without the GIL (:mod:`reference.embree4`),
so the reference splits a frame into bands of image rows that threads trace end to end
over the same Embree scenes and shared arrays (:mod:`reference.parallel`): no process
start, no pickling of scenes or bands.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import embree4
from .embree4 import EmbreeUnavailableError


def require_embree():
    """Load Embree (embreex's libembree4), or raise :class:`EmbreeUnavailableError` saying
    what to install (checked on every call: the CLI asks before each run)."""
    try:
        import embreex.rtcore  # noqa: F401
    except ImportError as exc:
        raise embree4.unavailable(exc) from None
    return embree4.embree()


class Hits:
    """First hits of a batch of rays.

    Attributes
    ----------
    distance : (N,) float32
        Hit distance along the (unit) ray; the ray's ``tfar`` where it missed.
    primitive : (N,) int32
        Index of the hit triangle in the soup; -1 where the ray missed.
    u, v : (N,) float32
        Barycentric coordinates of the hit: ``p = v0 + u (v1 - v0) + v (v2 - v0)``.
    """

    def __init__(self, distance, primitive, u, v):
        self.distance, self.primitive, self.u, self.v = distance, primitive, u, v

    @property
    def hit(self) -> np.ndarray:
        return self.primitive >= 0


class RayCaster:
    """Casts rays against one triangle soup (Embree scene built on first use).

    Parameters
    ----------
    triangles : (T, 3, 3) float32
        The geometry; a ray's ``primitive`` indexes this array.
    primitive_ids : (T,) int array or None
        The ID reported for each triangle (for a subset of a larger soup); default its index.
    """

    def __init__(self, triangles: np.ndarray, primitive_ids: np.ndarray | None = None):
        self.triangles = np.ascontiguousarray(triangles, dtype=np.float32)
        self.primitive_ids = primitive_ids
        self._scene = None
        self._build_lock = threading.Lock()

    def embree_scene(self) -> embree4.TriangleScene:
        """The Embree scene, built once even when several threads ask at the same time."""
        with self._build_lock:
            if self._scene is None:
                self._scene = embree4.TriangleScene(self.triangles)
            return self._scene

    def soup_primitive(self, primitive: np.ndarray) -> np.ndarray:
        """Embree's primitive IDs (-1: missed) as indices into the whole soup."""
        if self.primitive_ids is None:
            return primitive
        return np.where(primitive >= 0, self.primitive_ids[np.maximum(primitive, 0)],
                        -1).astype(np.int32)

    def intersect(self, origins, directions, tfar) -> Hits:
        """Closest hits of rays ``origins + t directions`` for ``0 <= t <= tfar``.

        Parameters
        ----------
        origins, directions : (N, 3) array_like
            Converted to float32; directions must be unit length.
        tfar : (N,) array_like
            Largest hit distance searched; ``inf`` is allowed.
        """
        o, d, t = _ray_arrays(origins, directions, tfar)
        n = len(o)
        if n == 0:
            empty = np.zeros(0, np.float32)
            return Hits(empty, np.zeros(0, np.int32), empty, empty)
        distance = t.astype(np.float32)
        primitive = np.full(n, -1, np.int32)
        u, v = np.zeros(n, np.float32), np.zeros(n, np.float32)
        if len(self.triangles):
            embree4.intersect_rays(embree4.embree().address["rtcIntersect1"],
                                   self.embree_scene().pointer, o, d, t, distance,
                                   primitive, u, v)
        return Hits(distance, self.soup_primitive(primitive), u, v)

    def occluded(self, origins, directions, tfar) -> np.ndarray:
        """Whether anything lies on each ray ``origins + t directions``, ``0 <= t <= tfar``.

        An any-hit query: cheaper than :meth:`intersect` when only the answer is needed
        (area-light shadow rays). Arguments as for :meth:`intersect`.

        Returns
        -------
        occluded : (N,) bool
        """
        o, d, t = _ray_arrays(origins, directions, tfar)
        occluded = np.zeros(len(o), bool)
        if len(o) and len(self.triangles):
            embree4.occluded_rays(embree4.embree().address["rtcOccluded1"],
                                  self.embree_scene().pointer, o, d, t, occluded)
        return occluded


def _ray_arrays(origins, directions, tfar):
    """Rays as (N, 3), (N, 3), (N,) arrays of one float type each (float32 or float64: the
    kernels round to float32 as they read, as ``astype(np.float32)`` would)."""
    o = np.asarray(origins).reshape(-1, 3)
    d = np.asarray(directions).reshape(-1, 3)
    t = np.broadcast_to(np.asarray(tfar), (len(o),))
    return tuple(a if a.dtype in (np.float32, np.float64) else a.astype(np.float64)
                 for a in (o, d, t))


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1))


def make_pool(workers: int | None = None) -> ThreadPoolExecutor | None:
    """A pool of tracing threads, or None for one worker (trace in the calling thread).

    Defaults to one thread per core this process may run on. Threads share the Embree
    scenes and the frame's arrays; nothing is pickled.
    """
    workers = default_workers() if workers is None else workers
    if workers <= 1:
        return None
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix="shadowproof-trace")
