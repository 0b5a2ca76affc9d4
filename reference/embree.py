"""Embree ray casting over a triangle soup, and the pool of tracing threads.

embreex 4.4 releases the GIL while it traces (platform-notes.md: two threads over the two
halves of 2 M rays take half the time of one), and numpy releases it in most operations
on large arrays. The reference therefore splits a frame into bands of image rows that
threads trace end to end over the same Embree scenes and shared arrays (primary rays,
hit-point reconstruction, shadow rays: see :mod:`reference.parallel`): no process start,
no pickling of scenes or bands.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np


class EmbreeUnavailableError(RuntimeError):
    """embreex cannot be imported: the CLI reports this with exit code 3."""


def require_embree():
    """Import embreex, or raise :class:`EmbreeUnavailableError` saying what to install."""
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as exc:
        raise EmbreeUnavailableError(
            f"Embree is unavailable ({exc}); install it with `pip install embreex` "
            "(wheels for Linux, macOS and Windows on x86-64)") from None
    return rtcore_scene, TriangleMesh


def _build(triangles: np.ndarray):
    rtcore_scene, TriangleMesh = require_embree()

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(triangles, dtype=np.float32))
    return scene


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

    def _embree_scene(self):
        """The Embree scene, built once even when several threads ask at the same time."""
        with self._build_lock:
            if self._scene is None:
                self._scene = _build(self.triangles)
            return self._scene

    def intersect(self, origins, directions, tfar) -> Hits:
        """Closest hits of rays ``origins + t directions`` for ``0 <= t <= tfar``.

        Parameters
        ----------
        origins, directions : (N, 3) array_like
            Converted to float32; directions must be unit length.
        tfar : (N,) array_like
            Largest hit distance searched; ``inf`` is allowed.
        """
        o = np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3)
        d = np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3)
        t = np.ascontiguousarray(np.broadcast_to(tfar, len(o)), dtype=np.float32)
        n = len(o)
        if n == 0:
            empty = np.zeros(0, np.float32)
            return Hits(empty, np.zeros(0, np.int32), empty, empty)
        if len(self.triangles) == 0:
            return Hits(t.copy(), np.full(n, -1, np.int32), np.zeros(n, np.float32),
                        np.zeros(n, np.float32))
        out = self._embree_scene().run(o, d, dists=t.copy(), output=1)
        distance, primitive, u, v = out["tfar"], out["primID"], out["u"], out["v"]
        if self.primitive_ids is not None:
            primitive = np.where(primitive >= 0,
                                 self.primitive_ids[np.maximum(primitive, 0)], -1).astype(np.int32)
        return Hits(distance, primitive, u, v)

    def occluded(self, origins, directions, tfar) -> np.ndarray:
        """Whether anything lies on each ray ``origins + t directions``, ``0 <= t <= tfar``.

        An any-hit query: cheaper than :meth:`intersect` when only the answer is needed
        (area-light shadow rays). Arguments as for :meth:`intersect`.

        Returns
        -------
        occluded : (N,) bool
        """
        o = np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3)
        d = np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3)
        t = np.ascontiguousarray(np.broadcast_to(tfar, len(o)), dtype=np.float32)
        n = len(o)
        if n == 0 or len(self.triangles) == 0:
            return np.zeros(n, bool)
        # embreex's OCCLUDED query returns the blocking geometry's ID (0: the one mesh)
        # where any hit lies within tfar, -1 where none.
        return self._embree_scene().run(o, d, dists=t.copy(), query="OCCLUDED") >= 0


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
