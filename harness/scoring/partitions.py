"""Pixels near a boundary between parts of the image: cascade seams (``csm``'s cascade
index) and UV seams (``lightmap``'s chart id) are scored by one rule.

A *part* is a label per pixel (a cascade, a chart); negative labels mean no part (nothing
drawn) and never make a boundary. Two 4-neighbouring pixels with different labels have a
boundary between them, half a pixel from each centre. A pixel is within ``width_px`` of a
boundary when the Euclidean distance from its centre to the nearest boundary is at most
``width_px``: the pixels next to it are at 0.5 px, so ``width_px = 2`` gives a band two
pixels wide on each side (four across). CPU only.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shadowproof.harness.scoring.error_classes import ErrorClass
from shadowproof.harness.scoring.metrics import rate

#: Every class of a wrong pixel (``binarise(R) != V``, and a displaced shadow):
#: metrics.md's error rates near a boundary count each of them.
WRONG_CLASSES = np.array(
    [
        ErrorClass.ACNE,
        ErrorClass.PETER_PANNING,
        ErrorClass.LIGHT_LEAK,
        ErrorClass.ALIASING,
        ErrorClass.MISREGISTRATION,
    ],
    np.uint8,
)


def boundary_pixels(labels: np.ndarray) -> np.ndarray:
    """Pixels with a 4-neighbour of another part (both pixels in a part).

    Parameters
    ----------
    labels : (H, W) integer
        Part per pixel; negative where there is none.

    Returns
    -------
    (H, W) bool
    """
    idx = np.asarray(labels)
    marked = np.zeros(idx.shape, bool)
    for axis in (0, 1):
        a = idx.take(range(idx.shape[axis] - 1), axis=axis)
        b = idx.take(range(1, idx.shape[axis]), axis=axis)
        edge = (a >= 0) & (b >= 0) & (a != b)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        marked[tuple(lo)] |= edge
        marked[tuple(hi)] |= edge
    return marked


def boundary_band(labels: np.ndarray, width_px: float) -> np.ndarray:
    """Pixels whose centre is within ``width_px`` (Euclidean) of a boundary between parts.

    The pixels on both sides of a boundary are half a pixel from it, so a pixel's distance
    to the boundary is its distance to the nearest of them plus 0.5.

    Returns
    -------
    (H, W) bool
    """
    marked = boundary_pixels(labels)
    if not marked.any():
        return marked
    return ndimage.distance_transform_edt(~marked) + 0.5 <= width_px


def wrong_share(classes: np.ndarray, where: np.ndarray) -> tuple[float | None, int]:
    """The share of the scored pixels of ``where`` that are wrong, and how many were scored.

    Parameters
    ----------
    classes : (H, W) uint8
        :class:`~harness.scoring.error_classes.ErrorClass` per pixel.
    where : (H, W) bool
    """
    scored = where & (classes != ErrorClass.NOT_SCORED)
    n = int(scored.sum())
    return rate(int((scored & np.isin(classes, WRONG_CLASSES)).sum()), n), n
