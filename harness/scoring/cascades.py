"""Cascade metrics (metrics.md 1.1): errors at cascade seams and per cascade.

A technique with several shadow maps over the view (``csm``) returns a cascade-index
image: the cascade each pixel read. ``cascade_seam_error_rate`` is the error rate over
scored pixels within :data:`SEAM_DISTANCE_PX` of a change of cascade index (the rule of
:mod:`harness.scoring.partitions`, which UV seams share); ``cascade_error_rate`` lists
the error rate of the scored pixels each cascade covers. Both count every wrong pixel,
misregistration included. CPU only.
"""

from __future__ import annotations

import numpy as np

from shadowproof.harness.scoring.partitions import boundary_band, wrong_share

#: Distance from a change of cascade index within which a pixel is on a seam (metrics.md).
SEAM_DISTANCE_PX = 2.0
#: The cascade-index image's colour of cascade 0, 1, ... (ColorBrewer Dark2, eight
#: qualitative colours told apart side by side) and of a pixel that read no cascade.
CASCADE_COLOURS = (
    (27, 158, 119),
    (217, 95, 2),
    (117, 112, 179),
    (231, 41, 138),
    (102, 166, 30),
    (230, 171, 2),
    (166, 118, 29),
    (102, 102, 102),
)
NO_CASCADE_COLOUR = (0, 0, 0)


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
    return boundary_band(cascade_index, SEAM_DISTANCE_PX)


def cascade_metrics(classes: np.ndarray, cascade_index: np.ndarray, count: int) -> dict:
    """``cascade_seam_error_rate`` and ``cascade_error_rate`` of one frame.

    Parameters
    ----------
    classes : (H, W) uint8
        :class:`~harness.scoring.error_classes.ErrorClass` per pixel.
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
    seam_rate, seam_pixels = wrong_share(classes, cascade_seams(cascade_index))
    per_cascade = [wrong_share(classes, cascade_index == c)[0] for c in range(count)]
    return {
        "cascade_seam_error_rate": seam_rate,
        "cascade_seam_pixels": seam_pixels,
        "cascade_error_rate": per_cascade,
    }


def cascade_index_image(index: np.ndarray) -> np.ndarray:
    """A cascade-index image as (H, W, 3) uint8: cascade ``k`` in ``CASCADE_COLOURS[k]``,
    :data:`NO_CASCADE_COLOUR` where no cascade was read (index -1).

    Parameters
    ----------
    index : (H, W) integer
        The cascade each pixel read (``TechniqueResult.cascade_index``), -1 none.
    """
    palette = np.array([*CASCADE_COLOURS, NO_CASCADE_COLOUR], np.uint8)
    return palette[np.where(index >= 0, index, len(palette) - 1)]
