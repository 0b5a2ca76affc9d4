"""Shadow-map texels on screen: each pixel's texel footprint (pixels a texel covers) and
the texel Jacobian the misregistration estimate works in. CPU only."""

from __future__ import annotations

import numpy as np


def _texel_jacobian(coordinates) -> np.ndarray:
    """(H, W, 2, 2): ``J[..., i, j]`` = d(texel coordinate i) / d(pixel axis j), axes
    (x, y); NaN where unknown (outlines, misses)."""
    tc = np.asarray(coordinates, np.float64)
    return np.stack([_smooth_derivative(tc, 1), _smooth_derivative(tc, 0)], axis=-1)


#: One-sided differences of texel coordinates that differ by more than this factor are a
#: jump between surfaces (an outline), not the surface's own slope.
MAX_DERIVATIVE_RATIO = 1.5


def _smooth_derivative(tc: np.ndarray, axis: int) -> np.ndarray:
    """Derivative of the (H, W, 2) texel coordinates along image ``axis`` (0 rows, 1
    columns): the mean of the two one-sided differences where they agree, the smaller one
    where only that side is on the same surface, NaN where neither is."""
    forward = np.full_like(tc, np.nan)
    backward = np.full_like(tc, np.nan)
    ahead = [slice(None)] * 3
    behind = [slice(None)] * 3
    ahead[axis], behind[axis] = slice(1, None), slice(None, -1)
    step = tc[tuple(ahead)] - tc[tuple(behind)]
    forward[tuple(behind)] = step
    backward[tuple(ahead)] = step
    # The steps' lengths, each once (numpy.linalg.norm's own sum of the two squares).
    length = np.sqrt(step[..., 0] * step[..., 0] + step[..., 1] * step[..., 1])
    f = np.full(tc.shape[:2], np.nan)
    b = np.full(tc.shape[:2], np.nan)
    f[tuple(behind[:2])] = length
    b[tuple(ahead[:2])] = length
    with np.errstate(invalid="ignore"):
        agree = (f <= MAX_DERIVATIVE_RATIO * b) & (b <= MAX_DERIVATIVE_RATIO * f)
        use_forward = ~agree & (np.nan_to_num(f, nan=np.inf) < np.nan_to_num(b, nan=np.inf))
    return np.where(
        agree[..., None],
        0.5 * (forward + backward),
        np.where(use_forward[..., None], forward, backward),
    )


#: Largest screen step of one texel (pixels) taken as a surface's own: the shader's
#: MAX_FOOTPRINT_PX, beyond which a texel is seen edge-on.
MAX_PIXELS_PER_TEXEL = 64.0


def texel_footprint_px(coordinates: np.ndarray) -> np.ndarray:
    """Projected size of one texel in pixels, from texel coordinates per pixel: ``1 /
    sigma_min`` of their Jacobian, as the built-in shadow maps' shaders compute theirs.

    Parameters
    ----------
    coordinates : (H, W, 2) float64
        Texel coordinates (:func:`harness.scoring.light_texels.light_texel_coordinates`).

    Returns
    -------
    (H, W) float64
        Capped at :data:`MAX_PIXELS_PER_TEXEL`; NaN where unknown.
    """
    j = _texel_jacobian(coordinates)
    finite = np.isfinite(j).all(axis=(-2, -1))
    sigma = np.linalg.svd(np.where(finite[..., None, None], j, 0.0), compute_uv=False)
    with np.errstate(divide="ignore"):
        footprint = np.minimum(1.0 / sigma[..., -1], MAX_PIXELS_PER_TEXEL)
    return np.where(finite, footprint, np.nan)


#: Relative room, per unit of a Jacobian's condition number, that a closed-form 2x2 inverse
#: must leave to :data:`MAX_PIXELS_PER_TEXEL` for its verdict to stand for LAPACK's: both
#: are within a few rounding units (1.1e-16) times the condition number of the exact
#: inverse (backward-stable LU for a 2x2), a million times less than this.
CLOSED_FORM_INVERSE_ROOM = 1e-9


def _known_texels(jacobian: np.ndarray, where: np.ndarray) -> np.ndarray:
    """Pixels of ``where`` whose :func:`_pixels_per_texel` is finite, without inverting
    every Jacobian: the closed form ``adj(J) / det(J)`` decides where its largest entry is
    clear of :data:`MAX_PIXELS_PER_TEXEL` (:data:`CLOSED_FORM_INVERSE_ROOM`); LAPACK's
    own inverse, as :func:`_pixels_per_texel` computes it, decides the rest.

    Returns
    -------
    (H, W) bool
    """
    use = np.isfinite(jacobian).all(axis=(-2, -1)) & where
    j = jacobian[use]
    a, b, c, d = j[:, 0, 0], j[:, 0, 1], j[:, 1, 0], j[:, 1, 1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        det = np.abs(a * d - b * c)
        largest = (
            np.maximum(np.maximum(np.abs(a), np.abs(b)), np.maximum(np.abs(c), np.abs(d))) / det
        )
        condition = (a * a + b * b + c * c + d * d) / det  # >= the 2-norm condition number
        room = MAX_PIXELS_PER_TEXEL * CLOSED_FORM_INVERSE_ROOM * (1.0 + condition)
        decided = np.isfinite(condition) & (np.abs(largest - MAX_PIXELS_PER_TEXEL) > room)
    known = decided & (largest <= MAX_PIXELS_PER_TEXEL)
    undecided = np.zeros_like(use)
    undecided[use] = ~decided
    if undecided.any():
        known[~decided] = np.isfinite(_pixels_per_texel(jacobian, undecided)[undecided]).all(
            axis=(-2, -1)
        )
    out = np.zeros_like(use)
    out[use] = known
    return out


def _filled_pixels_per_texel(
    jacobian: np.ndarray, nearest, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    """:func:`_pixels_per_texel` filled from each pixel's nearest known pixel (rows and
    columns ``nearest``), at the pixels ``(rows, cols)``: (N, 2, 2).

    Raises
    ------
    AssertionError
        Where LAPACK's inverse of a pixel :func:`_known_texels` called known is not finite
        (an internal error: their verdicts are the same by construction).
    """
    near_rows, near_cols = nearest
    width = jacobian.shape[1]
    sources, which = np.unique(
        near_rows[rows, cols] * width + near_cols[rows, cols], return_inverse=True
    )
    inverse = _inverse_within_cap(jacobian.reshape(-1, 2, 2)[sources])
    if not np.isfinite(inverse).all():
        raise AssertionError("a texel called known has no finite inverse Jacobian")
    return inverse[which.reshape(-1)]


def _pixels_per_texel(jacobian: np.ndarray, where: np.ndarray) -> np.ndarray:
    """``J^-1`` per pixel of ``where`` ((H, W) bool): (H, W, 2, 2), the screen displacement
    (x, y) of a unit step along each map axis; NaN where ``J`` is unknown or singular, and
    outside ``where`` (each matrix is inverted on its own, so leaving pixels out changes
    none of the others)."""
    use = np.isfinite(jacobian).all(axis=(-2, -1)) & where
    per_pixel = np.full_like(jacobian, np.nan)
    per_pixel[use] = _inverse_within_cap(jacobian[use])
    return per_pixel


def _inverse_within_cap(matrices: np.ndarray) -> np.ndarray:
    """(N, 2, 2) finite matrices inverted one by one (LAPACK, as ``numpy.linalg.inv``);
    NaN for a singular one and for one whose inverse exceeds :data:`MAX_PIXELS_PER_TEXEL`."""
    inverse = np.full_like(matrices, np.nan)
    if len(matrices):
        ok = np.abs(np.linalg.det(matrices)) > 0.0
        inverse[ok] = np.linalg.inv(matrices[ok])
    # Texels seen edge-on move without bound on screen: not the surface's own slope.
    inverse[
        np.abs(np.nan_to_num(inverse, nan=np.inf)).max(axis=(-2, -1)) > MAX_PIXELS_PER_TEXEL
    ] = np.nan
    return inverse
