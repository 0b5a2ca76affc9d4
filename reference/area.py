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
The numpy functions of :mod:`reference.area_sampling` (:func:`stratified_unit_square`,
:func:`sample_light`, ``_Sums``) define every sample and every sum. A sampling round
(:mod:`reference.area_rounds`) is drawn by :func:`reference.area_kernels.sample_round`, a
numba kernel that does a sample's hash, light point, weight, shadow ray (Embree any-hit
queries, 16 rays a packet) and sums in one loop without the GIL, rounding every operation
as the numpy functions do: the same numbers, bit for bit (``tests/test_soft_kernels.py``
against ``trace_area_light(oracle=True)``). A large round is cut at pixel boundaries into
pieces that the calling thread and the process's sampling threads draw together
(:func:`reference.area_rounds._draw_round`), since the penumbra, and so the work, is not
spread evenly over a frame's row bands. The adaptive control (which pixels get how many
more samples, the fringe) stays in numpy, per pixel, in this module. The uniform
reference it is compared against is :mod:`reference.area_convergence`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from shadowproof.scenes.errors import UserError
from shadowproof.scenes.model import Light, ReferenceSettings

from .area_rounds import _draw_round, _kernel_light, _sample_round
from .area_sampling import (
    BLOCK_SAMPLES,
    _Sums,
    _whole_blocks,
    pixel_keys,
    receives_area_light,
)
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
#: A further round at most multiplies a pixel's sample count by (1 + this).
MAX_GROWTH = 1.0
#: Samples that confirm a unanimous pixel beside the penumbra: a pixel seeing 2 % of the
#: light still agrees on all of them with probability 0.98^256 < 0.6 %.
FRINGE_SAMPLES = 256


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
        Draw the samples with the numpy functions of :mod:`reference.area_sampling`
        (:func:`~reference.area_sampling.sample_light` and the others; the definition, and
        the oracle the kernels are tested against) instead of
        :func:`reference.area_kernels.sample_round`. The same numbers, bit for bit, several
        times slower.
    """
    receives = receives_area_light(light, points, normals, origin)
    rec_points = np.flatnonzero(receives)
    pixel_index = np.flatnonzero(hit)[rec_points]
    o = offset_origins(points[rec_points], normals[rec_points], magnitude[rec_points])
    nrm = normals[rec_points]
    keys = pixel_keys(settings.seed, light_index, pixel_index + first_pixel)
    sums = _Sums(len(rec_points))
    neighbours = _row_neighbours(pixel_index, hit.size, shape[1])
    if oracle:

        def draw(active, extra) -> int:
            return _sample_round(light, sums, active, extra, o, nrm, keys, caster, origin)

    else:
        kernel_light = _kernel_light(light, caster, origin)

        def draw(active, extra) -> int:
            return _draw_round(kernel_light, sums, active, extra, o, nrm, keys)

    shadow_rays = _adaptive_rounds(draw, sums, neighbours, settings)
    return SoftLightVisibility(
        **_visibility_images(sums, hit, rec_points, pixel_index, shape),
        shadow_rays=int(shadow_rays),
        area_light_samples=int(sums.count.sum()),
        settings=settings.as_dict(),
    )


def _row_neighbours(pixel_index: np.ndarray, size: int, width: int):
    """Each receiving point's neighbours to the left and right in its image row, as indices
    of receiving points (-1: none); ``pixel_index`` holds their image indices, of ``size``
    pixels ``width`` wide.

    Rows only: a band of rows traced by another thread never needs its neighbours'.
    """
    index_image = np.full(size, -1, np.int64)
    index_image[pixel_index] = np.arange(len(pixel_index))
    column = pixel_index % width
    left = np.where(column > 0, index_image[np.maximum(pixel_index - 1, 0)], -1)
    right = np.where(column < width - 1, index_image[np.minimum(pixel_index + 1, size - 1)], -1)
    return left, right


def _adaptive_rounds(draw, sums: _Sums, neighbours, settings: SoftSettings) -> int:
    """Sampling rounds until no pixel wants more (the adaptive rule of the module
    docstring); ``draw(active, extra)`` adds ``extra[i]`` samples to pixel ``active[i]``'s
    ``sums`` and returns the rays it traced. Returns the rays of every round."""
    m = len(sums.count)
    active = np.arange(m)
    extra = np.full(m, settings.initial_samples, np.int64)
    shadow_rays = 0
    disagree = np.zeros(m, bool)
    while len(active):
        shadow_rays += draw(active, extra)
        # Only the pixels just sampled have new sums (every pixel is sampled in the first
        # round); the estimate is elementwise, so theirs is what a whole-array one gives.
        _, s, disagree_now = sums.estimate(active)
        disagree[active] = disagree_now
        active, extra = _wanting_more(sums, active, s, disagree_now, settings)
        active, extra = _with_fringe(sums, active, extra, disagree, neighbours, settings)
    return shadow_rays


def _wanting_more(sums: _Sums, active, s, disagree_now, settings: SoftSettings):
    """``(active, extra)`` of the next round: which of the pixels just sampled (``active``,
    with standard errors ``s``) get more samples, and how many each."""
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
    return active, extra


def _with_fringe(sums: _Sums, active, extra, disagree, neighbours, settings: SoftSettings):
    """The next round's ``(active, extra)`` with the penumbra's fringe added, sorted by pixel.

    Unanimous pixels beside a penumbra pixel are confirmed with FRINGE_SAMPLES, since a
    pixel seeing 5 % of the light agrees on all 16 samples 44 % of the time; a confirmed
    pixel that now disagrees joins the penumbra, and its own neighbours are checked in the
    next round.
    """
    left, right = neighbours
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
    return active[order], extra[order]


def _visibility_images(sums: _Sums, hit, rec_points, pixel_index, shape) -> dict:
    """The final estimates as (H, W) images: ``visibility``, ``stderr``, ``samples`` and
    ``receives`` (the fields of :class:`SoftLightVisibility`)."""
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
    return {
        "visibility": out_vis.reshape(shape),
        "stderr": out_err.reshape(shape),
        "samples": out_n.reshape(shape),
        "receives": out_rec.reshape(shape),
    }
