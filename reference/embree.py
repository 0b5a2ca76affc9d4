"""Embree ray casting over a triangle soup, split across processes.

embreex holds the GIL while it traces, so threads give no speed-up; rays are split into
chunks that worker processes trace. Each worker builds the Embree scene for a given
geometry once and keeps it for later chunks of the same geometry.

Only numpy and embreex are imported here, so that spawned workers start quickly.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

#: Rays per task sent to a worker: large enough to amortise pickling, small enough to balance.
CHUNK_RAYS = 1 << 18
#: Below this many rays, tracing in-process is cheaper than shipping rays to workers.
PARALLEL_MIN_RAYS = 1 << 17
#: Geometries a worker keeps built; a run rarely alternates between more scenes than this.
WORKER_SCENE_CACHE = 4

_worker_scenes: dict[str, object] = {}


def _build(triangles: np.ndarray):
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(triangles, dtype=np.float32))
    return scene


def _scene_for(key: str, triangles: np.ndarray):
    scene = _worker_scenes.get(key)
    if scene is None:
        if len(_worker_scenes) >= WORKER_SCENE_CACHE:
            _worker_scenes.pop(next(iter(_worker_scenes)))
        scene = _worker_scenes[key] = _build(triangles)
    return scene


def _intersect_chunk(key, triangles, origins, directions, tfar):
    scene = _scene_for(key, triangles)
    out = scene.run(origins, directions, dists=tfar.copy(), output=1)
    return out["tfar"], out["primID"], out["u"], out["v"]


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
    """Casts rays against one triangle soup, in worker processes when it pays.

    Parameters
    ----------
    triangles : (T, 3, 3) float32
        The geometry; a ray's ``primitive`` indexes this array.
    pool : ProcessPoolExecutor or None
        Workers to split large batches across; ``None`` traces in this process.
    primitive_ids : (T,) int array or None
        The ID reported for each triangle (for a subset of a larger soup); default its index.
    """

    def __init__(self, triangles: np.ndarray, pool: ProcessPoolExecutor | None = None,
                 primitive_ids: np.ndarray | None = None):
        self.triangles = np.ascontiguousarray(triangles, dtype=np.float32)
        self.primitive_ids = primitive_ids
        self.key = hashlib.sha256(self.triangles.tobytes()).hexdigest()
        self.pool = pool
        self.rays_cast = 0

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
        self.rays_cast += n
        if n == 0:
            empty = np.zeros(0, np.float32)
            return Hits(empty, np.zeros(0, np.int32), empty, empty)
        if len(self.triangles) == 0:
            return Hits(t.copy(), np.full(n, -1, np.int32), np.zeros(n, np.float32),
                        np.zeros(n, np.float32))
        if self.pool is None or n < PARALLEL_MIN_RAYS:
            parts = [_intersect_chunk(self.key, self.triangles, o, d, t)]
        else:
            futures = [self.pool.submit(_intersect_chunk, self.key, self.triangles,
                                        o[s:s + CHUNK_RAYS], d[s:s + CHUNK_RAYS],
                                        t[s:s + CHUNK_RAYS])
                       for s in range(0, n, CHUNK_RAYS)]
            parts = [f.result() for f in futures]
        distance, primitive, u, v = (np.concatenate(column) for column in zip(*parts))
        if self.primitive_ids is not None:
            primitive = np.where(primitive >= 0,
                                 self.primitive_ids[np.maximum(primitive, 0)], -1).astype(np.int32)
        return Hits(distance, primitive, u, v)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1))


def make_pool(workers: int | None = None) -> ProcessPoolExecutor | None:
    """A pool of tracing processes (spawned: safe beside a live GL context), or None for 1."""
    workers = default_workers() if workers is None else workers
    if workers <= 1:
        return None
    return ProcessPoolExecutor(max_workers=workers,
                               mp_context=multiprocessing.get_context("spawn"))
