"""What one area-light sample is, and how samples sum: the numpy definition of the soft
reference's estimator (:mod:`reference.area` describes the estimator and its rules).

Sample ``j`` of pixel ``i`` for light ``k``: a counter-based hash of ``(seed, k, i, j)``
(:func:`pixel_keys`, :func:`stratified_unit_square`) gives a point of the light's parameter
square in a jittered 4x4 grid; :func:`sample_light` turns it into a shadow ray and its
weight; ``_Sums`` keeps the running sums of the ratio estimator per pixel and
``_ratio_estimate`` turns them into ``V``, ``s`` and whether the samples disagree. These
functions are the oracle that :mod:`reference.area_kernels` reproduces bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from shadowproof.scenes.model import Light

#: Side of the jittered grid of one block of samples; a block holds its square.
STRATA_SIDE = 4
BLOCK_SAMPLES = STRATA_SIDE * STRATA_SIDE
#: Shadow rays stop this share short of the light point, so geometry flush with the
#: emitter (a ceiling around a ceiling light) does not hide it through rounding.
LIGHT_END_SHARE = 1e-5

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def _whole_blocks(samples: int) -> int:
    """``samples`` rounded up to whole blocks (at least one)."""
    return BLOCK_SAMPLES * max(1, math.ceil(samples / BLOCK_SAMPLES))


# --- randomness -------------------------------------------------------------------------


def _splitmix(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser on a uint64 array (wrapping arithmetic, no warnings)."""
    x = x ^ (x >> np.uint64(30))
    x = x * _MIX1
    x = x ^ (x >> np.uint64(27))
    x = x * _MIX2
    return x ^ (x >> np.uint64(31))


def pixel_keys(seed: int, light_index: int, pixels: np.ndarray) -> np.ndarray:
    """A 64-bit random key per pixel index, from the seed and the light, (N,) uint64."""
    base = _splitmix(np.array([seed], np.uint64) + _GOLDEN)
    base = _splitmix(base ^ np.array([light_index], np.uint64))
    return _splitmix(base ^ (np.asarray(pixels, np.uint64) * _GOLDEN))


def stratified_unit_square(keys: np.ndarray, sample_index: np.ndarray):
    """Sample ``sample_index`` of the pixels with ``keys``: jittered 4x4 blocks over [0, 1)^2.

    Returns
    -------
    u1, u2 : (N,) float64
    """
    h = _splitmix(keys ^ (np.asarray(sample_index, np.uint64) * _GOLDEN))
    j1 = (h >> np.uint64(32)).astype(np.float64) * 2.0**-32
    j2 = (h & np.uint64(0xFFFFFFFF)).astype(np.float64) * 2.0**-32
    stratum = np.asarray(sample_index, np.int64) % BLOCK_SAMPLES
    return ((stratum % STRATA_SIDE + j1) / STRATA_SIDE, (stratum // STRATA_SIDE + j2) / STRATA_SIDE)


# --- light geometry ---------------------------------------------------------------------


def _orthonormal_basis(n: np.ndarray):
    """Two unit vectors completing unit ``n`` (N, 3) to a frame (Duff et al. 2017)."""
    sign = np.where(n[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    e1 = np.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    e2 = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return e1, e2


def _concentric_disk(u1, u2):
    """Shirley and Chiu's map of the unit square onto the unit disk (keeps strata compact)."""
    a, b = 2.0 * u1 - 1.0, 2.0 * u2 - 1.0
    first = np.abs(a) > np.abs(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(first, a, b)
        phi = np.where(first, (np.pi / 4.0) * (b / a), np.pi / 2.0 - (np.pi / 4.0) * (a / b))
    phi = np.where((a == 0.0) & (b == 0.0), 0.0, phi)
    return r * np.cos(phi), r * np.sin(phi)


def emitter_normal(light: Light) -> np.ndarray | None:
    """Unit normal of a one-sided emitter's front (rect: ``cross(u, v)``); None for spheres."""
    if light.shape == "rect":
        n = np.cross(light.u, light.v)
        return n / np.linalg.norm(n)
    if light.shape == "disk":
        n = np.asarray(light.normal, np.float64)
        return n / np.linalg.norm(n)
    return None


def receives_area_light(
    light: Light, points: np.ndarray, normals: np.ndarray, origin: np.ndarray
) -> np.ndarray:
    """Which points have part of the light's emitting side above their horizon.

    Parameters
    ----------
    points, normals : (N, 3) float64
        Camera-relative surface points and their camera-facing unit normals.
    origin : (3,) float64
        World position of the camera-relative frame's origin.

    Returns
    -------
    receives : (N,) bool
        For rect and disk, the point lies strictly in front of the emitter's plane and some
        of the emitter lies strictly above its tangent plane; for a sphere, outside the
        sphere with some of it above the tangent plane.
    """
    centre = np.asarray(light.position, np.float64) - origin
    delta = centre - points
    if light.shape == "sphere":
        dist = np.linalg.norm(delta, axis=1)
        return (dist > light.radius) & (np.einsum("ij,ij->i", normals, delta) > -light.radius)
    n_light = emitter_normal(light)
    in_front = (points - centre) @ n_light > 0.0
    height = np.einsum("ij,ij->i", normals, delta)  # of the centre above the tangent plane
    if light.shape == "rect":
        u, v = np.asarray(light.u, np.float64), np.asarray(light.v, np.float64)
        reach = 0.5 * (np.abs(normals @ u) + np.abs(normals @ v))  # highest corner
    else:  # disk: the rim point farthest along the normal
        along = normals @ n_light
        reach = light.radius * np.sqrt(np.maximum(0.0, 1.0 - along * along))
    return in_front & (height + reach > 0.0)


def sample_light(
    light: Light,
    points: np.ndarray,
    normals: np.ndarray,
    origin: np.ndarray,
    u1: np.ndarray,
    u2: np.ndarray,
):
    """Shadow rays from ``points`` towards light samples ``(u1, u2)``, and their weights.

    Parameters
    ----------
    points, normals : (N, 3) float64
        Camera-relative ray origins (already offset off their surface) and unit normals.
    u1, u2 : (N,) float64
        Sample positions in the light's parameter square [0, 1)^2.

    Returns
    -------
    directions : (N, 3) float64
        Unit directions of the shadow rays.
    distances : (N,) float64
        Distance to the light sample.
    weights : (N,) float64
        The estimator's weight: ``G`` for rect and disk (area sampling),
        ``cos(theta_point)`` for a sphere (solid-angle sampling); 0 where the sample is
        below the horizon or behind a one-sided emitter.
    """
    centre = np.asarray(light.position, np.float64) - origin
    if light.shape == "sphere":
        to_centre = centre - points
        dist_c = np.linalg.norm(to_centre, axis=1)
        w_axis = to_centre / dist_c[:, None]
        sin2_max = np.minimum((light.radius / dist_c) ** 2, 1.0)
        cos_max = np.sqrt(1.0 - sin2_max)
        one_minus_cos = u1 * sin2_max / (1.0 + cos_max)  # 1 - cos(theta), stable for small lights
        cos_t = 1.0 - one_minus_cos
        sin_t = np.sqrt(np.maximum(0.0, one_minus_cos * (2.0 - one_minus_cos)))
        phi = 2.0 * np.pi * u2
        e1, e2 = _orthonormal_basis(w_axis)
        d = (
            e1 * (sin_t * np.cos(phi))[:, None]
            + e2 * (sin_t * np.sin(phi))[:, None]
            + w_axis * cos_t[:, None]
        )
        along = dist_c * cos_t
        chord = np.sqrt(np.maximum(0.0, light.radius**2 - (dist_c * sin_t) ** 2))
        distance = along - chord
        weight = np.maximum(0.0, np.einsum("ij,ij->i", normals, d))
        return d, distance, weight
    n_light = emitter_normal(light)
    if light.shape == "rect":
        u, v = np.asarray(light.u, np.float64), np.asarray(light.v, np.float64)
        x = centre + (u1 - 0.5)[:, None] * u + (u2 - 0.5)[:, None] * v
    else:
        e1, e2 = _orthonormal_basis(n_light[None])
        a, b = _concentric_disk(u1, u2)
        x = centre + light.radius * (a[:, None] * e1 + b[:, None] * e2)
    delta = x - points
    dist2 = np.einsum("ij,ij->i", delta, delta)
    distance = np.sqrt(dist2)
    d = delta / distance[:, None]
    cos_point = np.maximum(0.0, np.einsum("ij,ij->i", normals, d))
    cos_light = np.maximum(0.0, -(d @ n_light))
    return d, distance, cos_point * cos_light / dist2


# --- the ratio estimator's sums ---------------------------------------------------------


class _Sums:
    """Running sums per pixel of the ratio estimator: n, sum w, sum w vis, w^2, w^2 vis."""

    def __init__(self, n: int):
        self.count = np.zeros(n, np.int64)
        self.lit = np.zeros(n, np.int64)  # samples with w > 0 that reached the light
        self.weighted = np.zeros(n, np.int64)  # samples with w > 0
        self.w = np.zeros(n)
        self.wv = np.zeros(n)
        self.w2 = np.zeros(n)
        self.w2v = np.zeros(n)

    def add(self, pixel, weight, visible, minlength, live=None):
        """Add samples (``pixel`` sorted); ``live`` (``weight > 0``) if already known,
        None when every sample is live."""
        self.count += np.bincount(pixel, minlength=minlength)
        if live is None:
            self.weighted += np.bincount(pixel, minlength=minlength)
            self.lit += np.bincount(pixel[visible], minlength=minlength)
        else:
            self.weighted += np.bincount(pixel[live], minlength=minlength)
            self.lit += np.bincount(pixel[live & visible], minlength=minlength)
        wv = np.where(visible, weight, 0.0)
        self.w += np.bincount(pixel, weights=weight, minlength=minlength)
        self.wv += np.bincount(pixel, weights=wv, minlength=minlength)
        self.w2 += np.bincount(pixel, weights=weight * weight, minlength=minlength)
        self.w2v += np.bincount(pixel, weights=wv * weight, minlength=minlength)

    def estimate(self, pixels=slice(None)):
        """``(V, s, disagree)`` per pixel (of ``pixels``, default all); V and s are NaN
        where no sample had weight."""
        return _ratio_estimate(
            self.count[pixels],
            self.lit[pixels],
            self.weighted[pixels],
            self.w[pixels],
            self.wv[pixels],
            self.w2[pixels],
            self.w2v[pixels],
        )


def _ratio_estimate(count, lit, weighted, w, wv, w2, w2v):
    """The ratio estimate, its standard error and whether samples disagree, from running sums.

    All arguments are arrays of one shape: sample count, lit and weighted sample counts,
    and the sums of w, w vis, w^2 and w^2 vis. V and s are NaN where no sample had weight.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        vis = wv / w
        # sum w^2 (vis - V)^2 with vis in {0, 1}: sum w^2 vis (1 - 2V) + V^2 sum w^2.
        spread = np.maximum(0.0, w2v * (1.0 - 2.0 * vis) + vis * vis * w2)
        n = count.astype(np.float64)
        stderr = np.sqrt(n / np.maximum(n - 1.0, 1.0) * spread) / w
    disagree = (lit > 0) & (lit < weighted)
    agree = (weighted > 0) & ~disagree
    vis = np.where(agree, np.where(lit > 0, 1.0, 0.0), vis)  # exact, no rounding
    stderr = np.where(agree, 0.0, stderr)
    return vis, stderr, disagree
