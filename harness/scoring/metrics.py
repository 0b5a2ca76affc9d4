"""Hard-shadow error metrics (docs/metrics.md, version 1 and 1.1): the classes of every
scored pixel and the rates, distances and counts of a case.

The parts live beside it: the classes and their colours (:mod:`.error_classes`), the
inputs and the distances (:mod:`.masks`), the misregistration estimate with its tuning
(:mod:`.registration`) and shadow-map texels on screen (:mod:`.texels`).

Every function here is pure numpy/scipy: it takes per-pixel arrays that the reference
(Embree) and raster (moderngl) passes already produced and returns plain Python numbers
that serialise to JSON with ``allow_nan=False``.

All images follow image row order: row 0 is the top row of the camera image, column 0
the left column. Distances are Euclidean screen distances in pixels.

Notation (from the spec)
------------------------
``V``
    Reference visibility, 0 or 1 for hard lights.
``R``
    Technique visibility in [0, 1], binarised at :data:`BINARISE_THRESHOLD`.
``S``
    Scored pixels: ``scored & geometry_match``.
``L``, ``D``
    Reference-lit and reference-shadowed scored pixels.
``Dr``
    Technique-shadowed scored pixels, ``S & binarise(R) == 0``.
"""

from __future__ import annotations

import concurrent.futures
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from shadowproof.harness.scoring.error_classes import ErrorClass
from shadowproof.harness.scoring.masks import (
    HardShadowInputs,
    _bounding_window,
    _distance_to,
    _edge_distance,
    _Masks,
    _region_boundary,
    _validated_masks,
)
from shadowproof.harness.scoring.registration import _misregistered, _shadow_offset

__all__ = [
    "BOUNDARY_PERCENTILE",
    "HARD_SHADOW_METRIC_NAMES",
    "PETER_PANNING_GAP_PERCENTILE",
    "rate",
    "score_hard_shadows",
]


# The spec's "95th percentile of t_occ over peter_panning pixels": robust to a few stray
# pixels, yet close to the worst detachment. Linear interpolation (numpy's default).
PETER_PANNING_GAP_PERCENTILE = 95.0


# The spec's boundary_p95_px: the 95th percentile of the symmetric boundary distances,
# the same robustness argument as above. Linear interpolation (numpy's default).
BOUNDARY_PERCENTILE = 95.0


# The spec's value of peter_panning_gap when no pixel is peter-panning: "0 if none"
# (no detachment at all), unlike rates, which are null on an empty denominator.
NO_PETER_PANNING_GAP = 0.0


# The names score_hard_shadows always returns that the spec fixes (version 1).
HARD_SHADOW_METRIC_NAMES: tuple[str, ...] = (
    "scored_pixels",
    "geometry_mismatch",
    "false_shadow_rate",
    "false_lit_rate",
    "acne_rate",
    "peter_panning_rate",
    "light_leak_rate",
    "aliasing_rate",
    "peter_panning_gap",
    "boundary_mean_px",
    "boundary_p95_px",
    "boundary_hausdorff_px",
    "iou",
)


def _boundary_distances(masks: _Masks) -> tuple[float | None, float | None, float | None]:
    """Symmetric distances between the reference and technique shadow boundaries.

    Returns
    -------
    mean, p95, hausdorff : float or None
        Mean, :data:`BOUNDARY_PERCENTILE` percentile and maximum, in pixels, over the
        union of both directed sets (each reference boundary pixel's distance to the
        nearest technique boundary pixel, and each technique boundary pixel's to the
        nearest reference one). All 0.0 when both boundaries are empty (they agree: there
        is no edge); all None when exactly one is empty (no distance is defined).
    """
    reference_boundary = _region_boundary(masks.reference_shadowed, masks.scored)
    technique_boundary = _region_boundary(masks.technique_shadowed, masks.scored)
    has_reference, has_technique = reference_boundary.any(), technique_boundary.any()
    if not has_reference and not has_technique:
        return 0.0, 0.0, 0.0
    if not (has_reference and has_technique):
        return None, None, None
    # Both boundaries lie in their bounding window, which therefore holds every distance
    # (in the same row-major order as on the whole image).
    window = _bounding_window(reference_boundary | technique_boundary)
    reference_boundary, technique_boundary = reference_boundary[window], technique_boundary[window]
    distances = np.concatenate(
        [
            _distance_to(technique_boundary)[reference_boundary],
            _distance_to(reference_boundary)[technique_boundary],
        ]
    )
    return (
        float(np.mean(distances)),
        float(np.percentile(distances, BOUNDARY_PERCENTILE)),
        float(np.max(distances)),
    )


def rate(numerator: int, denominator: int) -> float | None:
    """``numerator / denominator``, or None when the denominator is empty (spec: null)."""
    if denominator == 0:
        return None
    return numerator / denominator


def _json_safe(name: str, value: object) -> int | float | None:
    """Turn one metric into a plain Python int, float or None, refusing NaN and inf.

    Raises
    ------
    AssertionError
        If ``value`` is NaN or infinite: an internal error, since every metric is defined
        to be finite or None.
    """
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)):
        raise AssertionError(f"metric {name!r} is a bool ({value!r}); metrics are numbers")
    if isinstance(value, (int, np.integer)):
        return int(value)
    number = float(value)  # type: ignore[arg-type]
    if not math.isfinite(number):
        raise AssertionError(f"metric {name!r} is {number!r}; metrics must be finite or None")
    return number


#: Fewest pixels on the straight border of a lost shadow region for a cut-off.
MIN_CUT_LINE_PX = 12


#: Largest RMS distance (pixels) of that border from its principal line: straight.
STRAIGHT_CUT_RMS_PX = 0.75


#: A lost region whose nearest occluder lies within this share of the contact distance
#: touches its caster's contact: that is peter-panning's shape, not a cut-off.
CONTACT_TOUCH_SHARE = 0.25


def _cut_off(masks: _Masks, lost: np.ndarray, contact_distance: float) -> np.ndarray:
    """False-lit regions (beyond the edge tolerance) that end at a straight border against
    the technique's drawn shadow and do not touch an occluder's contact: a shadow cut off
    by the edge of the map's frustum. (H, W) bool; classes are not changed by it."""
    cut = np.zeros_like(lost)
    if not lost.any():
        return cut
    labels, _ = ndimage.label(lost, structure=np.ones((3, 3), bool))
    cross = ndimage.generate_binary_structure(2, 1)
    near_drawn = ndimage.binary_dilation(masks.technique_shadowed, structure=cross)
    for index, window in enumerate(ndimage.find_objects(labels), start=1):
        if window is None:
            continue
        region = labels[window] == index
        line = np.argwhere(region & near_drawn[window])
        if len(line) < MIN_CUT_LINE_PX:
            continue
        spread = np.linalg.svd(line - line.mean(axis=0), compute_uv=False)
        if spread[-1] / math.sqrt(len(line)) > STRAIGHT_CUT_RMS_PX:
            continue
        occluder = masks.occluder_distance[window][region]
        occluder = occluder[np.isfinite(occluder)]
        if len(occluder) and occluder.min() <= CONTACT_TOUCH_SHARE * contact_distance:
            continue
        cut[window] |= region
    return cut


@dataclass(frozen=True)
class _Classified:
    """The pixel sets of one scored case, (H, W) bool each: ``binarise(R) != V`` split
    by which way it is wrong, and by cause."""

    false_shadow: np.ndarray
    false_lit: np.ndarray
    error: np.ndarray
    acne: np.ndarray
    peter_panning: np.ndarray
    light_leak: np.ndarray
    aliasing: np.ndarray
    misregistration: np.ndarray
    cut_off: np.ndarray


def _class_map(masks: _Masks, c: _Classified) -> np.ndarray:
    """The (H, W) uint8 :class:`ErrorClass` of every pixel, row 0 top."""
    classes = np.full(masks.scored.shape, ErrorClass.NOT_SCORED, dtype=np.uint8)
    classes[masks.reference_lit & ~c.error] = ErrorClass.CORRECT_LIT
    classes[masks.reference_shadowed & ~c.error] = ErrorClass.CORRECT_SHADOW
    classes[c.acne] = ErrorClass.ACNE
    classes[c.peter_panning] = ErrorClass.PETER_PANNING
    classes[c.light_leak] = ErrorClass.LIGHT_LEAK
    classes[c.aliasing] = ErrorClass.ALIASING
    classes[c.misregistration] = ErrorClass.MISREGISTRATION
    return classes


def _hard_shadow_values(masks: _Masks, c: _Classified, boundaries: tuple, offset) -> dict:
    """Every metric of :func:`score_hard_shadows` from the classified pixel sets, before
    :func:`_json_safe`."""
    scored = masks.scored
    lit, shadowed = masks.reference_lit, masks.reference_shadowed
    occluder = masks.occluder_distance
    false_shadow, false_lit, error = c.false_shadow, c.false_lit, c.error
    acne, peter_panning, light_leak = c.acne, c.peter_panning, c.light_leak
    aliasing, misregistration, cut_off = c.aliasing, c.misregistration, c.cut_off
    boundary_mean, boundary_p95, boundary_hausdorff = boundaries
    n_scored = int(np.count_nonzero(scored))
    n_lit = int(np.count_nonzero(lit))
    n_shadowed = int(np.count_nonzero(shadowed))
    n_error = int(np.count_nonzero(error))
    n_peter_panning = int(np.count_nonzero(peter_panning))

    if n_peter_panning:
        gap = float(np.percentile(occluder[peter_panning], PETER_PANNING_GAP_PERCENTILE))
    else:
        gap = NO_PETER_PANNING_GAP

    intersection = int(np.count_nonzero(shadowed & masks.technique_shadowed))
    union = int(np.count_nonzero(shadowed | masks.technique_shadowed))

    return {
        "scored_pixels": n_scored,
        "geometry_mismatch": int(np.count_nonzero(masks.excluded_mismatch)),
        "false_shadow_rate": rate(int(np.count_nonzero(false_shadow)), n_lit),
        "false_lit_rate": rate(int(np.count_nonzero(false_lit)), n_shadowed),
        "acne_rate": rate(int(np.count_nonzero(acne)), n_lit),
        "peter_panning_rate": rate(n_peter_panning, n_shadowed),
        "light_leak_rate": rate(int(np.count_nonzero(light_leak)), n_shadowed),
        "aliasing_rate": rate(int(np.count_nonzero(aliasing)), n_scored),
        "peter_panning_gap": gap,
        "boundary_mean_px": boundary_mean,
        "boundary_p95_px": boundary_p95,
        "boundary_hausdorff_px": boundary_hausdorff,
        "iou": rate(intersection, union),
        "agreement": rate(n_scored - n_error, n_scored),
        "error_pixels": n_error,
        "reference_lit_pixels": n_lit,
        "reference_shadow_pixels": n_shadowed,
        "technique_shadow_pixels": int(np.count_nonzero(masks.technique_shadowed)),
        "acne_pixels": int(np.count_nonzero(acne)),
        "peter_panning_pixels": n_peter_panning,
        "light_leak_pixels": int(np.count_nonzero(light_leak)),
        "aliasing_pixels": int(np.count_nonzero(aliasing)),
        # Version 1.1.
        "shadow_recall": rate(intersection, n_shadowed),
        "misregistration_rate": rate(int(np.count_nonzero(misregistration)), n_scored),
        "misregistration_pixels": int(np.count_nonzero(misregistration)),
        "shadow_offset_px": None if offset is None else offset.px,
        "shadow_offset_dx_px": None if offset is None else offset.dx_px,
        "shadow_offset_dy_px": None if offset is None else offset.dy_px,
        "shadow_offset_texels": None if offset is None else offset.texels,
        "shadow_offset_du_texels": None if offset is None else offset.du_texels,
        "shadow_offset_dv_texels": None if offset is None else offset.dv_texels,
        "cut_off_pixels": int(np.count_nonzero(cut_off)),
    }


def score_hard_shadows(inp: HardShadowInputs) -> tuple[dict, np.ndarray]:
    """Score one hard-shadow case against the reference (spec: metrics version 1).

    Parameters
    ----------
    inp : HardShadowInputs
        The case's per-pixel inputs, (H, W) each.

    Returns
    -------
    metrics : dict[str, int | float | None]
        Every name of :data:`HARD_SHADOW_METRIC_NAMES` with the spec's meaning, plus:
        ``agreement`` (share of ``S`` where ``binarise(R) == V``), ``error_pixels``,
        ``reference_lit_pixels`` (``|L|``), ``reference_shadow_pixels`` (``|D|``),
        ``technique_shadow_pixels`` (``|Dr|``) and ``acne_pixels``,
        ``peter_panning_pixels``, ``light_leak_pixels``, ``aliasing_pixels``.
        Rates with an empty denominator are None; no value is NaN or inf, so the dict
        serialises with ``json.dumps(metrics, allow_nan=False)``. ``geometry_mismatch``
        counts ``scored & ~geometry_match``: pixels the reference hits (``scored`` implies
        rule 1) that would be scored but for the raster seeing another primitive; pixels
        the reference misses are never counted, whatever the raster sees there.
    classes : (H, W) uint8
        :class:`ErrorClass` value per pixel, row 0 top. Pixels excluded by rule 2 are
        ``NOT_SCORED``.

    Raises
    ------
    MetricsInputError
        If the inputs break the contract of :class:`HardShadowInputs`.
    """
    masks = _validated_masks(inp)
    lit, shadowed = masks.reference_lit, masks.reference_shadowed

    # Version 1.1: errors a systematic displacement explains are misregistration; the old
    # classes keep their definitions for the rest. The registration, the largest part of
    # the work, runs on a second thread meanwhile (NumPy and SciPy release the GIL; each
    # side reads the masks and writes only its own arrays, so the numbers are the same).
    with concurrent.futures.ThreadPoolExecutor(1) as helper:
        registration = helper.submit(
            _shadow_offset, masks, inp.light_texel_coordinates, inp.texel_footprint_px
        )
        # binarise(R) != V, split by which way it is wrong.
        false_shadow = lit & masks.technique_shadowed
        false_lit = shadowed & masks.technique_lit
        error = false_shadow | false_lit

        near_edge = _edge_distance(masks, error) <= masks.edge_tolerance
        occluder = masks.occluder_distance
        # NaN/inf t_occ (no occluder recorded) is not a contact: such a pixel is a leak.
        contact = np.isfinite(occluder) & (occluder <= inp.contact_distance)
        boundary_mean, boundary_p95, boundary_hausdorff = _boundary_distances(masks)
        offset, shift = registration.result()
    misregistration = _misregistered(masks, error, offset, shift)
    unexplained = error & ~misregistration

    aliasing = unexplained & near_edge
    acne = false_shadow & unexplained & ~near_edge
    peter_panning = false_lit & unexplained & ~near_edge & contact
    light_leak = false_lit & unexplained & ~near_edge & ~contact
    # Version 1.1: a diagnosis only (those pixels keep their class).
    cut_off = _cut_off(masks, peter_panning | light_leak, inp.contact_distance)

    c = _Classified(
        false_shadow,
        false_lit,
        error,
        acne,
        peter_panning,
        light_leak,
        aliasing,
        misregistration,
        cut_off,
    )
    raw = _hard_shadow_values(masks, c, (boundary_mean, boundary_p95, boundary_hausdorff), offset)
    metrics = {name: _json_safe(name, value) for name, value in raw.items()}
    return metrics, _class_map(masks, c)
