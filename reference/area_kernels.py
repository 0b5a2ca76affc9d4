"""The per-sample work of the soft reference in numba kernels that call Embree 4 directly.

:func:`sample_round` draws a sampling round of :mod:`reference.area` for the pixels it is
given: for every sample, the SplitMix64 counter hash, the jittered stratum, the light
sample (rect, disk through the concentric map, sphere by its cone), the weight, the shadow
ray and its any-hit query, and the pixel's running sums. It runs without the GIL, so the
row bands of a frame (:mod:`reference.parallel`) overlap.

A block of 16 samples of one pixel (one jittered grid over the light: one origin, nearby
directions) goes to Embree as one packet, ``rtcOccluded16`` of the ``libembree4`` that
:mod:`reference.embree4` loads, with the lanes of zero weight masked off: 20 ns a ray
against 35 ns for ``rtcOccluded1`` on ``soft_contact``'s rays. Its answers are the
single-ray queries' (embreex's own loop of ``rtcOccluded1``) on every ray the tests and
the built-in soft scenes trace (``tests/test_soft_kernels.py`` compares them ray by ray;
the 35 M rays of ``soft_contact`` at 640x480 give bit-identical sums): Embree runs the
same ray-triangle test per lane. That is checked, not promised by Embree's documentation.

Same numbers as the numpy functions of :mod:`reference.area`, bit for bit
------------------------------------------------------------------------------
Those functions stay the definition (and the oracle ``tests/test_soft_kernels.py``
compares against); each operation here is written to round exactly as theirs do:

- every elementwise expression in the same order of operations; LLVM contracts nothing
  into a fused multiply-add without ``fastmath``, which stays off;
- ``math.sqrt`` is correctly rounded, as ``np.sqrt`` is; ``math.cos`` and ``math.sin``
  (the C library's) give numpy's ``np.cos`` and ``np.sin`` on the phases the samplers use
  (none of 2 M random phases in [-pi/4, 3 pi/4] differed);
- ``np.einsum("ij,ij->i", a, b)`` over 3 columns sums its products as
  ``(a0 b0 + a2 b2) + a1 b1``: numpy's AVX-512 kernel loads the 3 products into one
  8-lane register and reduces it as a tree (:func:`einsum_dot3`);
- ``a @ n`` for an (N, 3) array and a 3-vector goes to BLAS (OpenBLAS's ``dgemv``), which
  computes ``fma(a2, n2, fma(a0, n0, a1 n1))`` (:func:`blas_dot3`);
- ``np.linalg.norm(a, axis=1)`` is ``sqrt((a0^2 + a1^2) + a2^2)``;
- ``np.bincount(pixel, weights)`` adds a chunk's weights in order into a zeroed array,
  which is then added to the running sums: a pixel's samples of one round are summed in
  order from 0 and that sum added to the pixel's running sum, as here.

The two dot-product orders are those of this numpy build on an AVX-512 CPU; on a CPU
whose numpy kernels reduce in another order the numpy functions themselves round
differently, while these kernels keep the orders above everywhere.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from .embree4 import LANES, RAY_TFAR, call4, packet_buffer, set_lane

#: Light shapes as the kernels know them.
RECT, DISK, SPHERE = 0, 1, 2
SHAPE_CODES = {"rect": RECT, "disk": DISK, "sphere": SPHERE}

# SplitMix64's constants (reference.area), as uint64 scalars numba keeps unsigned.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_LOW32 = np.uint64(0xFFFFFFFF)
_S27, _S30, _S31, _S32 = np.uint64(27), np.uint64(30), np.uint64(31), np.uint64(32)
_TWO_TO_MINUS_32 = 2.0**-32
_QUARTER_PI = np.pi / 4.0
_HALF_PI = np.pi / 2.0
_TWO_PI = 2.0 * np.pi
#: Samples whose light points are computed before their rays are traced, as one packet:
#: one block of the jittered grid (reference.area.BLOCK_SAMPLES).
BATCH_SAMPLES = 16


@intrinsic
def fma(typingctx, x, y, z):
    """``fma(x, y, z)``: ``x y + z`` rounded once (LLVM's ``llvm.fma.f64``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, values):
        double = ir.DoubleType()
        fn = builder.module.declare_intrinsic(
            "llvm.fma", [double], ir.FunctionType(double, [double] * 3)
        )
        return builder.call(fn, values)

    return sig, codegen


@njit(nogil=True, cache=True, inline="always")
def einsum_dot3(a0, a1, a2, b0, b1, b2):
    """``np.einsum("ij,ij->i", a, b)`` of one row (see the module docstring)."""
    return (a0 * b0 + a2 * b2) + a1 * b1


@njit(nogil=True, cache=True, inline="always")
def blas_dot3(a0, a1, a2, n0, n1, n2):
    """``a @ n`` of one row of an (N, 3) float64 array (see the module docstring)."""
    return fma(a2, n2, fma(a0, n0, a1 * n1))


@njit(nogil=True, cache=True, inline="always")
def maximum0(x):
    """``np.maximum(0.0, x)``: NaN stays NaN."""
    return x if (x > 0.0 or x != x) else 0.0


@njit(nogil=True, cache=True, inline="always")
def splitmix(x):
    """SplitMix64's finaliser of one uint64 (wrapping arithmetic)."""
    x = x ^ (x >> _S30)
    x = x * _MIX1
    x = x ^ (x >> _S27)
    x = x * _MIX2
    return x ^ (x >> _S31)


@njit(nogil=True, cache=True, inline="always")
def stratified_sample(key, j):
    """Sample ``j`` of the pixel with ``key`` in [0, 1)^2 (``area.stratified_unit_square``)."""
    h = splitmix(key ^ (np.uint64(j) * _GOLDEN))
    j1 = np.float64(h >> _S32) * _TWO_TO_MINUS_32
    j2 = np.float64(h & _LOW32) * _TWO_TO_MINUS_32
    stratum = j % 16
    return (np.float64(stratum % 4) + j1) / 4.0, (np.float64(stratum // 4) + j2) / 4.0


@njit(nogil=True, cache=True, inline="always")
def concentric_polar(u1, u2):
    """Shirley and Chiu's map of one point in polar form, ``(r, phi)``: the point on the
    unit disk is ``(r cos phi, r sin phi)`` (``area._concentric_disk``)."""
    a = 2.0 * u1 - 1.0
    b = 2.0 * u2 - 1.0
    if abs(a) > abs(b):
        return a, _QUARTER_PI * (b / a)
    if b == 0.0:  # and so a == 0: the centre
        return b, 0.0
    return b, _HALF_PI - _QUARTER_PI * (a / b)


@njit(nogil=True, cache=True, error_model="numpy")
def sample_round(
    occluded_fn,
    scene,
    shape,
    centre,
    axis_u,
    axis_v,
    n_light,
    e1,
    e2,
    radius,
    radius2,
    light_end,
    active,
    extra,
    keys,
    origins,
    normals,
    count,
    lit,
    weighted,
    w_sum,
    wv_sum,
    w2_sum,
    w2v_sum,
    sample_weight,
    sample_visible,
):
    """Draw ``extra[t]`` more samples for each pixel ``active[t]`` and add them to its sums.

    Parameters
    ----------
    occluded_fn, scene : int
        ``rtcOccluded16``'s address and the shadow casters' ``RTCScene``; ``scene`` 0
        when nothing casts shadows (every ray reaches the light).
    shape : int
        ``RECT``, ``DISK`` or ``SPHERE``.
    centre : (3,) float64
        Camera-relative light position.
    axis_u, axis_v : (3,) float64
        A rect's edge vectors.
    n_light, e1, e2 : (3,) float64
        A one-sided emitter's unit normal; a disk's frame (``area._orthonormal_basis``).
    radius, radius2 : float
        A disk's or sphere's radius and ``radius ** 2``.
    light_end : float
        ``1 - LIGHT_END_SHARE``: the share of the distance to the light a ray searches.
    active, extra : (A,) int64
        Pixels (indices into the per-pixel arrays) and how many samples each gets.
    keys : (M,) uint64
        Random key per pixel (``area.pixel_keys``).
    origins, normals : (M, 3) float64
        Offset shadow-ray origins and unit normals.
    count, lit, weighted : (M,) int64
        Running sums, updated in place: samples drawn, lit, of positive weight.
    w_sum, wv_sum, w2_sum, w2v_sum : (M,) float64
        Running sums of w, w vis, w^2, w^2 vis, updated in place.
    sample_weight : (sum(extra),) float64, or empty
    sample_visible : (sum(extra),) bool, or empty
        Where not empty, every sample's weight and whether its ray reached the light
        (False where it traced none), pixel after pixel in ``active`` order
        (``area.uniform_error_curve`` sums them itself).

    Returns
    -------
    rays : int
        Shadow rays traced (samples of zero weight trace none).
    """
    packet, packet_u, packet_address, valid, valid_address = packet_buffer()
    # One block of samples at a time, in stages: the light samples (arithmetic only, in
    # loops the compiler vectorises, apart from the cosines and sines), then their rays
    # and the sums, in sample order.
    c1 = np.empty(BATCH_SAMPLES)
    c2 = np.empty(BATCH_SAMPLES)
    c3 = np.empty(BATCH_SAMPLES)
    cosine = np.empty(BATCH_SAMPLES)
    sine = np.empty(BATCH_SAMPLES)
    ray_dir = np.empty((3, BATCH_SAMPLES), np.float32)
    ray_tfar = np.empty(BATCH_SAMPLES, np.float32)
    ray_weight = np.empty(BATCH_SAMPLES)
    rays = 0
    recording = sample_weight.shape[0] > 0
    written = 0
    cx, cy, cz = centre[0], centre[1], centre[2]
    ux, uy, uz = axis_u[0], axis_u[1], axis_u[2]
    vx, vy, vz = axis_v[0], axis_v[1], axis_v[2]
    e1x, e1y, e1z = e1[0], e1[1], e1[2]
    e2x, e2y, e2z = e2[0], e2[1], e2[2]
    lx, ly, lz = n_light[0], n_light[1], n_light[2]
    for t in range(active.shape[0]):
        i = active[t]
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        ox32, oy32, oz32 = np.float32(ox), np.float32(oy), np.float32(oz)
        key = keys[i]
        # The cone a sphere subtends, the same for every sample (unused for rect, disk).
        tx, ty, tz = cx - ox, cy - oy, cz - oz
        dist_c = math.sqrt((tx * tx + ty * ty) + tz * tz)
        wx, wy, wz = tx / dist_c, ty / dist_c, tz / dist_c
        ratio = radius / dist_c
        sin2_max = min(ratio * ratio, 1.0)
        cos_max = math.sqrt(1.0 - sin2_max)
        sign = 1.0 if wz >= 0.0 else -1.0
        ba = -1.0 / (sign + wz)
        bb = wx * wy * ba
        b1x, b1y, b1z = 1.0 + sign * (wx * wx) * ba, sign * bb, -sign * wx
        b2x, b2y, b2z = bb, sign + (wy * wy) * ba, -wy
        s_w = 0.0
        s_wv = 0.0
        s_w2 = 0.0
        s_w2v = 0.0
        n_lit = 0
        n_weighted = 0
        first = count[i]
        end = first + extra[t]
        for block in range(first, end, BATCH_SAMPLES):
            size = min(BATCH_SAMPLES, end - block)
            # 1. Points in the light's square; for rect the light point (c1..c3), for disk
            #    the concentric map's radius and angle (c1, c2), for a sphere the cone's
            #    cos and sin theta and phi (c1, c2, c3).
            if shape == RECT:
                for k in range(size):
                    u1, u2 = stratified_sample(key, block + k)
                    s1, s2 = u1 - 0.5, u2 - 0.5
                    c1[k] = (cx + s1 * ux) + s2 * vx
                    c2[k] = (cy + s1 * uy) + s2 * vy
                    c3[k] = (cz + s1 * uz) + s2 * vz
            elif shape == DISK:
                for k in range(size):
                    u1, u2 = stratified_sample(key, block + k)
                    c1[k], c2[k] = concentric_polar(u1, u2)
            else:
                for k in range(size):
                    u1, u2 = stratified_sample(key, block + k)
                    one_minus_cos = u1 * sin2_max / (1.0 + cos_max)
                    c1[k] = 1.0 - one_minus_cos
                    c2[k] = math.sqrt(maximum0(one_minus_cos * (2.0 - one_minus_cos)))
                    c3[k] = _TWO_PI * u2
            # 2. The angles' cosines and sines (the C library's, one call each).
            if shape == DISK:
                for k in range(size):
                    cosine[k] = math.cos(c2[k])
                    sine[k] = math.sin(c2[k])
            elif shape == SPHERE:
                for k in range(size):
                    cosine[k] = math.cos(c3[k])
                    sine[k] = math.sin(c3[k])
            # 3. Directions, distances and weights.
            if shape == SPHERE:
                for k in range(size):
                    cos_t, sin_t = c1[k], c2[k]
                    sc = sin_t * cosine[k]
                    ss = sin_t * sine[k]
                    dx = (b1x * sc + b2x * ss) + wx * cos_t
                    dy = (b1y * sc + b2y * ss) + wy * cos_t
                    dz = (b1z * sc + b2z * ss) + wz * cos_t
                    along = dist_c * cos_t
                    across = dist_c * sin_t
                    distance = along - math.sqrt(maximum0(radius2 - across * across))
                    ray_dir[0, k] = dx
                    ray_dir[1, k] = dy
                    ray_dir[2, k] = dz
                    ray_tfar[k] = distance * light_end
                    ray_weight[k] = maximum0(einsum_dot3(nx, ny, nz, dx, dy, dz))
            else:
                for k in range(size):
                    if shape == RECT:
                        px, py, pz = c1[k], c2[k], c3[k]
                    else:
                        a, b = c1[k] * cosine[k], c1[k] * sine[k]
                        px = cx + radius * (a * e1x + b * e2x)
                        py = cy + radius * (a * e1y + b * e2y)
                        pz = cz + radius * (a * e1z + b * e2z)
                    qx, qy, qz = px - ox, py - oy, pz - oz
                    dist2 = einsum_dot3(qx, qy, qz, qx, qy, qz)
                    distance = math.sqrt(dist2)
                    dx, dy, dz = qx / distance, qy / distance, qz / distance
                    cos_point = maximum0(einsum_dot3(nx, ny, nz, dx, dy, dz))
                    cos_light = maximum0(-blas_dot3(dx, dy, dz, lx, ly, lz))
                    ray_dir[0, k] = dx
                    ray_dir[1, k] = dy
                    ray_dir[2, k] = dz
                    ray_tfar[k] = distance * light_end
                    ray_weight[k] = cos_point * cos_light / dist2
            # 4. The block's rays as one packet (lanes of zero weight masked off), then
            #    the sums in sample order.
            for k in range(BATCH_SAMPLES):
                live = k < size and ray_weight[k] > 0.0
                valid[k] = -1 if live else 0
                if live:
                    set_lane(
                        packet,
                        packet_u,
                        k,
                        ox32,
                        oy32,
                        oz32,
                        ray_dir[0, k],
                        ray_dir[1, k],
                        ray_dir[2, k],
                        ray_tfar[k],
                    )
            if scene != 0:
                call4(occluded_fn, valid_address, scene, packet_address, 0)
            for k in range(size):
                weight = ray_weight[k]
                wv = 0.0
                visible = False
                if weight > 0.0:
                    n_weighted += 1
                    # Embree sets an occluded ray's tfar to -inf.
                    if scene == 0 or packet[RAY_TFAR * LANES + k] >= 0.0:
                        n_lit += 1
                        wv = weight
                        visible = True
                if recording:
                    sample_weight[written] = weight
                    sample_visible[written] = visible
                    written += 1
                s_w += weight
                s_wv += wv
                s_w2 += weight * weight
                s_w2v += wv * weight
        rays += n_weighted
        count[i] += extra[t]
        lit[i] += n_lit
        weighted[i] += n_weighted
        w_sum[i] += s_w
        wv_sum[i] += s_wv
        w2_sum[i] += s_w2
        w2v_sum[i] += s_w2v
    return rays
