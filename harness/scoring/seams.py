"""``uv_seam_error_rate``: hard-shadow errors near the UV seams and chart borders of an atlas.

A technique that samples a texture atlas (``lightmap``) reports the chart it sees per pixel
(``TechniqueResult.chart_id``). Where two 4-neighbouring pixels show different charts, the
image crosses a UV seam or a chart border: texels on either side come from different
places of the atlas, and filtering or dilation can carry one chart's values into the
other (seam bleeding). The metric is the share of the scored pixels within
:data:`SEAM_BAND_PX` of such a crossing that are wrong (any error class, misregistration
included), by the rule cascade seams share (:mod:`harness.scoring.partitions`). CPU only.
"""

from __future__ import annotations

import numpy as np

from shadowproof.harness.scoring.partitions import boundary_band, boundary_pixels, wrong_share

#: Distance from a crossing of charts within which a pixel is near a seam, in pixels
#: (Euclidean): a bilinear tap reaches one texel across, and a texel near a seam usually
#: spans a pixel or two on screen.
SEAM_BAND_PX = 2.0


def seam_pixels(chart_id: np.ndarray) -> np.ndarray:
    """Pixels with a 4-neighbour on another chart (both pixels on a chart), (H, W) bool."""
    return boundary_pixels(chart_id)


def seam_band(chart_id: np.ndarray, width_px: float = SEAM_BAND_PX) -> np.ndarray:
    """Pixels within ``width_px`` (Euclidean) of a crossing of charts, (H, W) bool."""
    return boundary_band(chart_id, width_px)


def uv_seam_metrics(chart_id: np.ndarray, classes: np.ndarray) -> dict:
    """``uv_seam_error_rate`` (None when no scored pixel lies near a seam) and
    ``uv_seam_pixels`` (scored pixels in the band).

    Parameters
    ----------
    chart_id : (H, W) int
    classes : (H, W) uint8
        :class:`harness.scoring.error_classes.ErrorClass` per pixel.
    """
    error_rate, n = wrong_share(classes, seam_band(np.asarray(chart_id)))
    return {"uv_seam_error_rate": error_rate, "uv_seam_pixels": n}
