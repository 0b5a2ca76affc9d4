"""Uniform sampling of one area light at every whole-block count up to a cap, for comparison.

:func:`uniform_error_curve` is the brute force the adaptive reference is measured against
(``tests/test_soft_shadows.py``, ``benchmarks/bench_soft.py``): sample ``j`` of a pixel is
the same whether the pixel is sampled uniformly or adaptively (counter-based randomness,
:mod:`reference.area_sampling`), so one pass over ``max_samples`` samples gives the uniform
reference at every smaller count too. No run of the harness uses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowproof.scenes.model import Light

from .area_rounds import SAMPLE_CHUNK, _draw_round, _kernel_light
from .area_sampling import (
    BLOCK_SAMPLES,
    LIGHT_END_SHARE,
    _ratio_estimate,
    _Sums,
    _whole_blocks,
    pixel_keys,
    receives_area_light,
    sample_light,
    stratified_unit_square,
)
from .embree import RayCaster
from .rays import offset_origins

#: Samples per chunk of :func:`uniform_error_curve` drawn by the kernels: their per-sample
#: weights and visibilities (9 bytes a sample) and the numpy block sums over them. Results
#: do not depend on it (every sum is per pixel).
UNIFORM_KERNEL_CHUNK = 1 << 20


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
        Draw the samples with the numpy functions (as
        :func:`reference.area.trace_area_light`).
    """
    light = scene.lights[light_index]
    soup = scene.camera_relative_soup()
    caster = RayCaster(soup.caster_triangles, primitive_ids=np.flatnonzero(soup.casts_shadows))
    hit = frame.hit.reshape(-1)
    pixel_index, o, nrm = _receiving_points(frame, soup, light, hit)
    keys = pixel_keys(scene.reference.seed if seed is None else seed, light_index, pixel_index)
    n_max = _whole_blocks(max_samples)
    blocks = n_max // BLOCK_SAMPLES
    counts = BLOCK_SAMPLES * np.arange(1, blocks + 1)
    max_err = np.zeros(blocks)
    rays = np.zeros(blocks, np.int64)
    received = len(pixel_index)
    final_vis = np.zeros(received)
    final_err = np.zeros(received)
    final_weighted = np.zeros(received, np.int64)
    per_chunk = max(1, (SAMPLE_CHUNK if oracle else UNIFORM_KERNEL_CHUNK) // n_max)
    sampler = _UniformSampler(light, caster, soup.origin, o, nrm, keys, n_max, oracle)
    for start in range(0, received, per_chunk):
        pix = np.arange(start, min(start + per_chunk, received))
        w, visible, live = sampler.draw(pix)
        vis, err, live_n = _block_estimates(len(pix), counts, w, visible, live)
        max_err = np.maximum(max_err, err.max(axis=0))
        rays += live_n.sum(axis=0)
        final_vis[pix] = np.where(live_n[:, -1] > 0, vis[:, -1], 0.0)
        final_err[pix] = err[:, -1]
        final_weighted[pix] = live_n[:, -1]
    return UniformErrorCurve(
        samples_per_pixel=counts,
        max_stderr=max_err,
        shadow_rays=rays,
        area_light_samples=counts * received,
        **_curve_images(hit, pixel_index, final_vis, final_err, final_weighted, frame),
    )


def _receiving_points(frame, soup, light: Light, hit: np.ndarray):
    """The frame's points that receive ``light``: their image indices, shadow-ray origins
    (offset off their surface) and unit normals, camera-relative."""
    prim = frame.primitive_id.reshape(-1)[hit]
    points = frame.position.reshape(-1, 3)[hit] - soup.origin
    normals = frame.normal.reshape(-1, 3)[hit].astype(np.float64)
    tri = soup.triangles[prim]
    magnitude = np.maximum(np.abs(points).max(axis=1), np.abs(tri).max(axis=(1, 2)))
    receives = receives_area_light(light, points, normals, soup.origin)
    rec = np.flatnonzero(receives)
    pixel_index = np.flatnonzero(hit)[rec]
    o = offset_origins(points[rec], normals[rec], magnitude[rec])
    return pixel_index, o, normals[rec]


@dataclass(eq=False)
class _UniformSampler:
    """Samples 0 to ``n_max - 1`` of chunks of the receiving pixels, drawn by the numpy
    functions (``oracle``) or by the kernels.

    Attributes
    ----------
    origins, normals : (N, 3) float64
        Shadow-ray origins and unit normals of the ``N`` receiving pixels.
    keys : (N,) uint64
        Their random keys (:func:`reference.area_sampling.pixel_keys`).
    """

    light: Light
    caster: RayCaster
    origin: np.ndarray
    origins: np.ndarray
    normals: np.ndarray
    keys: np.ndarray
    n_max: int
    oracle: bool

    def __post_init__(self):
        self.j_all = np.arange(self.n_max)
        self.kernel_light = (
            None if self.oracle else _kernel_light(self.light, self.caster, self.origin)
        )
        # Each pixel's samples start at j = 0: the kernel's sums, in scratch, go unused.
        self.scratch = None if self.oracle else _Sums(len(self.keys))

    def draw(self, pix: np.ndarray):
        """``(w, visible, live)`` of every sample of the pixels ``pix``, (len(pix) * n_max,)
        each, pixel by pixel in sample order."""
        o, nrm, keys, n_max = self.origins, self.normals, self.keys, self.n_max
        if self.oracle:
            pixel = np.repeat(pix, n_max)
            j = np.tile(self.j_all, len(pix))
            u1, u2 = stratified_unit_square(keys[pixel], j)
            d, dist, w = sample_light(self.light, o[pixel], nrm[pixel], self.origin, u1, u2)
            live = w > 0.0
            visible = np.zeros(len(pixel), bool)
            visible[live] = ~self.caster.occluded(
                o[pixel][live], d[live], dist[live] * (1.0 - LIGHT_END_SHARE)
            )
        else:  # the same samples from the kernel
            w, visible = np.empty(len(pix) * n_max), np.empty(len(pix) * n_max, bool)
            _draw_round(
                self.kernel_light,
                self.scratch,
                pix,
                np.full(len(pix), n_max),
                o,
                nrm,
                keys,
                w,
                visible,
            )
            live = w > 0.0
        return w, visible, live


def _block_estimates(pixels: int, counts: np.ndarray, w, visible, live):
    """``(V, s, weighted count)`` of ``pixels`` pixels at the end of every block of their
    samples, (pixels, blocks) each; ``s`` is 0 where no sample had weight."""
    blocks = len(counts)
    wv = np.where(visible, w, 0.0)

    def cumulative(x):  # (pixels, blocks): running sums at the end of every block
        return np.cumsum(x.reshape(pixels, blocks, BLOCK_SAMPLES).sum(axis=2), axis=1)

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
    return vis, err, live_n


def _curve_images(hit, pixel_index, final_vis, final_err, final_weighted, frame) -> dict:
    """The uniform reference at the cap as (H, W) images: ``visibility``, ``stderr``
    (NaN where the primary ray missed) and ``receives``."""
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
    return {
        "visibility": out_vis.reshape(shape),
        "stderr": out_err.reshape(shape),
        "receives": out_rec.reshape(shape),
    }
