"""The umbra and the core lit pixels of a hard shadow, and ``umbra_visibility_median``.

A technique (or an outside render) may draw a shadow in the right place but not dark: an
exponential shadow map with a low constant, a variance map's light bleeding, ambient light
in a shadowed picture. Binarised, such an umbra is "lit", which the error classes would
call peter-panning or a leak. ``umbra_visibility_median`` reads the technique's visibility
itself where the reference is surely in shadow: far from its shadow boundary. CPU only.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

#: Fewest umbra pixels (reference shadow farther than the edge tolerance plus
#: :data:`UMBRA_MARGIN_PX` from any reference-lit pixel) for an umbra statistic.
MIN_UMBRA_PIXELS = 200
#: Pixels beyond the edge tolerance a pixel must lie from the reference's shadow boundary to
#: be umbra (or core lit): penumbra filtering (PCF, blur) reaches that far.
UMBRA_MARGIN_PX = 2.0


def core_regions(reference: np.ndarray, scored: np.ndarray, tolerance) -> tuple:
    """The umbra and the core lit pixels: reference-shadowed (lit) scored pixels farther
    than ``tolerance + UMBRA_MARGIN_PX`` from any reference-lit (shadowed) scored pixel.

    Parameters
    ----------
    reference : (H, W) float
        The reference visibility (0 or 1 where scored).
    scored : (H, W) bool
    tolerance : float or (H, W) float
        The edge tolerance in pixels.
    """
    lit = scored & (reference == 1.0)
    shadow = scored & (reference == 0.0)
    reach = np.asarray(tolerance, np.float64) + UMBRA_MARGIN_PX

    def far_from(region):
        if not region.any():
            return np.ones(region.shape, bool)
        return ndimage.distance_transform_edt(~region) > reach

    return shadow & far_from(lit), lit & far_from(shadow)


def umbra_visibility_median(reference, visibility, scored, tolerance) -> float | None:
    """The median technique visibility over the reference's umbra (0 is right), or None
    with fewer than :data:`MIN_UMBRA_PIXELS` umbra pixels."""
    umbra, _ = core_regions(reference, scored, tolerance)
    if np.count_nonzero(umbra) < MIN_UMBRA_PIXELS:
        return None
    return float(np.median(visibility[umbra]))
