"""Sampling rounds of the soft reference: ``extra[i]`` more samples for each pixel
``active[i]``, added to the pixels' running sums (:mod:`reference.area_sampling`).

A round is drawn by the numba kernel :func:`reference.area_kernels.sample_round`
(:func:`_draw_round`; :func:`_kernel_light` gives its leading arguments), a large round cut
at pixel boundaries into pieces that the calling thread and the process's sampling threads
take in turn (``_Pieces``), or by the numpy functions, the kernels' oracle
(:func:`_sample_round`). Every pixel's sums depend on its own samples only, so neither
the cut nor the thread that draws a piece changes a number.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from shadowproof.scenes.model import Light

from .area_sampling import (
    LIGHT_END_SHARE,
    _orthonormal_basis,
    emitter_normal,
    sample_light,
    stratified_unit_square,
)
from .embree import default_workers, embree

#: Samples handled at once (memory: about 200 bytes each in flight). 2^16 keeps a chunk's
#: temporaries (about 13 MB) near the 4 MB L2 caches of the 2-core machine; 2^20 spilled
#: them to memory and spent 1.6 times the CPU time on soft_contact. Results do not depend
#: on it: a chunk holds whole pixels, and every sum is per pixel.
SAMPLE_CHUNK = 1 << 16
#: Samples of one piece of a sampling round: the pieces of a round are drawn by the
#: sampling threads (:func:`_draw_round`). Small enough that a round of the few hundred
#: penumbra pixels of one row band still splits across the cores (the bands of a frame
#: carry very different shares of the penumbra: 83 % of soft_contact's samples fall in
#: one of its 4 bands), large enough that a piece's Python overhead (~20 us) is below 1 %
#: of its kernel time (~1.5 ms at 2^15 samples).
ROUND_PIECE_SAMPLES = 1 << 15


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
    functions of :mod:`reference.area_sampling` (the oracle of the kernels); returns rays
    traced."""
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
