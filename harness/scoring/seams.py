"""``uv_seam_error_rate``: hard-shadow errors near the UV seams and chart borders of an atlas.

A technique that samples a texture atlas (``lightmap``) reports the chart it sees per pixel
(``TechniqueResult.chart_id``). Where two 4-neighbouring pixels show different charts, the
image crosses a UV seam or a chart border: texels on either side come from different
places of the atlas, and filtering or dilation can carry one chart's values into the
other (seam bleeding). The metric is the share of the scored pixels within
:data:`SEAM_BAND_PX` of such a crossing that the hard-shadow classification counts as an
error (acne, peter-panning, light leak or aliasing). CPU only, pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shadowproof.harness.scoring.metrics import ErrorClass

#: Width of the band around a seam, in pixels (Euclidean): a bilinear tap reaches one
#: texel across, and a texel near a seam usually spans a pixel or two on screen.
SEAM_BAND_PX = 2.0

#: Classes that are errors (every class but correct and not scored).
_ERRORS = (ErrorClass.ACNE, ErrorClass.PETER_PANNING, ErrorClass.LIGHT_LEAK,
           ErrorClass.ALIASING)


def seam_pixels(chart_id: np.ndarray) -> np.ndarray:
    """Pixels with a 4-neighbour on another chart (both pixels on a chart).

    Parameters
    ----------
    chart_id : (H, W) int
        Chart per pixel; negative where no chart is seen.

    Returns
    -------
    seams : (H, W) bool
    """
    c = np.asarray(chart_id)
    seams = np.zeros(c.shape, bool)
    for axis in (0, 1):
        a = c[:-1] if axis == 0 else c[:, :-1]
        b = c[1:] if axis == 0 else c[:, 1:]
        cross = (a >= 0) & (b >= 0) & (a != b)
        if axis == 0:
            seams[:-1] |= cross
            seams[1:] |= cross
        else:
            seams[:, :-1] |= cross
            seams[:, 1:] |= cross
    return seams


def seam_band(chart_id: np.ndarray, width_px: float = SEAM_BAND_PX) -> np.ndarray:
    """Pixels within ``width_px`` (Euclidean) of a seam pixel, (H, W) bool."""
    seams = seam_pixels(chart_id)
    if not seams.any():
        return seams
    return ndimage.distance_transform_edt(~seams) <= width_px


def uv_seam_metrics(chart_id: np.ndarray, classes: np.ndarray) -> dict:
    """``uv_seam_error_rate`` (None when no scored pixel lies near a seam) and
    ``uv_seam_pixels`` (scored pixels in the band).

    Parameters
    ----------
    chart_id : (H, W) int
    classes : (H, W) uint8
        :class:`harness.scoring.metrics.ErrorClass` per pixel.
    """
    band = seam_band(chart_id)
    scored = band & (classes != ErrorClass.NOT_SCORED)
    errors = scored & np.isin(classes, np.array(_ERRORS, np.uint8))
    n = int(scored.sum())
    return {"uv_seam_error_rate": float(errors.sum()) / n if n else None,
            "uv_seam_pixels": n}
