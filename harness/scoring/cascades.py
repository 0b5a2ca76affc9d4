"""Cascade metrics (metrics.md 1.1): errors at cascade seams and per cascade.

A technique with several shadow maps over the view (``csm``) returns a cascade-index
image: the cascade each pixel read. ``cascade_seam_error_rate`` is the error rate over
scored pixels within :data:`SEAM_DISTANCE_PX` of a change of cascade index;
``cascade_error_rate`` lists the error rate of the scored pixels each cascade covers.
CPU only.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shadowproof.harness.scoring.metrics import ErrorClass

#: Distance from a change of cascade index within which a pixel is on a seam (metrics.md).
SEAM_DISTANCE_PX = 2.0
#: Classes that are errors (``binarise(R) != V``).
_ERRORS = (ErrorClass.ACNE, ErrorClass.PETER_PANNING, ErrorClass.LIGHT_LEAK,
           ErrorClass.ALIASING)


def _rate(numerator: int, denominator: int) -> float | None:
    return numerator / denominator if denominator else None


def cascade_seams(cascade_index: np.ndarray) -> np.ndarray:
    """Pixels within :data:`SEAM_DISTANCE_PX` of a change of cascade index.

    Parameters
    ----------
    cascade_index : (H, W) integer
        Cascade per pixel; negative where nothing was drawn (never a change).

    Returns
    -------
    (H, W) bool
    """
    idx = np.asarray(cascade_index)
    change = np.zeros(idx.shape, bool)
    for axis in (0, 1):
        a = idx.take(range(idx.shape[axis] - 1), axis=axis)
        b = idx.take(range(1, idx.shape[axis]), axis=axis)
        edge = (a >= 0) & (b >= 0) & (a != b)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        change[tuple(lo)] |= edge
        change[tuple(hi)] |= edge
    if not change.any():
        return change
    # ``change`` marks the pixels on both sides of an index change; the change itself lies
    # half a pixel from their centres, so a pixel's distance to it is that to them + 0.5.
    return ndimage.distance_transform_edt(~change) + 0.5 <= SEAM_DISTANCE_PX


def cascade_metrics(classes: np.ndarray, cascade_index: np.ndarray, count: int) -> dict:
    """``cascade_seam_error_rate`` and ``cascade_error_rate`` of one frame.

    Parameters
    ----------
    classes : (H, W) uint8
        :class:`~harness.scoring.metrics.ErrorClass` per pixel.
    cascade_index : (H, W) integer
        Cascade per pixel, -1 where nothing was drawn.
    count : int
        Number of cascades (the length of ``cascade_error_rate``).

    Returns
    -------
    dict
        ``cascade_seam_error_rate`` (None without seam pixels), ``cascade_seam_pixels``
        and ``cascade_error_rate``: a list of ``count`` rates (None for a cascade that
        covers no scored pixel).
    """
    scored = classes != ErrorClass.NOT_SCORED
    error = np.isin(classes, _ERRORS)
    seam = cascade_seams(cascade_index) & scored
    per_cascade = []
    for c in range(count):
        covered = scored & (cascade_index == c)
        per_cascade.append(_rate(int((error & covered).sum()), int(covered.sum())))
    return {"cascade_seam_error_rate": _rate(int((error & seam).sum()), int(seam.sum())),
            "cascade_seam_pixels": int(seam.sum()),
            "cascade_error_rate": per_cascade}
