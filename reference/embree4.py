"""Embree 4's ray queries, called from numba kernels: the library embreex ships, without its loop.

embreex wraps one query per ray in a Cython loop and hands back fresh arrays; the reference
needs more per ray than that (the camera ray made, the hit reconstructed, the shadow ray
aimed: :mod:`reference.kernels`, :mod:`reference.area_kernels`) and nothing in between.
So the reference calls the same ``libembree4`` that embreex's wheel carries, through its C
API:

- scenes are built with ctypes (:class:`reference.embree.TriangleScene`, exactly as
  embreex builds them), and the library and its one device are loaded by
  :func:`reference.embree.embree`, which also knows the query functions' addresses;
- queries are made from numba ``@njit(nogil=True)`` code through the functions' addresses
  (:func:`call3`, :func:`call4`), so a kernel runs without the GIL and numba can cache it on
  disk (an address is an argument, not a constant baked into the compiled code); sixteen
  rays at a time (``rtcIntersect16``, ``rtcOccluded16``: the same hits as one at a time,
  bit for bit, found faster for rays that run side by side, as a row's camera rays and
  shadow rays do), or one (``rtcIntersect1``, for the few blocked shadow rays whose
  occluder is wanted).

The query structures are Embree 4.4's (``rtcore_ray.h``): ``RTCRayHit`` is 96 bytes, the ray
in its first 48 (``RAY_*`` word offsets below) and the hit after it (``HIT_*``); the build
has ``RTC_MAX_INSTANCE_LEVEL_COUNT = 1`` and instance arrays on, as the release archives do.
``RTCRayHit16`` holds the same fields as arrays of 16.
The same hits as embreex's, bit for bit (``tests/test_embree4.py``).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

# Word offsets (4 bytes each) of RTCRayHit's fields.
(RAY_ORG, RAY_TNEAR, RAY_DIR, RAY_TIME, RAY_TFAR, RAY_MASK, RAY_ID, RAY_FLAGS) = (
    0,
    3,
    4,
    7,
    8,
    9,
    10,
    11,
)
HIT_NG, HIT_U, HIT_V, HIT_PRIM, HIT_GEOM, HIT_INST, HIT_INST_PRIM = 12, 15, 16, 17, 18, 19, 20
#: RTCRayHit in 4-byte words (96 bytes); RTCRay is the first 12.
RAYHIT_WORDS = 24
#: RTCRayHit16 is the same fields for 16 rays, each field 16 words (structure of arrays),
#: in the same order: field ``F`` of lane ``k`` at word ``16 F + k``; 64-byte aligned.
LANES = 16
RAYHIT16_WORDS = 21 * LANES
INVALID_ID = 0xFFFFFFFF


def _call_codegen(arity: int):
    """Code for calling the C function at the address in the first argument with ``arity``
    pointer arguments (all ``intp``), ignoring what it returns."""

    def codegen(context, builder, signature, values):
        pointer = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [pointer] * arity)
        target = builder.inttoptr(values[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(v, pointer) for v in values[1:]])
        return context.get_dummy_value()

    return codegen


@intrinsic
def call3(typingctx, fn, a, b, c):
    """``call3(fn, a, b, c)``: call the C function at address ``fn`` with three pointer
    arguments; e.g. ``rtcIntersect1(scene, rayhit, NULL)``."""
    return types.void(*[types.intp] * 4), _call_codegen(3)


@intrinsic
def call4(typingctx, fn, a, b, c, d):
    """``call4(fn, a, b, c, d)``: as :func:`call3` with four pointer arguments; e.g.
    ``rtcOccluded16(valid, scene, rays, NULL)``."""
    return types.void(*[types.intp] * 5), _call_codegen(4)


@njit(nogil=True, cache=True)
def _aligned(words, alignment):
    raw = np.empty(words + alignment // 4, np.float32)
    start = ((alignment - raw.ctypes.data % alignment) % alignment) // 4
    return raw[start : start + words]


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
def _fill_packet(f, u, valid, origins, directions, tfar, start):
    """Lanes of rays ``start:start + 16`` of (N, 3), (N, 3), (N,) arrays of any float type,
    rounded to float32 as ``astype(np.float32)`` would; lanes past N invalid. Returns how
    many lanes are valid."""
    count = min(LANES, origins.shape[0] - start)
    for k in range(LANES):
        valid[k] = -1 if k < count else 0
        if k < count:
            i = start + k
            set_lane(
                f,
                u,
                k,
                np.float32(origins[i, 0]),
                np.float32(origins[i, 1]),
                np.float32(origins[i, 2]),
                np.float32(directions[i, 0]),
                np.float32(directions[i, 1]),
                np.float32(directions[i, 2]),
                np.float32(tfar[i]),
            )
    return count


@njit(nogil=True, cache=True)
def intersect_rays(fn16, scene, origins, directions, tfar, distance, primitive, u_out, v_out):
    """Closest hits of rays (N, 3) of any float type, sixteen to a packet (``fn16`` is
    ``rtcIntersect16``), rounded to float32 as they are read; writes distance (``tfar``
    where missed) and primitive (-1 where missed) of every ray, u and v of the rays that
    hit (a missed ray's are left as they were)."""
    f, u, packet, valid, valid_address = packet_buffer()
    for start in range(0, origins.shape[0], LANES):
        count = _fill_packet(f, u, valid, origins, directions, tfar, start)
        call4(fn16, valid_address, scene, packet, 0)
        for k in range(count):
            primitive[start + k] = lane_primitive(u, k)
            distance[start + k] = f[RAY_TFAR * LANES + k]
            if primitive[start + k] >= 0:
                u_out[start + k] = f[HIT_U * LANES + k]
                v_out[start + k] = f[HIT_V * LANES + k]


@njit(nogil=True, cache=True)
def occluded_rays(fn16, scene, origins, directions, tfar, occluded):
    """Any-hit queries of rays (N, 3) of any float type, sixteen to a packet (``fn16`` is
    ``rtcOccluded16``); writes ``occluded`` (bool)."""
    f, u, packet, valid, valid_address = packet_buffer()
    for start in range(0, origins.shape[0], LANES):
        count = _fill_packet(f, u, valid, origins, directions, tfar, start)
        call4(fn16, valid_address, scene, packet, 0)
        for k in range(count):
            occluded[start + k] = f[RAY_TFAR * LANES + k] < 0.0
