"""Embree over a triangle soup: the library, its scenes, ray casting, the tracing threads.

The reference uses the ``libembree4`` that embreex's wheel carries through Embree 4's C
API: :func:`embree` loads it (one device per process; embreex makes one per scene, which
is most of its build time) and :class:`TriangleScene` builds scenes exactly as embreex
builds them (one triangle geometry over an unshared vertex buffer of stride 16 bytes,
``RTC_SCENE_FLAG_ROBUST``, the default build quality). Queries run in numba kernels that
call Embree without the GIL (:mod:`reference.embree4`, imported only when rays are cast,
so a run that finds every frame in its cache never loads numba), so the reference splits
a frame into bands of image rows that threads trace end to end over the same Embree
scenes and shared arrays (:mod:`reference.parallel`): no process start, no pickling.
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading
import weakref
from concurrent.futures import ThreadPoolExecutor

import numpy as np


class EmbreeUnavailableError(RuntimeError):
    """embreex (and the libembree4 it carries) cannot be loaded: the CLI reports this with
    exit code 3."""


def unavailable(exc: Exception) -> EmbreeUnavailableError:
    """The error for an embreex that does not import, saying what to install."""
    return EmbreeUnavailableError(
        f"Embree is unavailable ({exc}); install it with `pip install embreex` "
        "(wheels for Linux, macOS and Windows on x86-64)"
    )


_RTC_SCENE_FLAG_ROBUST = 4
_RTC_GEOMETRY_TYPE_TRIANGLE = 0
_RTC_BUFFER_TYPE_INDEX, _RTC_BUFFER_TYPE_VERTEX = 0, 1
_RTC_FORMAT_UINT3, _RTC_FORMAT_FLOAT3 = 0x5003, 0x9003

_P = ctypes.c_void_p
_SIGNATURES = {
    "rtcNewDevice": (_P, [ctypes.c_char_p]),
    "rtcGetDeviceError": (ctypes.c_int, [_P]),
    "rtcNewScene": (_P, [_P]),
    "rtcSetSceneFlags": (None, [_P, ctypes.c_int]),
    "rtcNewGeometry": (_P, [_P, ctypes.c_int]),
    "rtcSetNewGeometryBuffer": (
        _P,
        [_P, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t, ctypes.c_size_t],
    ),
    "rtcCommitGeometry": (None, [_P]),
    "rtcAttachGeometry": (ctypes.c_uint, [_P, _P]),
    "rtcReleaseGeometry": (None, [_P]),
    "rtcCommitScene": (None, [_P]),
    "rtcReleaseScene": (None, [_P]),
}
#: The queries kernels call, by address (reference.embree4).
QUERIES = ("rtcIntersect1", "rtcIntersect16", "rtcOccluded16")


def _library_candidates() -> list[str]:
    """Where embreex's wheels put libembree4: ``embreex.libs/`` beside the package (Linux,
    Windows, by auditwheel and delvewheel), ``embreex/.dylibs/`` (macOS, by delocate)."""
    import embreex.rtcore  # noqa: F401  (loads the library into the process)

    package = os.path.dirname(embreex.rtcore.__file__)
    patterns = [
        os.path.join(package + ".libs", "*embree4*"),
        os.path.join(package, ".dylibs", "*embree4*"),
        os.path.join(package, "*embree4*"),
    ]
    return sorted(
        path
        for p in patterns
        for path in glob.glob(p)
        if path.endswith((".so", ".dylib", ".dll")) or ".so." in path
    )


class _Embree:
    """The loaded library, its one device, and the query addresses kernels call."""

    def __init__(self):
        try:
            candidates = _library_candidates()
        except ImportError as exc:
            raise unavailable(exc) from None
        if not candidates:
            raise EmbreeUnavailableError(
                "embreex is installed but its libembree4 was not found beside it "
                "(looked in embreex.libs/ and embreex/.dylibs/); reinstall embreex"
            )
        self.lib = ctypes.CDLL(candidates[0])
        for name, (restype, argtypes) in _SIGNATURES.items():
            fn = getattr(self.lib, name)
            fn.restype, fn.argtypes = restype, argtypes
        self.device = self.lib.rtcNewDevice(None)
        if not self.device:
            raise EmbreeUnavailableError("Embree could not create a device (rtcNewDevice)")
        self.address = {name: ctypes.cast(getattr(self.lib, name), _P).value for name in QUERIES}


_embree: _Embree | None = None
_embree_lock = threading.Lock()


def embree() -> _Embree:
    """The process's Embree library and device, loaded on first use."""
    global _embree
    with _embree_lock:
        if _embree is None:
            _embree = _Embree()
        return _embree


class TriangleScene:
    """A committed Embree scene of one triangle soup; ``pointer`` is its ``RTCScene``.

    Parameters
    ----------
    triangles : (T, 3, 3) float32
        A ray's ``primID`` indexes this array. T must be at least 1.
    robust : bool
        ``RTC_SCENE_FLAG_ROBUST`` (the reference's, and embreex's): watertight traversal and
        triangle tests, no hit lost to rounding at a shared edge or vertex. False only for
        ``benchmarks/bench_reference.py``, which shows what Embree's faster, non-robust
        mode would gain and which answers it changes.
    """

    def __init__(self, triangles: np.ndarray, robust: bool = True):
        e = embree()
        lib, n = e.lib, len(triangles)
        scene = lib.rtcNewScene(e.device)
        lib.rtcSetSceneFlags(scene, _RTC_SCENE_FLAG_ROBUST if robust else 0)
        geometry = lib.rtcNewGeometry(e.device, _RTC_GEOMETRY_TYPE_TRIANGLE)
        vertices = lib.rtcSetNewGeometryBuffer(
            geometry, _RTC_BUFFER_TYPE_VERTEX, 0, _RTC_FORMAT_FLOAT3, 16, 3 * n
        )
        indices = lib.rtcSetNewGeometryBuffer(
            geometry, _RTC_BUFFER_TYPE_INDEX, 0, _RTC_FORMAT_UINT3, 12, n
        )
        if not vertices or not indices:
            raise MemoryError(f"Embree could not allocate buffers for {n} triangles")
        _as_array(vertices, np.float32, (3 * n, 4))[:, :3] = triangles.reshape(-1, 3)
        _as_array(indices, np.uint32, (3 * n,))[:] = np.arange(3 * n, dtype=np.uint32)
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometry(scene, geometry)
        lib.rtcReleaseGeometry(geometry)
        lib.rtcCommitScene(scene)
        error = lib.rtcGetDeviceError(e.device)
        if error:
            lib.rtcReleaseScene(scene)
            raise RuntimeError(
                f"Embree failed to build a scene of {n} triangles (RTCError {error})"
            )
        self.pointer = int(scene)
        self._release = weakref.finalize(self, lib.rtcReleaseScene, scene)


def _as_array(address: int, dtype, shape) -> np.ndarray:
    count = int(np.prod(shape))
    buffer = (ctypes.c_byte * (count * np.dtype(dtype).itemsize)).from_address(address)
    return np.frombuffer(buffer, dtype).reshape(shape)


def require_embree():
    """Load Embree (embreex's libembree4), or raise :class:`EmbreeUnavailableError` saying
    what to install (checked on every call: the CLI asks before each run)."""
    try:
        import embreex.rtcore  # noqa: F401
    except ImportError as exc:
        raise unavailable(exc) from None
    return embree()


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

    def embree_scene(self) -> TriangleScene:
        """The Embree scene, built once even when several threads ask at the same time."""
        with self._build_lock:
            if self._scene is None:
                self._scene = TriangleScene(self.triangles)
            return self._scene

    def scene_pointer(self) -> int:
        """The ``RTCScene`` kernels query (built on first use); 0 for a soup with no
        triangles, which has no Embree scene: kernels cast no rays at 0 (camera rays miss,
        shadow rays reach the light)."""
        return self.embree_scene().pointer if len(self.triangles) else 0

    def soup_primitive(self, primitive: np.ndarray) -> np.ndarray:
        """Embree's primitive IDs (-1: missed) as indices into the whole soup."""
        if self.primitive_ids is None:
            return primitive
        return np.where(primitive >= 0, self.primitive_ids[np.maximum(primitive, 0)], -1).astype(
            np.int32
        )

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
        scene = self.scene_pointer()
        if scene:
            from . import embree4  # numba: imported when rays are first cast

            embree4.intersect_rays(
                embree().address["rtcIntersect16"], scene, o, d, t, distance, primitive, u, v
            )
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
        scene = self.scene_pointer() if len(o) else 0
        if scene:
            from . import embree4  # numba: imported when rays are first cast

            embree4.occluded_rays(embree().address["rtcOccluded16"], scene, o, d, t, occluded)
        return occluded


def _ray_arrays(origins, directions, tfar):
    """Rays as (N, 3), (N, 3), (N,) arrays of one float type each (float32 or float64: the
    kernels round to float32 as they read, as ``astype(np.float32)`` would)."""
    o = np.asarray(origins).reshape(-1, 3)
    d = np.asarray(directions).reshape(-1, 3)
    t = np.broadcast_to(np.asarray(tfar), (len(o),))
    return tuple(
        a if a.dtype in (np.float32, np.float64) else a.astype(np.float64) for a in (o, d, t)
    )


def default_workers() -> int:
    return max(
        1,
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1),
    )


def make_pool(workers: int | None = None) -> ThreadPoolExecutor | None:
    """A pool of tracing threads, or None for one worker (trace in the calling thread).

    Defaults to one thread per core this process may run on. Threads share the Embree
    scenes and the frame's arrays; nothing is pickled.
    """
    workers = default_workers() if workers is None else workers
    if workers <= 1:
        return None
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix="shadowproof-trace")
