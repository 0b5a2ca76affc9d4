"""Misregistration (metrics.md 1.1): a shadow right in shape but displaced.

A shadow displaced by a half-texel or texel-centre bug in the lookup errs along its whole
outline: false light on one side, false shadow on the other. The displacement is
estimated from the boundaries alone (:func:`_shadow_offset`), then checked by moving the
reference's shadow by it (:func:`_misregistered`): when that removes most of the errors,
the errors it removes are misregistration rather than acne, peter-panning, leaks or
aliasing. Its tuning is :class:`RegistrationSettings`. CPU only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from shadowproof.harness.scoring.masks import (
    _bounding_window,
    _distance_to_within,
    _Masks,
    _nearest_indices,
    _region_boundary,
)
from shadowproof.harness.scoring.texels import (
    _filled_pixels_per_texel,
    _known_texels,
    _texel_jacobian,
)


@dataclass(frozen=True)
class RegistrationSettings:
    """The misregistration estimate's tuning, in one place (trimesh's ``constants.py``):
    each value with why it is what it is. :data:`REGISTRATION` holds the ones in use."""

    #: Boundary pixels paired farther apart than this (pixels) are different shadows, not one
    #: shadow displaced: they take no part in the estimate.
    search_px: float = 8.0
    #: Smoothing of both shadows for the registration, coarse to fine (pixels): the coarse
    #: pass reaches offsets of a few pixels, the fine one resolves a fraction of one.
    smoothing_px: tuple[float, ...] = (4.0, 2.0, 1.0)
    #: Most Gauss-Newton steps per smoothing ...
    steps: int = 8
    #: ... and the step (offset units) that ends them early.
    converged: float = 1e-3
    #: Fewest boundary pixels per image for an estimate: below it a few stair steps would
    #: decide the offset.
    min_boundary_pixels: int = 16
    #: Smallest offset (pixels) whose errors are called misregistration: the spec's default
    #: edge tolerance. A shadow displaced by less errs only within it, where version 1 already
    #: forgives the errors as aliasing (and where a binarised image cannot say which pixels a
    #: sub-pixel offset moved); its offset is still measured and reported.
    min_offset_px: float = 1.5
    #: The offset must remove at least this share of the errors: a shadow that detached at its
    #: contact (peter-panning) or lost a part is not improved by moving it, a displaced one is
    #: (by 36 % to 47 % for half- and one-texel offsets measured on convex_caster, where the
    #: texels' own stair steps stay; ``tests/test_misregistration.py``).
    min_error_reduction: float = 1.0 / 3.0
    #: ... and create at most this many new errors per error it explains: moving a shadow that
    #: was cut short (a frustum cut-off) explains the lost part but uncovers as much on the
    #: other side (0.56 for the synthetic cut-off of tests/test_misregistration.py), a displaced
    #: shadow's stair steps far fewer (0.29 to 0.42 on the shifted maps and pyrender's).
    max_created_per_explained: float = 0.5
    #: Boundary-normal directions whose share of the normal matrix's largest eigenvalue is
    #: below this are unconstrained (a single straight edge says nothing along itself); the
    #: offset has no component along them.
    min_normal_spread: float = 0.05
    #: Gaussian kernels reach this many standard deviations (scipy's default, given explicitly
    #: because the registration window's margin depends on it).
    gaussian_truncate: float = 4.0


#: The settings every score uses.
REGISTRATION = RegistrationSettings()


@dataclass(frozen=True)
class ShadowOffset:
    """The systematic displacement of a technique's shadow boundaries against the reference.

    Attributes
    ----------
    dx_px, dy_px : float
        Offset in pixels, +x right, +y down the image (row order): where the technique's
        shadow lies relative to the reference's.
    du_texels, dv_texels : float or None
        The same offset in the technique's shadow-map texels along the map's axes, when
        its texel coordinates are known.
    texels : float or None
        Its length in texels: from ``du, dv`` or else from the texel footprint.
    pairs : int
        Boundary pixel pairings the fit used.
    """

    dx_px: float
    dy_px: float
    du_texels: float | None
    dv_texels: float | None
    texels: float | None
    pairs: int

    @property
    def px(self) -> float:
        return math.hypot(self.dx_px, self.dy_px)


def _nearest_filled(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``values`` with every pixel outside ``known`` set to its nearest known pixel's value."""
    rows, cols = _nearest_indices(known)
    return values[rows, cols]


def _shadow_field(masks: _Masks) -> np.ndarray:
    """The reference shadow as 1.0 (shadowed) / 0.0 (lit), unscored pixels filled from the
    nearest scored one, so that neither smoothing nor shifting sees the unscored set as
    light."""
    return masks.shadow_field


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares ``x`` of ``a @ x = b`` for (N, 2) ``a``; directions ``a`` leaves
    unconstrained (a single straight edge says nothing along itself) get no component."""
    values, vectors = np.linalg.eigh(a.T @ a)
    inverse = np.zeros_like(values)
    constrained = values > REGISTRATION.min_normal_spread * max(values.max(), np.finfo(float).tiny)
    inverse[constrained] = 1.0 / values[constrained]
    return vectors @ (inverse * (vectors.T @ (a.T @ b)))


def _shadow_offset(masks: _Masks, coordinates=None, footprint=None):
    """The systematic displacement of the technique's shadow against the reference's.

    Image registration (Lucas and Kanade 1981) of the two shadow masks, smoothed, over the
    scored pixels near either boundary: Gauss-Newton steps on the squared difference of the
    technique's shadow and the reference's moved by the offset, coarse to fine over
    :attr:`RegistrationSettings.smoothing_px`. With the technique's texel coordinates the offset is
    one vector ``t`` in the map, seen at each pixel as ``J^-1 t`` (``J`` the Jacobian of the
    coordinates: a receiver's slope and distance change how far a texel moves on screen);
    without them it is one vector in pixels, its length turned into texels by the
    footprint when one is given.

    Returns
    -------
    offset : ShadowOffset or None
        None when either shadow has fewer than :attr:`RegistrationSettings.min_boundary_pixels` boundary pixels.
    shift : callable or None
        ``shift()`` is the offset per pixel in pixels ``(dx, dy)``, (H, W, 2) float64
        (made on demand: most cases never need it).
    """
    reference_boundary = _region_boundary(masks.reference_shadowed, masks.scored)
    technique_boundary = _region_boundary(masks.technique_shadowed, masks.scored)
    if (
        min(np.count_nonzero(reference_boundary), np.count_nonzero(technique_boundary))
        < REGISTRATION.min_boundary_pixels
    ):
        return None, None
    shape = masks.scored.shape
    if coordinates is not None:
        jacobian = _texel_jacobian(coordinates)
        known = _known_texels(jacobian, masks.scored)
        if np.count_nonzero(known & reference_boundary) < REGISTRATION.min_boundary_pixels:
            return None, None
        nearest = _nearest_indices(known)

    # Pixels beyond the boundaries' window grown by the search distance are farther than
    # it from both boundaries (whole pixels: at least floor(distance) + 1 away).
    boundaries = reference_boundary | technique_boundary
    near = _bounding_window(boundaries, int(math.floor(REGISTRATION.search_px)))
    band = np.zeros(shape, bool)
    band[near] = masks.scored[near] & (
        _distance_to_within(boundaries, near) <= REGISTRATION.search_px
    )
    rows, cols = np.nonzero(band)
    if coordinates is not None:  # J^-1 filled from the nearest known pixel, at the band
        k = _filled_pixels_per_texel(jacobian, nearest, rows, cols)
    else:
        k = np.ascontiguousarray(np.broadcast_to(np.eye(2), (len(rows), 2, 2)))
    # k: (N, 2, 2), pixels (x, y) per unit of the offset (contiguous: its products are
    # those of a gathered copy)
    window = _bounding_window(band, REGISTRATION_WINDOW_MARGIN_PX)
    offset = _register(*_shadow_fields(masks, window), rows, cols, k, window, shape)
    if offset is None:  # the offset reached beyond the window: the whole image
        whole = (slice(0, shape[0]), slice(0, shape[1]))
        offset = _register(*_shadow_fields(masks, whole), rows, cols, k, whole, shape)

    def shift() -> np.ndarray:  # every pixel's: only a misregistration check needs it
        if coordinates is None:
            return np.einsum("hwij,j->hwi", np.broadcast_to(np.eye(2), (*shape, 2, 2)), offset)
        every_row, every_col = np.indices(shape).reshape(2, -1)
        return np.einsum(
            "hwij,j->hwi",
            _filled_pixels_per_texel(jacobian, nearest, every_row, every_col).reshape(*shape, 2, 2),
            offset,
        )

    if coordinates is not None:
        du, dv = float(offset[0]), float(offset[1])
        # The per-pixel offset on the reference boundary, each pixel's as on the whole
        # image (the same contraction of the same matrices).
        at = _filled_pixels_per_texel(jacobian, nearest, *np.nonzero(reference_boundary))
        field = np.einsum("hwij,j->hwi", at[None], offset)[0]
        dx, dy = (float(v) for v in np.median(field, axis=0))
        return ShadowOffset(dx, dy, du, dv, math.hypot(du, dv), int(np.count_nonzero(band))), shift
    dx, dy = float(offset[0]), float(offset[1])
    texels = _offset_in_texels(dx, dy, footprint, reference_boundary, shape)
    return ShadowOffset(dx, dy, None, None, texels, int(np.count_nonzero(band))), shift


def _offset_in_texels(dx: float, dy: float, footprint, boundary: np.ndarray, shape) -> float | None:
    """A pixel offset's length in texels: over the median texel footprint (pixels a texel
    covers) on the reference boundary; None without a footprint there."""
    if footprint is None:
        return None
    footprint_at = np.broadcast_to(np.asarray(footprint, np.float64), shape)[boundary]
    footprint_at = footprint_at[np.isfinite(footprint_at) & (footprint_at > 0.0)]
    if not len(footprint_at):
        return None
    return math.hypot(dx, dy) / float(np.median(footprint_at))


#: Pixels the registration's window reaches beyond the band: the widest Gaussian's radius,
#: one for the gradient, one for the bilinear sample's second pixel, and room for offsets
#: of that many more pixels (a larger offset registers on the whole image).
REGISTRATION_WINDOW_MARGIN_PX = (
    int(REGISTRATION.gaussian_truncate * max(REGISTRATION.smoothing_px) + 0.5)
    + 2
    + int(REGISTRATION.search_px)
)


def _exact_span(window: slice, size: int, reach: int) -> tuple[float, float]:
    """The lowest and highest index along one axis whose smoothed values (and gradient)
    on ``window`` equal those on the whole image: ``reach`` pixels in from a side of the
    window that is not the image's own (there the window's reflection would differ)."""
    low = window.start + reach if window.start > 0 else -np.inf
    high = window.stop - 1 - reach if window.stop < size else np.inf
    return low, high


def _shadow_fields(masks: _Masks, window: tuple[slice, slice]):
    """The reference's and the technique's shadow (1.0 shadowed, 0.0 lit) on ``window``,
    each unscored pixel filled from its nearest scored pixel (:func:`_shadow_field`)."""
    return _filled(masks.reference_shadowed, masks, window), _technique_field(masks, window)


def _technique_field(masks: _Masks, window: tuple[slice, slice]) -> np.ndarray:
    """The technique's half of :func:`_shadow_fields`."""
    return _filled(masks.technique_shadowed, masks, window)


def _filled(shadowed: np.ndarray, masks: _Masks, window: tuple[slice, slice]) -> np.ndarray:
    rows, cols = (index[window] for index in masks.nearest_scored)
    return shadowed[rows, cols].astype(np.float64)


def smoothed_reference(field: np.ndarray, sigma: float):
    """The reference's shadow field smoothed by ``sigma`` and its gradient ``(d/drow,
    d/dcol)``, as :func:`_register` smooths it on the whole image."""
    smooth = ndimage.gaussian_filter(field, sigma, truncate=REGISTRATION.gaussian_truncate)
    return (smooth, *np.gradient(smooth))


def _register(
    reference: np.ndarray,
    technique: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    k: np.ndarray,
    window: tuple[slice, slice],
    shape: tuple[int, int],
    whole_reference=None,
):
    """Gauss-Newton registration of the smoothed ``technique`` shadow against the
    ``reference`` moved by the offset, at the band pixels ``(rows, cols)`` of an image of
    ``shape``, smoothing and sampling only ``window`` of it (``reference`` and
    ``technique`` are the window's fields).

    Smoothing is separable and the same at every pixel, so values of the window more than
    a kernel radius (plus one for the gradient) from a side it does not share with the
    image equal the whole image's, bit for bit; a bilinear sample reads two pixels per
    axis, at coordinates shifted by the window's whole-pixel origin (an exact subtraction).

    ``whole_reference(sigma)``, when given, is the reference smoothed on the whole image
    (:func:`smoothed_reference`; ``reference`` is then not read): the samples read it,
    so they never leave it, and only the technique is smoothed on the window (a sweep of
    renders against one reference smooths the reference once,
    :mod:`harness.analysis.bias_sweep`). The offset is the whole image's registration.

    Returns
    -------
    (2,) float64 or None
        The offset; None when a sample would read outside that exact part of the window.
    """
    r0, c0 = window[0].start, window[1].start
    local_rows, local_cols = rows - r0, cols - c0
    whole = [(-np.inf, np.inf)] * 2
    offset = np.zeros(2)
    for sigma in REGISTRATION.smoothing_px:
        reach = int(REGISTRATION.gaussian_truncate * float(sigma) + 0.5)
        # Band pixels read the smoothed technique; samples read two pixels of the
        # smoothed reference and of its gradient (one more in).
        if not all(
            _inside(at, *_exact_span(window[axis], shape[axis], reach))
            for axis, at in ((0, rows), (1, cols))
        ):
            return None
        if whole_reference is None:
            spans = [_exact_span(window[axis], shape[axis], reach + 1) for axis in (0, 1)]
            origin = (r0, c0)
            r_smooth, g_row, g_col = smoothed_reference(reference, sigma)
        else:
            spans, origin = whole, (0, 0)
            r_smooth, g_row, g_col = whole_reference(sigma)
        t_smooth = ndimage.gaussian_filter(
            technique, sigma, truncate=REGISTRATION.gaussian_truncate
        )[local_rows, local_cols]
        for _ in range(REGISTRATION.steps):
            moved = k @ offset  # (N, 2): (dx, dy)
            where = [rows - moved[:, 1], cols - moved[:, 0]]
            if not all(_inside_pair(at, *spans[axis]) for axis, at in enumerate(where)):
                return None
            where = [where[0] - origin[0], where[1] - origin[1]]
            warped = ndimage.map_coordinates(r_smooth, where, order=1, mode="nearest")
            gx = ndimage.map_coordinates(g_col, where, order=1, mode="nearest")
            gy = ndimage.map_coordinates(g_row, where, order=1, mode="nearest")
            # d(warped) / d(offset_j) = -(g . k[:, :, j])
            jac = -(gx[:, None] * k[:, 0, :] + gy[:, None] * k[:, 1, :])
            step = _solve(jac, t_smooth - warped)
            offset = offset + step
            if np.hypot(*step) < REGISTRATION.converged:
                break
    return offset


def _inside(at: np.ndarray, low: float, high: float) -> bool:
    """Every index of ``at`` within ``[low, high]``."""
    return bool(len(at) == 0 or (at.min() >= low and at.max() <= high))


def _inside_pair(at: np.ndarray, low: float, high: float) -> bool:
    """Both pixels a bilinear sample at each coordinate of ``at`` reads (its floor and the
    next) within ``[low, high]``; False for a NaN coordinate unless the span is
    unbounded (the whole image: every sample is then the whole image's own)."""
    if low == -np.inf and high == np.inf:
        return True
    base = np.floor(at)
    return bool(np.all((base >= low) & (base + 1.0 <= high)))


def _misregistered(
    masks: _Masks, error: np.ndarray, offset: ShadowOffset | None, shift
) -> np.ndarray:
    """Error pixels that the offset explains: the reference's shadow moved by it agrees with
    the technique there. Empty unless the offset is at least :attr:`RegistrationSettings.min_offset_px`
    long and removes at least :attr:`RegistrationSettings.min_error_reduction` of the errors."""
    none = np.zeros_like(error)
    if offset is None or offset.px < REGISTRATION.min_offset_px:
        return none
    shift = shift()  # (H, W, 2): see _shadow_offset
    rows, cols = np.indices(masks.scored.shape, dtype=np.float64)
    moved = (
        ndimage.map_coordinates(
            _shadow_field(masks),
            [rows - shift[..., 1], cols - shift[..., 0]],
            order=1,
            mode="nearest",
        )
        >= 0.5
    )
    agrees = masks.scored & (moved == masks.technique_shadowed)
    remaining = np.count_nonzero(masks.scored & ~agrees)
    if remaining > (1.0 - REGISTRATION.min_error_reduction) * np.count_nonzero(error):
        return none
    explained = error & agrees
    created = np.count_nonzero(masks.scored & ~agrees & ~error)
    if created > REGISTRATION.max_created_per_explained * np.count_nonzero(explained):
        return none
    return explained
