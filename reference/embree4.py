"""Embree 4's C API, called from numba kernels: the library embreex ships, without its loop.

embreex wraps one query per ray in a Cython loop and hands back fresh arrays; the reference
needs more per ray than that (the camera ray made, the hit reconstructed, the shadow ray
aimed: :mod:`reference.fused`) and nothing in between. So the reference calls the same
``libembree4`` that embreex's wheel carries, through its C API:

- scenes are built here with ctypes, exactly as embreex builds them (one triangle geometry
  over an unshared vertex buffer of stride 16 bytes, ``RTC_SCENE_FLAG_ROBUST``, the default
  build quality), on one Embree device per process (embreex makes one per scene, which is
  most of its build time);
- queries are made from numba ``@njit(nogil=True)`` code through the functions' addresses
  (:func:`call3`, :func:`call4`), so a kernel runs without the GIL and numba can cache it on
  disk (an address is an argument, not a constant baked into the compiled code); one ray
  at a time (``rtcIntersect1``, ``rtcOccluded1``) or sixteen (``rtcIntersect16``,
  ``rtcOccluded16``: the same hits, bit for bit, found faster for rays that run side by
  side, as a row's camera rays and shadow rays do).

The query structures are Embree 4.4's (``rtcore_ray.h``): ``RTCRayHit`` is 96 bytes, the ray
in its first 48 (``RAY_*`` word offsets below) and the hit after it (``HIT_*``); the build
has ``RTC_MAX_INSTANCE_LEVEL_COUNT = 1`` and instance arrays on, as the release archives do.
``RTCRayHit16`` holds the same fields as arrays of 16.
The same hits as embreex's, bit for bit (``tests/test_embree4.py``).
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading
import weakref

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic


# Word offsets (4 bytes each) of RTCRayHit's fields.
RAY_ORG, RAY_TNEAR, RAY_DIR, RAY_TIME, RAY_TFAR, RAY_MASK, RAY_ID, RAY_FLAGS = 0, 3, 4, 7, 8, 9, 10, 11
HIT_NG, HIT_U, HIT_V, HIT_PRIM, HIT_GEOM, HIT_INST, HIT_INST_PRIM = 12, 15, 16, 17, 18, 19, 20
#: RTCRayHit in 4-byte words (96 bytes); RTCRay is the first 12.
RAYHIT_WORDS = 24
#: RTCRayHit16 is the same fields for 16 rays, each field 16 words (structure of arrays),
#: in the same order: field ``F`` of lane ``k`` at word ``16 F + k``; 64-byte aligned.
LANES = 16
RAYHIT16_WORDS = 21 * LANES
INVALID_ID = 0xFFFFFFFF



class EmbreeUnavailableError(RuntimeError):
    """embreex (and the libembree4 it carries) cannot be loaded: the CLI reports this with
    exit code 3."""


def unavailable(exc: Exception) -> EmbreeUnavailableError:
    """The error for an embreex that does not import, saying what to install."""
    return EmbreeUnavailableError(
        f"Embree is unavailable ({exc}); install it with `pip install embreex` "
        "(wheels for Linux, macOS and Windows on x86-64)")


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
    "rtcSetNewGeometryBuffer": (_P, [_P, ctypes.c_int, ctypes.c_uint, ctypes.c_int,
                                     ctypes.c_size_t, ctypes.c_size_t]),
    "rtcCommitGeometry": (None, [_P]),
    "rtcAttachGeometry": (ctypes.c_uint, [_P, _P]),
    "rtcReleaseGeometry": (None, [_P]),
    "rtcCommitScene": (None, [_P]),
    "rtcReleaseScene": (None, [_P]),
}
#: The queries kernels call, by address.
QUERIES = ("rtcIntersect1", "rtcOccluded1", "rtcIntersect16", "rtcOccluded16")


def _library_candidates() -> list[str]:
    """Where embreex's wheels put libembree4: ``embreex.libs/`` beside the package (Linux,
    Windows, by auditwheel and delvewheel), ``embreex/.dylibs/`` (macOS, by delocate)."""
    import embreex.rtcore  # noqa: F401  (loads the library into the process)

    package = os.path.dirname(embreex.rtcore.__file__)
    patterns = [os.path.join(package + ".libs", "*embree4*"),
                os.path.join(package, ".dylibs", "*embree4*"),
                os.path.join(package, "*embree4*")]
    return sorted(path for p in patterns for path in glob.glob(p)
                  if path.endswith((".so", ".dylib", ".dll")) or ".so." in path)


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
                "(looked in embreex.libs/ and embreex/.dylibs/); reinstall embreex")
        self.lib = ctypes.CDLL(candidates[0])
        for name, (restype, argtypes) in _SIGNATURES.items():
            fn = getattr(self.lib, name)
            fn.restype, fn.argtypes = restype, argtypes
        self.device = self.lib.rtcNewDevice(None)
        if not self.device:
            raise EmbreeUnavailableError("Embree could not create a device (rtcNewDevice)")
        self.address = {name: ctypes.cast(getattr(self.lib, name), _P).value
                        for name in QUERIES}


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
    """

    def __init__(self, triangles: np.ndarray):
        e = embree()
        lib, n = e.lib, len(triangles)
        scene = lib.rtcNewScene(e.device)
        lib.rtcSetSceneFlags(scene, _RTC_SCENE_FLAG_ROBUST)
        geometry = lib.rtcNewGeometry(e.device, _RTC_GEOMETRY_TYPE_TRIANGLE)
        vertices = lib.rtcSetNewGeometryBuffer(geometry, _RTC_BUFFER_TYPE_VERTEX, 0,
                                               _RTC_FORMAT_FLOAT3, 16, 3 * n)
        indices = lib.rtcSetNewGeometryBuffer(geometry, _RTC_BUFFER_TYPE_INDEX, 0,
                                              _RTC_FORMAT_UINT3, 12, n)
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
            raise RuntimeError(f"Embree failed to build a scene of {n} triangles "
                               f"(RTCError {error})")
        self.pointer = int(scene)
        self._release = weakref.finalize(self, lib.rtcReleaseScene, scene)


def _as_array(address: int, dtype, shape) -> np.ndarray:
    count = int(np.prod(shape))
    buffer = (ctypes.c_byte * (count * np.dtype(dtype).itemsize)).from_address(address)
    return np.frombuffer(buffer, dtype).reshape(shape)


@intrinsic
def call3(typingctx, fn, a, b, c):
    """``call3(fn, a, b, c)``: call the C function at address ``fn`` with three pointer
    arguments (all ``intp``), ignoring what it returns; e.g. ``rtcIntersect1(scene, rayhit,
    NULL)``."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, values):
        pointer = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [pointer] * 3)
        target = builder.inttoptr(values[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(v, pointer) for v in values[1:]])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def call4(typingctx, fn, a, b, c, d):
    """``call4(fn, a, b, c, d)``: as :func:`call3` with four pointer arguments; e.g.
    ``rtcOccluded16(valid, scene, rays, NULL)``."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, values):
        pointer = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [pointer] * 4)
        target = builder.inttoptr(values[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(v, pointer) for v in values[1:]])
        return context.get_dummy_value()

    return sig, codegen


@njit(nogil=True, cache=True)
def _aligned(words, alignment):
    raw = np.empty(words + alignment // 4, np.float32)
    start = ((alignment - raw.ctypes.data % alignment) % alignment) // 4
    return raw[start:start + words]


@njit(nogil=True, cache=True)
def packet_buffer():
    """Scratch room for one RTCRayHit16 and its valid mask, 64-byte aligned: (float32
    words, uint32 view, address, int32 valid mask, its address)."""
    words = _aligned(RAYHIT16_WORDS, 64)
    valid = _aligned(LANES, 64).view(np.int32)
    return words, words.view(np.uint32), words.ctypes.data, valid, valid.ctypes.data


@njit(nogil=True, cache=True, inline="always")
def set_lane(f, u, k, ox, oy, oz, dx, dy, dz, tfar):
    """Write ray ``k`` of a packet (as :func:`set_ray`) and clear its hit IDs."""
    f[RAY_ORG * LANES + k] = ox
    f[(RAY_ORG + 1) * LANES + k] = oy
    f[(RAY_ORG + 2) * LANES + k] = oz
    f[RAY_TNEAR * LANES + k] = 0.0
    f[RAY_DIR * LANES + k] = dx
    f[(RAY_DIR + 1) * LANES + k] = dy
    f[(RAY_DIR + 2) * LANES + k] = dz
    f[RAY_TIME * LANES + k] = 0.0
    f[RAY_TFAR * LANES + k] = tfar
    u[RAY_MASK * LANES + k] = INVALID_ID
    u[RAY_ID * LANES + k] = 0
    u[RAY_FLAGS * LANES + k] = 0
    u[HIT_PRIM * LANES + k] = INVALID_ID
    u[HIT_GEOM * LANES + k] = INVALID_ID
    u[HIT_INST * LANES + k] = INVALID_ID


@njit(nogil=True, cache=True, inline="always")
def lane_primitive(u, k):
    """The primitive lane ``k`` of a traced packet hit, or -1."""
    return -1 if u[HIT_GEOM * LANES + k] == INVALID_ID else np.int32(u[HIT_PRIM * LANES + k])


@njit(nogil=True, cache=True)
def ray_buffer():
    """Scratch room for one RTCRayHit, 16-byte aligned: (float32 words, uint32 view, address)."""
    words = _aligned(RAYHIT_WORDS, 16)
    return words, words.view(np.uint32), words.ctypes.data


@njit(nogil=True, cache=True, inline="always")
def set_ray(f, u, ox, oy, oz, dx, dy, dz, tfar):
    """Write one ray (float32 components, ``tnear`` 0, every mask bit) into a ray buffer."""
    f[RAY_ORG] = ox
    f[RAY_ORG + 1] = oy
    f[RAY_ORG + 2] = oz
    f[RAY_TNEAR] = 0.0
    f[RAY_DIR] = dx
    f[RAY_DIR + 1] = dy
    f[RAY_DIR + 2] = dz
    f[RAY_TIME] = 0.0
    f[RAY_TFAR] = tfar
    u[RAY_MASK] = INVALID_ID
    u[RAY_ID] = 0
    u[RAY_FLAGS] = 0


@njit(nogil=True, cache=True, inline="always")
def closest_hit(fn, scene, f, u, address):
    """Trace the ray in the buffer to its closest hit; the primitive's index, or -1."""
    u[HIT_PRIM] = INVALID_ID
    u[HIT_GEOM] = INVALID_ID
    u[HIT_INST] = INVALID_ID
    call3(fn, scene, address, 0)
    return -1 if u[HIT_GEOM] == INVALID_ID else np.int32(u[HIT_PRIM])


@njit(nogil=True, cache=True, inline="always")
def any_hit(fn, scene, f, address):
    """Whether anything lies on the ray in the buffer (Embree sets ``tfar`` to -inf)."""
    call3(fn, scene, address, 0)
    return f[RAY_TFAR] < 0.0


@njit(nogil=True, cache=True)
def intersect_rays(fn, scene, origins, directions, tfar, distance, primitive, u_out, v_out):
    """Closest hits of rays (N, 3) of any float type, rounded to float32 as they are read;
    writes distance (``tfar`` where missed), primitive (-1 where missed), u and v."""
    f, u, address = ray_buffer()
    for i in range(origins.shape[0]):
        set_ray(f, u, np.float32(origins[i, 0]), np.float32(origins[i, 1]),
                np.float32(origins[i, 2]), np.float32(directions[i, 0]),
                np.float32(directions[i, 1]), np.float32(directions[i, 2]),
                np.float32(tfar[i]))
        primitive[i] = closest_hit(fn, scene, f, u, address)
        distance[i] = f[RAY_TFAR]
        u_out[i] = f[HIT_U]
        v_out[i] = f[HIT_V]


@njit(nogil=True, cache=True)
def occluded_rays(fn, scene, origins, directions, tfar, occluded):
    """Any-hit queries of rays (N, 3) of any float type; writes ``occluded`` (bool)."""
    f, u, address = ray_buffer()
    for i in range(origins.shape[0]):
        set_ray(f, u, np.float32(origins[i, 0]), np.float32(origins[i, 1]),
                np.float32(origins[i, 2]), np.float32(directions[i, 0]),
                np.float32(directions[i, 1]), np.float32(directions[i, 2]),
                np.float32(tfar[i]))
        occluded[i] = any_hit(fn, scene, f, address)
