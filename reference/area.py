"""The soft-shadow reference: fractional visibility of area lights, with a standard error.

What is estimated (metrics.md)
------------------------------
For a surface point ``p`` with normal ``n`` and an area light, the visibility is the
unoccluded share of the irradiance the light would deliver,

    V(p) = integral of vis(p, x) G(p, x) dA(x) / integral of G(p, x) dA(x),
    G = cos(theta_point) cos(theta_light) / r^2,

where one-sided emitters (rect, disk) count only their front (``cos(theta_light) > 0``).

How it is sampled
-----------------
- **rect and disk: by area.** Points are spread uniformly over the emitter (the disk
  through Shirley and Chiu's concentric map, which keeps strata compact); each sample's
  weight is its ``G`` (the constant area pdf cancels). Area sampling covers exactly the
  emitter, is exact for any emitter-receiver geometry and keeps the strata of the light's
  own parametrisation, which is what a penumbra edge sweeps across.
- **sphere: by solid angle.** Directions are uniform in the cone the sphere subtends
  (Shirley and Wang's cone sampling), and the ray ends at the near side of the sphere.
  For a uniformly emitting sphere ``G dA = cos(theta_point) d(omega)`` over the visible
  cap, so the weight is ``cos(theta_point)``. Area sampling would waste half the samples
  on the far side of the sphere and give ``1 / r^2`` weights that vary far more.

The estimator is the ratio ``V = sum(w vis) / sum(w)`` over the same samples, so an
unoccluded light gives exactly 1 and an entirely hidden one exactly 0, whatever the
weights; its bias is O(1/n) and far below the standard error. The standard error is the
delta-method one for a ratio,

    s^2 = n / (n - 1) * sum(w^2 (vis - V)^2) / sum(w)^2,

the iid formula. Samples are stratified (each block of 16 is a jittered 4x4 grid over the
light's parameter square), which only lowers the true error, so ``s`` is conservative.

Adaptive rule
-------------
Every receiving pixel first gets ``initial_samples`` (16). A pixel then gets more when its
samples disagree (some blocked, some not) and it has fewer than ``2 * initial_samples``,
or when ``s > target_stderr``; never more than ``max_samples``. Each further round gives a
pixel the samples its current ``s`` predicts it needs (``n (s / target)^2 - n``), at least
one block and at most doubling its count (a young estimate of ``s`` is noisy). A pixel
whose samples all agree has ``s = 0`` and stops, unless a pixel beside it in its image row
disagrees: then it is confirmed with ``FRINGE_SAMPLES`` (256), since a pixel that sees 5 %
of the light agrees on all of 16 samples 44 % of the time. A confirmed pixel that now
disagrees joins the penumbra and its neighbours are checked in turn, so the penumbra grows
along rows until its fringe is confirmed. (Rows only: a band of rows traced in another
thread never needs its neighbours'.) An isolated sliver narrower than a sixteenth of the
light's extent, with no disagreeing pixel in its row, can still be missed.

Determinism: sample ``j`` of pixel ``i`` for light ``k`` comes from a counter-based hash of
``(reference.seed, k, i, j)`` (SplitMix64), so the result does not depend on how rays are
batched or split across threads, and a uniform reference shares its first samples with
an adaptive one of the same seed.

How it runs
-----------
The numpy functions below (:func:`stratified_unit_square`, :func:`sample_light`,
``_Sums``) define every sample and every sum. A sampling round is drawn by
:func:`reference.area_kernels.sample_round`, a numba kernel that does a sample's hash,
light point, weight, shadow ray (Embree any-hit queries, 16 rays a packet) and sums in
one loop without the GIL, rounding every operation as the numpy functions do: the same numbers, bit for
bit (``tests/test_soft_kernels.py`` against ``trace_area_light(oracle=True)``). A large
round is cut at pixel boundaries into pieces that the calling thread and the process's
sampling threads draw together (:func:`_draw_round`), since the penumbra, and so the work,
is not spread evenly over a frame's row bands. The adaptive control (which pixels get how
many more samples, the fringe) stays in numpy, per pixel.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from shadowproof.scenes.errors import UserError
from shadowproof.scenes.model import Light, ReferenceSettings

from .embree import RayCaster, default_workers, embree
from .rays import offset_origins

#: Default target for every pixel's standard error ``s(p)``: one hundredth of the
#: visibility range, below the 8-bit step a display can show (1/255 ~ 0.004 is tighter than
#: any real-time soft shadow is judged by; 0.01 keeps the reference several times more
#: exact than the errors it is meant to measure).
DEFAULT_TARGET_STDERR = 0.01
#: Samples every receiving pixel starts with: one 4x4 jittered grid over the light.
DEFAULT_INITIAL_SAMPLES = 16
#: Default cap per pixel. A half-lit pixel needs about 0.25 / target^2 = 2500 samples to
#: reach s = 0.01, so the cap sits above that (a power of two, a whole number of blocks).
DEFAULT_MAX_SAMPLES = 4096
#: Side of the jittered grid of one block of samples; a block holds its square.
STRATA_SIDE = 4
BLOCK_SAMPLES = STRATA_SIDE * STRATA_SIDE
#: A further round at most multiplies a pixel's sample count by (1 + this).
MAX_GROWTH = 1.0
#: Samples that confirm a unanimous pixel beside the penumbra: a pixel seeing 2 % of the
#: light still agrees on all of them with probability 0.98^256 < 0.6 %.
FRINGE_SAMPLES = 256
#: Samples handled at once (memory: about 200 bytes each in flight). 2^16 keeps a chunk's
#: temporaries (about 13 MB) near the 4 MB L2 caches of the 2-core machine; 2^20 spilled
#: them to memory and spent 1.6 times the CPU time on soft_contact. Results do not depend
#: on it: a chunk holds whole pixels, and every sum is per pixel.
SAMPLE_CHUNK = 1 << 16
#: Samples per chunk of :func:`uniform_error_curve` drawn by the kernels: their per-sample
#: weights and visibilities (9 bytes a sample) and the numpy block sums over them. Results
#: do not depend on it (every sum is per pixel).
UNIFORM_KERNEL_CHUNK = 1 << 20
#: Samples of one piece of a sampling round: the pieces of a round are drawn by the
#: sampling threads (:func:`_draw_round`). Small enough that a round of the few hundred
#: penumbra pixels of one row band still splits across the cores (the bands of a frame
#: carry very different shares of the penumbra: 83 % of soft_contact's samples fall in
#: one of its 4 bands), large enough that a piece's Python overhead (~20 us) is below 1 %
#: of its kernel time (~1.5 ms at 2^15 samples).
ROUND_PIECE_SAMPLES = 1 << 15
#: Shadow rays stop this share short of the light point, so geometry flush with the
#: emitter (a ceiling around a ceiling light) does not hide it through rounding.
LIGHT_END_SHARE = 1e-5

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


class ReferenceSettingsError(UserError):
    """Invalid soft-reference settings (a bad ``--reference-*`` value): the CLI prints the
    message as one line and exits with code 2."""


@dataclass(frozen=True)
class SoftSettings:
    """How area-light visibility is sampled (see the module docstring).

    Attributes
    ----------
    target_stderr : float
        Per-pixel standard error at which a pixel stops getting samples; 0 sends every
        pixel whose samples disagree to the cap.
    initial_samples : int
        Samples every receiving pixel starts with (a multiple of 16).
    max_samples : int
        Cap per pixel (a multiple of 16). ``initial_samples == max_samples`` is uniform
        sampling: every receiving pixel gets exactly that many.
    seed : int
        ``reference.seed``.
    """

    target_stderr: float = DEFAULT_TARGET_STDERR
    initial_samples: int = DEFAULT_INITIAL_SAMPLES
    max_samples: int = DEFAULT_MAX_SAMPLES
    seed: int = 0

    @property
    def uniform(self) -> bool:
        return self.initial_samples >= self.max_samples

    def as_dict(self) -> dict:
        return asdict(self)


def _whole_blocks(samples: int) -> int:
    return BLOCK_SAMPLES * max(1, math.ceil(samples / BLOCK_SAMPLES))


def soft_settings(
    reference: ReferenceSettings,
    samples: int | None = None,
    target_stderr: float | None = None,
    uniform: bool = False,
) -> SoftSettings:
    """The soft-reference settings of a scene, with command-line overrides.

    Parameters
    ----------
    reference : ReferenceSettings
        The scene's ``[reference]`` table: ``samples`` is the cap per pixel, ``seed`` the seed.
    samples : int or None
        Overrides ``reference.samples`` (``--reference-samples``).
    target_stderr : float or None
        Overrides ``reference.target_stderr``, itself defaulting to
        ``DEFAULT_TARGET_STDERR`` (``--reference-stderr``).
    uniform : bool
        Every receiving pixel gets exactly the cap: the brute-force reference.

    Counts are rounded up to whole blocks of 16 samples.
    """
    cap = samples if samples is not None else reference.samples
    if target_stderr is None:
        target_stderr = reference.target_stderr
    if cap is not None and cap < 1:
        raise ReferenceSettingsError(
            f"reference.samples (--reference-samples): {cap} is not "
            "a positive count; expected an integer >= 1"
        )
    if target_stderr is not None and not (0.0 <= target_stderr < 1.0):
        raise ReferenceSettingsError(
            f"reference.target_stderr (--reference-stderr): {target_stderr} is not in [0, 1)"
        )
    cap = _whole_blocks(cap) if cap is not None else DEFAULT_MAX_SAMPLES
    initial = cap if uniform else min(DEFAULT_INITIAL_SAMPLES, cap)
    return SoftSettings(
        target_stderr=DEFAULT_TARGET_STDERR if target_stderr is None else float(target_stderr),
        initial_samples=initial,
        max_samples=cap,
        seed=int(reference.seed),
    )


@dataclass(eq=False)
class SoftLightVisibility:
    """Visibility of one area light, per pixel, estimated by shadow rays.

    Attributes
    ----------
    visibility : (H, W) float32
        ``V`` in [0, 1]; 0 where the surface receives nothing; NaN where the primary ray
        missed.
    stderr : (H, W) float32
        Standard error ``s`` of ``visibility``; 0 where every sample agreed or nothing is
        received; NaN where missed.
    samples : (H, W) int32
        Light samples drawn per pixel (0 where nothing is received).
    receives : (H, W) bool
        Some of the light's emitting side lies above the surface's horizon.
    shadow_rays : int
        Rays traced (samples with a zero weight, below the horizon, trace none).
    area_light_samples : int
        Light samples drawn, all pixels together.
    settings : dict
        The :class:`SoftSettings` used.
    """

    visibility: np.ndarray
    stderr: np.ndarray
    samples: np.ndarray
    receives: np.ndarray
    shadow_rays: int
    area_light_samples: int
    settings: dict

    @property
    def max_stderr(self) -> float:
        s = self.stderr[self.receives]
        return float(s.max()) if s.size else 0.0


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


# --- the adaptive estimator -------------------------------------------------------------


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


def trace_area_light(
    light: Light,
    light_index: int,
    points: np.ndarray,
    normals: np.ndarray,
    magnitude: np.ndarray,
    hit: np.ndarray,
    caster,
    origin: np.ndarray,
    shape: tuple[int, int],
    settings: SoftSettings,
    first_pixel: int = 0,
    oracle: bool = False,
) -> SoftLightVisibility:
    """Estimate one area light's visibility at every seen point (see the module docstring).

    Parameters
    ----------
    points, normals : (N, 3) float64
        Camera-relative hit points and camera-facing unit normals, for the ``N`` pixels
        that ``hit`` marks.
    magnitude : (N,) float64
        Largest coordinate magnitude per point, for the shadow-ray offset
        (:func:`reference.rays.offset_origins`).
    hit : (H * W,) bool
        Which pixels' primary rays hit.
    caster : RayCaster
        The shadow-casting triangles.
    shape : (H, W)
    first_pixel : int
        Image index of the first pixel of ``hit`` (a band of rows starts mid-image): the
        samples of a pixel depend on its index in the whole image only.
    oracle : bool
        Draw the samples with the numpy functions of this module (:func:`sample_light`
        and the others; the definition, and the oracle the kernels are tested against)
        instead of :func:`reference.area_kernels.sample_round`. The same numbers, bit for
        bit, several times slower.
    """
    receives = receives_area_light(light, points, normals, origin)
    rec_points = np.flatnonzero(receives)
    pixel_index = np.flatnonzero(hit)[rec_points]
    o = offset_origins(points[rec_points], normals[rec_points], magnitude[rec_points])
    nrm = normals[rec_points]
    keys = pixel_keys(settings.seed, light_index, pixel_index + first_pixel)
    m = len(rec_points)
    sums = _Sums(m)
    # Each receiving point's neighbours to the left and right in its image row (-1: none).
    # Rows only: a band of rows traced by another thread never needs its neighbours'.
    width = shape[1]
    index_image = np.full(hit.size, -1, np.int64)
    index_image[pixel_index] = np.arange(m)
    column = pixel_index % width
    left = np.where(column > 0, index_image[np.maximum(pixel_index - 1, 0)], -1)
    right = np.where(column < width - 1, index_image[np.minimum(pixel_index + 1, hit.size - 1)], -1)
    active = np.arange(m)
    extra = np.full(m, settings.initial_samples, np.int64)
    shadow_rays = 0
    kernel_light = None if oracle else _kernel_light(light, caster, origin)
    disagree = np.zeros(m, bool)
    while len(active):
        if oracle:
            shadow_rays += _sample_round(light, sums, active, extra, o, nrm, keys, caster, origin)
        else:
            shadow_rays += _draw_round(kernel_light, sums, active, extra, o, nrm, keys)
        # Only the pixels just sampled have new sums (every pixel is sampled in the first
        # round); the estimate is elementwise, so theirs is what a whole-array one gives.
        _, s, disagree_now = sums.estimate(active)
        disagree[active] = disagree_now
        n = sums.count[active]
        unweighted = ~np.isfinite(s)  # no sample above the horizon yet
        wants = (
            unweighted
            | (s > settings.target_stderr)
            | (disagree_now & (n < 2 * settings.initial_samples))
        )
        wants &= n < settings.max_samples
        active = active[wants]
        n, s = n[wants], s[wants]
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(
                np.isfinite(s) & (settings.target_stderr > 0),
                n * (s / settings.target_stderr) ** 2 - n,
                np.inf,
            )
        need = np.minimum(need, MAX_GROWTH * n)
        need = BLOCK_SAMPLES * np.ceil(np.maximum(need, 1.0) / BLOCK_SAMPLES)
        extra = np.minimum(need.astype(np.int64), settings.max_samples - n)
        # Penumbra fringe: unanimous pixels beside a penumbra pixel are confirmed with
        # FRINGE_SAMPLES, since a pixel seeing 5 % of the light agrees on all 16 samples
        # 44 % of the time; a confirmed pixel that now disagrees joins the penumbra, and
        # its own neighbours are checked in the next round.
        padded = np.append(disagree, False)
        fringe = (
            (padded[left] | padded[right])
            & ~disagree
            & (sums.count < min(FRINGE_SAMPLES, settings.max_samples))
        )
        fringe[active] = False
        fringe = np.flatnonzero(fringe)
        active = np.concatenate([active, fringe])
        extra = np.concatenate(
            [extra, np.minimum(FRINGE_SAMPLES, settings.max_samples) - sums.count[fringe]]
        )
        order = np.argsort(active, kind="stable")
        active, extra = active[order], extra[order]
    vis, stderr, _ = sums.estimate()
    # Receiving by geometry, yet no sample ever landed above the horizon: the light lies
    # almost entirely below it and delivers (to the estimate's resolution) nothing.
    unweighted = sums.weighted == 0
    vis = np.where(unweighted, 0.0, vis)
    stderr = np.where(unweighted, 0.0, stderr)
    receiving = rec_points[~unweighted]

    size = hit.size
    out_vis = np.full(size, np.nan, np.float32)
    out_vis[hit] = 0.0
    out_err = np.full(size, np.nan, np.float32)
    out_err[hit] = 0.0
    out_n = np.zeros(size, np.int32)
    out_rec = np.zeros(size, bool)
    hit_index = np.flatnonzero(hit)
    out_vis[pixel_index] = vis
    out_err[pixel_index] = stderr
    out_n[pixel_index] = sums.count
    out_rec[hit_index[receiving]] = True
    return SoftLightVisibility(
        visibility=out_vis.reshape(shape),
        stderr=out_err.reshape(shape),
        samples=out_n.reshape(shape),
        receives=out_rec.reshape(shape),
        shadow_rays=int(shadow_rays),
        area_light_samples=int(sums.count.sum()),
        settings=settings.as_dict(),
    )


def _kernel_light(light: Light, caster, origin: np.ndarray) -> tuple:
    """The leading arguments of :func:`reference.area_kernels.sample_round` for ``light``:
    the Embree query and scene, then the light's shape and geometry as
    :func:`sample_light` computes them."""
    centre = np.asarray(light.position, np.float64) - origin
    unused = np.zeros(3)
    axis_u = axis_v = e1 = e2 = n_light = unused
    radius = float(light.radius or 0.0) if light.shape != "rect" else 0.0
    if light.shape == "rect":
        axis_u, axis_v = np.asarray(light.u, np.float64), np.asarray(light.v, np.float64)
    if light.shape in ("rect", "disk"):
        n_light = emitter_normal(light)
    if light.shape == "disk":
        e1, e2 = (np.ascontiguousarray(e[0]) for e in _orthonormal_basis(n_light[None]))
    from . import area_kernels  # numba: imported when samples are first drawn

    return (
        embree().address["rtcOccluded16"],
        caster.scene_pointer(),
        area_kernels.SHAPE_CODES[light.shape],
        centre,
        axis_u,
        axis_v,
        n_light,
        e1,
        e2,
        radius,
        radius**2,
        1.0 - LIGHT_END_SHARE,
    )


_sampling_pool: ThreadPoolExecutor | None = None
_sampling_pool_lock = threading.Lock()


def _sampling_threads() -> ThreadPoolExecutor | None:
    """The process's sampling threads (one per core), started on first use; None on one
    core."""
    global _sampling_pool
    with _sampling_pool_lock:
        if _sampling_pool is None and default_workers() > 1:
            _sampling_pool = ThreadPoolExecutor(
                max_workers=default_workers(), thread_name_prefix="shadowproof-area"
            )
        return _sampling_pool


def _forget_sampling_threads() -> None:  # a forked child has none of its parent's threads
    global _sampling_pool
    _sampling_pool = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_sampling_threads)


def _draw_round(
    kernel_light,
    sums,
    active,
    extra,
    origins,
    normals,
    keys,
    sample_weight=None,
    sample_visible=None,
) -> int:
    """Draw ``extra[i]`` more samples for each pixel ``active[i]`` with the kernel; returns
    rays traced. ``sample_weight`` and ``sample_visible`` (``sum(extra)`` each), when
    given, receive every sample's weight and visibility in order.

    A large round is cut at pixel boundaries into pieces of about
    ``ROUND_PIECE_SAMPLES`` that the calling thread and the sampling threads take in turn
    (:class:`_Pieces`). Every pixel's sums depend on its own samples only, and a pixel's
    samples of a round are drawn in order by one kernel call, so the result does not
    depend on how a round is cut or which thread draws which piece.
    """
    bounds = np.cumsum(extra)
    starts = bounds - extra
    if sample_weight is None:
        sample_weight, sample_visible = np.zeros(0), np.zeros(0, bool)

    from . import area_kernels  # numba: imported when samples are first drawn

    def draw(part: slice) -> int:
        if len(sample_weight):
            first, last = starts[part][0], bounds[part][-1]
            records = sample_weight[first:last], sample_visible[first:last]
        else:
            records = sample_weight, sample_visible
        return area_kernels.sample_round(
            *kernel_light,
            active[part],
            extra[part],
            keys,
            origins,
            normals,
            sums.count,
            sums.lit,
            sums.weighted,
            sums.w,
            sums.wv,
            sums.w2,
            sums.w2v,
            *records,
        )

    pool = _sampling_threads()
    if pool is None or bounds[-1] < 2 * ROUND_PIECE_SAMPLES:
        return draw(slice(None))
    cuts = (
        np.searchsorted(
            bounds, np.arange(ROUND_PIECE_SAMPLES, bounds[-1], ROUND_PIECE_SAMPLES), side="left"
        )
        + 1
    )
    edges = np.unique(np.concatenate([[0], cuts, [len(active)]]))
    pieces = _Pieces([slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])], draw)
    for _ in range(default_workers()):
        pool.submit(pieces.take_all)
    return pieces.take_all_and_wait()


class _Pieces:
    """Pieces of work that any thread may take, one at a time, until none is left.

    The thread that made them takes pieces too and then waits only for the pieces other
    threads have taken: it never waits for a thread that has not started (the sampling
    threads may all be busy with another band's round), so rounds on several threads at
    once cannot deadlock, and a helper that starts after the last piece is taken returns
    at once.
    """

    def __init__(self, pieces: list, work):
        self.pieces, self.work = pieces, work
        self.taken = 0
        self.left = len(pieces)
        self.result = 0
        self.error: BaseException | None = None
        self.lock = threading.Lock()
        self.finished = threading.Event()

    def take_all(self) -> None:
        while True:
            with self.lock:
                if self.taken == len(self.pieces):
                    return
                piece = self.pieces[self.taken]
                self.taken += 1
            try:
                value, error = self.work(piece), None
            except BaseException as exc:  # handed to the waiting thread
                value, error = 0, exc
            with self.lock:
                self.result += value
                self.error = self.error or error
                self.left -= 1
                if self.left == 0:
                    self.finished.set()

    def take_all_and_wait(self):
        self.take_all()
        self.finished.wait()
        if self.error is not None:
            raise self.error
        return self.result


def _sample_round(light, sums, active, extra, origins, normals, keys, caster, origin) -> int:
    """Draw ``extra[i]`` more samples for each pixel ``active[i]`` with the numpy
    functions above (the oracle of the kernels); returns rays traced."""
    rays = 0
    bounds = np.concatenate([[0], np.cumsum(extra)])
    start = 0
    m = len(sums.count)
    while start < len(active):
        # As many whole pixels as fit in one chunk of samples (at least one).
        stop = max(
            start + 1, int(np.searchsorted(bounds, bounds[start] + SAMPLE_CHUNK, side="right")) - 1
        )
        stop = min(stop, len(active))
        pix = active[start:stop]
        counts = extra[start:stop]
        pixel = np.repeat(pix, counts)
        # Sample index: the pixel's samples so far plus the position in its run of pixel.
        j = np.arange(len(pixel)) - np.repeat(np.cumsum(counts) - counts - sums.count[pix], counts)
        u1, u2 = stratified_unit_square(keys[pixel], j)
        ray_origins = origins[pixel]
        d, dist, w = sample_light(light, ray_origins, normals[pixel], origin, u1, u2)
        live = w > 0.0
        tfar = dist * (1.0 - LIGHT_END_SHARE)
        if live.all():  # the usual case: no copies of the live rays
            visible = ~caster.occluded(ray_origins, d, tfar)
            rays += len(pixel)
            sums.add(pixel, w, visible, m)
        else:
            visible = np.zeros(len(pixel), bool)
            visible[live] = ~caster.occluded(ray_origins[live], d[live], tfar[live])
            rays += int(live.sum())
            sums.add(pixel, w, visible, m, live)
        start = stop
    return rays


# --- uniform sampling, for comparison ---------------------------------------------------


@dataclass(eq=False)
class UniformErrorCurve:
    """What uniform sampling achieves at every whole-block sample count up to a cap.

    Sample ``j`` of a pixel is the same whether the pixel is sampled uniformly or
    adaptively (counter-based randomness), so one pass over ``max_samples`` samples gives
    the uniform reference at every smaller count too.

    Attributes
    ----------
    samples_per_pixel : (K,) int64
        16, 32, ..., ``max_samples``.
    max_stderr : (K,) float64
        Largest ``s(p)`` over receiving pixels with that many samples each.
    shadow_rays : (K,) int64
        Rays uniform sampling traces at that count (samples below the horizon trace none).
    area_light_samples : (K,) int64
    visibility, stderr : (H, W) float32
        The uniform reference at ``max_samples`` (NaN where the primary ray missed).
    receives : (H, W) bool
    """

    samples_per_pixel: np.ndarray
    max_stderr: np.ndarray
    shadow_rays: np.ndarray
    area_light_samples: np.ndarray
    visibility: np.ndarray
    stderr: np.ndarray
    receives: np.ndarray

    def needed(self, target_stderr: float) -> int | None:
        """Index of the smallest count whose max standard error is at most the target."""
        ok = np.flatnonzero(self.max_stderr <= target_stderr)
        return int(ok[0]) if len(ok) else None


def uniform_error_curve(
    scene, frame, light_index: int, max_samples: int, seed: int | None = None, oracle: bool = False
) -> UniformErrorCurve:
    """Trace uniform sampling of one area light up to ``max_samples`` per pixel.

    Parameters
    ----------
    scene : Scene
    frame : ReferenceFrame
        The scene's frame (its primary hits are reused).
    light_index : int
    max_samples : int
        Rounded up to whole blocks of 16.
    seed : int or None
        Default ``scene.reference.seed``.
    oracle : bool
        Draw the samples with the numpy functions (as :func:`trace_area_light`).
    """
    light = scene.lights[light_index]
    soup = scene.camera_relative_soup()
    caster = RayCaster(soup.caster_triangles, primitive_ids=np.flatnonzero(soup.casts_shadows))
    hit = frame.hit.reshape(-1)
    prim = frame.primitive_id.reshape(-1)[hit]
    points = frame.position.reshape(-1, 3)[hit] - soup.origin
    normals = frame.normal.reshape(-1, 3)[hit].astype(np.float64)
    tri = soup.triangles[prim]
    magnitude = np.maximum(np.abs(points).max(axis=1), np.abs(tri).max(axis=(1, 2)))
    receives = receives_area_light(light, points, normals, soup.origin)
    rec = np.flatnonzero(receives)
    pixel_index = np.flatnonzero(hit)[rec]
    o = offset_origins(points[rec], normals[rec], magnitude[rec])
    nrm = normals[rec]
    keys = pixel_keys(scene.reference.seed if seed is None else seed, light_index, pixel_index)
    n_max = _whole_blocks(max_samples)
    blocks = n_max // BLOCK_SAMPLES
    counts = BLOCK_SAMPLES * np.arange(1, blocks + 1)
    max_err = np.zeros(blocks)
    rays = np.zeros(blocks, np.int64)
    final_vis = np.zeros(len(rec))
    final_err = np.zeros(len(rec))
    final_weighted = np.zeros(len(rec), np.int64)
    per_chunk = max(1, (SAMPLE_CHUNK if oracle else UNIFORM_KERNEL_CHUNK) // n_max)
    j_all = np.arange(n_max)
    kernel_light = None if oracle else _kernel_light(light, caster, soup.origin)
    scratch = None if oracle else _Sums(len(rec))  # each pixel's samples start at j = 0
    for start in range(0, len(rec), per_chunk):
        pix = np.arange(start, min(start + per_chunk, len(rec)))
        if oracle:
            pixel = np.repeat(pix, n_max)
            j = np.tile(j_all, len(pix))
            u1, u2 = stratified_unit_square(keys[pixel], j)
            d, dist, w = sample_light(light, o[pixel], nrm[pixel], soup.origin, u1, u2)
            live = w > 0.0
            visible = np.zeros(len(pixel), bool)
            visible[live] = ~caster.occluded(
                o[pixel][live], d[live], dist[live] * (1.0 - LIGHT_END_SHARE)
            )
        else:  # the same samples from the kernel (its sums, in scratch, go unused)
            w, visible = np.empty(len(pix) * n_max), np.empty(len(pix) * n_max, bool)
            _draw_round(
                kernel_light, scratch, pix, np.full(len(pix), n_max), o, nrm, keys, w, visible
            )
            live = w > 0.0
        wv = np.where(visible, w, 0.0)

        def cumulative(x):  # (pixels, blocks): running sums at the end of every block
            # Called in this round only, so the round's pix is the one it must see.
            return np.cumsum(x.reshape(len(pix), blocks, BLOCK_SAMPLES).sum(axis=2), axis=1)  # noqa: B023

        live_n = cumulative(live.astype(np.int64))
        vis, err, _ = _ratio_estimate(
            np.broadcast_to(counts, live_n.shape),
            cumulative((live & visible).astype(np.int64)),
            live_n,
            cumulative(w),
            cumulative(wv),
            cumulative(w * w),
            cumulative(wv * w),
        )
        err = np.where(live_n > 0, err, 0.0)  # unweighted: receives nothing (as adaptive)
        max_err = np.maximum(max_err, err.max(axis=0))
        rays += live_n.sum(axis=0)
        final_vis[pix] = np.where(live_n[:, -1] > 0, vis[:, -1], 0.0)
        final_err[pix] = err[:, -1]
        final_weighted[pix] = live_n[:, -1]
    size = hit.size
    out_vis = np.full(size, np.nan, np.float32)
    out_vis[hit] = 0.0
    out_err = np.full(size, np.nan, np.float32)
    out_err[hit] = 0.0
    out_vis[pixel_index] = final_vis
    out_err[pixel_index] = final_err
    out_rec = np.zeros(size, bool)
    out_rec[pixel_index[final_weighted > 0]] = True
    shape = frame.primitive_id.shape
    return UniformErrorCurve(
        samples_per_pixel=counts,
        max_stderr=max_err,
        shadow_rays=rays,
        area_light_samples=counts * len(rec),
        visibility=out_vis.reshape(shape),
        stderr=out_err.reshape(shape),
        receives=out_rec.reshape(shape),
    )
