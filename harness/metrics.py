"""Hard-shadow error metrics: the contract of ``shared/spec/metrics.md``, version 1.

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

import enum
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = [
    "BINARISE_THRESHOLD",
    "BOUNDARY_PERCENTILE",
    "ERROR_CLASS_COLOURS",
    "HARD_SHADOW_METRIC_NAMES",
    "PETER_PANNING_GAP_PERCENTILE",
    "ErrorClass",
    "HardShadowInputs",
    "MetricsInputError",
    "error_class_image",
    "score_hard_shadows",
]

# The spec binarises R at 0.5 with R >= 0.5 counting as lit: a PCF result exactly halfway
# between lit and shadowed is given the benefit of the doubt, so a technique is never
# charged with false shadow for a tie.
BINARISE_THRESHOLD = 0.5

# The spec's "95th percentile of t_occ over peter_panning pixels": robust to a few stray
# pixels, yet close to the worst detachment. Linear interpolation (numpy's default).
PETER_PANNING_GAP_PERCENTILE = 95.0

# The spec's boundary_p95_px: the 95th percentile of the symmetric boundary distances,
# the same robustness argument as above. Linear interpolation (numpy's default).
BOUNDARY_PERCENTILE = 95.0

# The spec's value of peter_panning_gap when no pixel is peter-panning: "0 if none"
# (no detachment at all), unlike rates, which are null on an empty denominator.
NO_PETER_PANNING_GAP = 0.0

# Values of the reference visibility V for hard lights.
REFERENCE_LIT = 1.0
REFERENCE_SHADOWED = 0.0


class MetricsInputError(ValueError):
    """Inputs to the metrics violate their documented shape, dtype or value contract."""


class ErrorClass(enum.IntEnum):
    """Per-pixel class of a hard-shadow result; values are those stored in the class map."""

    NOT_SCORED = 0
    CORRECT_LIT = 1
    CORRECT_SHADOW = 2
    ACNE = 3
    PETER_PANNING = 4
    LIGHT_LEAK = 5
    ALIASING = 6


def _hex_rgb(hex_colour: str) -> tuple[int, int, int]:
    """Turn ``"#rrggbb"`` into an ``(r, g, b)`` tuple of ints in [0, 255]."""
    digits = hex_colour.lstrip("#")
    return (int(digits[0:2], 16), int(digits[2:4], 16), int(digits[4:6], 16))


# Colours of the error-class image, exactly the spec's hex values; keys are the lower-case
# names of ErrorClass members. "Not scored" is black in the spec.
ERROR_CLASS_COLOURS: dict[str, tuple[int, int, int]] = {
    "not_scored": _hex_rgb("#000000"),
    "correct_lit": _hex_rgb("#d9d9d9"),
    "correct_shadow": _hex_rgb("#595959"),
    "acne": _hex_rgb("#e41a1c"),
    "peter_panning": _hex_rgb("#377eb8"),
    "light_leak": _hex_rgb("#ff00ff"),
    "aliasing": _hex_rgb("#ffd92f"),
}

# Lookup table from ErrorClass value to RGB, built once from ERROR_CLASS_COLOURS.
_CLASS_PALETTE = np.array(
    [ERROR_CLASS_COLOURS[member.name.lower()] for member in sorted(ErrorClass)],
    dtype=np.uint8,
)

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


@dataclass(frozen=True)
class HardShadowInputs:
    """Per-pixel inputs of the hard-shadow metrics for one case.

    Attributes
    ----------
    reference_visibility : (H, W) float32
        ``V``: Embree visibility of the light, exactly 0 or 1; NaN where the primary ray
        missed. Must be 0 or 1 wherever ``scored`` is True.
    technique_visibility : (H, W) float32
        ``R``: the technique's visibility in [0, 1] (PCF may be fractional), binarised at
        :data:`BINARISE_THRESHOLD` (``R >= 0.5`` is lit). Must be finite where scored;
        any value elsewhere is ignored.
    scored : (H, W) bool
        Spec rules 1, 3 and 4, computed by the caller: the primary ray hit geometry, the
        geometric normal faces the light, and the point lies inside the light's domain.
    geometry_match : (H, W) bool
        Spec rule 2: the raster pass sees the same primitive as the reference.
    occluder_distance : (H, W) float32
        ``t_occ``: scene-unit distance along the shadow ray to the first occluder; NaN or
        inf where the reference finds no occluder.
    edge_tolerance_px : (H, W) float or float
        ``w(p)``: edge tolerance in pixels, per pixel (the technique's projected texel
        footprint) or one scalar (``scoring.edge_tolerance_px``). Finite and >= 0 where
        scored.
    contact_distance : float
        ``g``: contact distance in scene units (``scoring.contact_distance``); finite, >= 0.
    """

    reference_visibility: np.ndarray
    technique_visibility: np.ndarray
    scored: np.ndarray
    geometry_match: np.ndarray
    occluder_distance: np.ndarray
    edge_tolerance_px: np.ndarray | float
    contact_distance: float


@dataclass(frozen=True)
class _Masks:
    """Validated boolean masks and float fields of one case, all (H, W)."""

    scored: np.ndarray  # S
    excluded_mismatch: np.ndarray  # pixels excluded by rule 2
    reference_lit: np.ndarray  # L
    reference_shadowed: np.ndarray  # D
    technique_lit: np.ndarray  # S & binarise(R) == 1
    technique_shadowed: np.ndarray  # Dr
    edge_tolerance: np.ndarray  # w(p), float64
    occluder_distance: np.ndarray  # t_occ, float64


def _validated_masks(inp: HardShadowInputs) -> _Masks:
    """Check the inputs against their contract and derive the spec's pixel sets.

    Raises
    ------
    MetricsInputError
        On a wrong shape or dtype, a scored pixel whose ``V`` is not 0 or 1, a scored
        pixel whose ``R`` or ``w`` is not finite, or a bad contact distance.
    """
    reference = np.asarray(inp.reference_visibility)
    if reference.ndim != 2:
        raise MetricsInputError(
            f"reference_visibility must be an (H, W) image, got shape {reference.shape}"
        )
    shape = reference.shape
    fields = {
        "technique_visibility": np.asarray(inp.technique_visibility),
        "scored": np.asarray(inp.scored),
        "geometry_match": np.asarray(inp.geometry_match),
        "occluder_distance": np.asarray(inp.occluder_distance),
    }
    for name, array in fields.items():
        if array.shape != shape:
            raise MetricsInputError(
                f"{name} has shape {array.shape}, but reference_visibility has {shape}; "
                "all per-pixel inputs must be the same (H, W) image"
            )
    for name in ("scored", "geometry_match"):
        if fields[name].dtype != np.bool_:
            raise MetricsInputError(
                f"{name} must be a bool mask, got dtype {fields[name].dtype}; "
                "build it with a comparison or .astype(bool)"
            )

    scored_by_caller = fields["scored"]
    geometry_match = fields["geometry_match"]
    reference_values = reference[scored_by_caller]
    is_hard_value = (reference_values == REFERENCE_LIT) | (reference_values == REFERENCE_SHADOWED)
    if not np.all(is_hard_value):
        bad = reference_values[~is_hard_value][0]
        raise MetricsInputError(
            f"reference_visibility is {bad!r} at a scored pixel; hard-shadow metrics need "
            "exactly 0 or 1 there (a NaN means the primary ray missed, so the pixel must "
            "not be scored; fractional visibility belongs to the soft-shadow metrics)"
        )

    # Rule 2. The caller's `scored` already implies a reference hit (rule 1), so every
    # pixel counted here has a finite V: geometry_mismatch counts pixels that would be
    # scored but for the raster seeing another primitive. Pixels the reference misses
    # and the raster hits are not counted (they are not scorable under rule 1 anyway).
    excluded_mismatch = scored_by_caller & ~geometry_match
    scored = scored_by_caller & geometry_match

    technique = fields["technique_visibility"]
    if not np.all(np.isfinite(technique[scored])):
        raise MetricsInputError(
            "technique_visibility is NaN or inf at a scored pixel; the raster pass must "
            "write a visibility in [0, 1] wherever it sees the reference's primitive"
        )
    technique_lit = scored & (technique >= BINARISE_THRESHOLD)
    technique_shadowed = scored & ~technique_lit

    tolerance = np.asarray(inp.edge_tolerance_px, dtype=np.float64)
    if tolerance.ndim == 0:
        tolerance = np.full(shape, float(tolerance))
    elif tolerance.shape != shape:
        raise MetricsInputError(
            f"edge_tolerance_px has shape {tolerance.shape}; it must be a scalar or an "
            f"(H, W) image of shape {shape}"
        )
    tolerance_scored = tolerance[scored]
    if not np.all(np.isfinite(tolerance_scored) & (tolerance_scored >= 0.0)):
        raise MetricsInputError(
            "edge_tolerance_px must be finite and >= 0 at every scored pixel; where the "
            "technique reports no texel footprint, fill in scoring.edge_tolerance_px"
        )

    contact = float(inp.contact_distance)
    if not (math.isfinite(contact) and contact >= 0.0):
        raise MetricsInputError(
            f"contact_distance is {contact!r}; it must be a finite distance >= 0 in scene "
            "units (scoring.contact_distance, default 2 % of the bounding-box diagonal)"
        )

    return _Masks(
        scored=scored,
        excluded_mismatch=excluded_mismatch,
        reference_lit=scored & (reference == REFERENCE_LIT),
        reference_shadowed=scored & (reference == REFERENCE_SHADOWED),
        technique_lit=technique_lit,
        technique_shadowed=technique_shadowed,
        edge_tolerance=tolerance,
        occluder_distance=np.asarray(fields["occluder_distance"], dtype=np.float64),
    )


def _distance_to(targets: np.ndarray) -> np.ndarray:
    """Euclidean pixel distance from every pixel to the nearest pixel of ``targets``.

    Parameters
    ----------
    targets : (H, W) bool

    Returns
    -------
    (H, W) float64
        0 on target pixels; ``inf`` everywhere when ``targets`` is empty.
    """
    if not targets.any():
        return np.full(targets.shape, np.inf)
    # distance_transform_edt measures the distance to the nearest zero of its input.
    return ndimage.distance_transform_edt(~targets)


def _edge_distance(masks: _Masks) -> np.ndarray:
    """``d_edge(p)``: distance from each scored pixel to the other reference class in S.

    Returns
    -------
    (H, W) float64
        For ``L`` pixels the distance to the nearest ``D`` pixel and vice versa, ``inf``
        when the other class is empty; ``inf`` outside ``S`` (never read there).
    """
    to_shadowed = _distance_to(masks.reference_shadowed)
    to_lit = _distance_to(masks.reference_lit)
    edge = np.full(masks.scored.shape, np.inf)
    edge[masks.reference_lit] = to_shadowed[masks.reference_lit]
    edge[masks.reference_shadowed] = to_lit[masks.reference_shadowed]
    return edge


def _region_boundary(region: np.ndarray, scored: np.ndarray) -> np.ndarray:
    """Boundary pixels of a shadow region within the scored set.

    A boundary pixel belongs to ``region`` and has a 4-neighbour that is scored but not in
    ``region``. Neighbours outside the image do not exist, so the image border is not a
    boundary by itself.

    Parameters
    ----------
    region : (H, W) bool
        A subset of ``scored``.
    scored : (H, W) bool

    Returns
    -------
    (H, W) bool
    """
    outside = np.pad(scored & ~region, 1, constant_values=False)
    neighbour_outside = (
        outside[:-2, 1:-1] | outside[2:, 1:-1] | outside[1:-1, :-2] | outside[1:-1, 2:]
    )
    return region & neighbour_outside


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


def _rate(numerator: int, denominator: int) -> float | None:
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
    scored = masks.scored
    lit, shadowed = masks.reference_lit, masks.reference_shadowed

    # binarise(R) != V, split by which way it is wrong.
    false_shadow = lit & masks.technique_shadowed
    false_lit = shadowed & masks.technique_lit
    error = false_shadow | false_lit

    near_edge = _edge_distance(masks) <= masks.edge_tolerance
    occluder = masks.occluder_distance
    # NaN/inf t_occ (no occluder recorded) is not a contact: such a pixel is a light leak.
    contact = np.isfinite(occluder) & (occluder <= inp.contact_distance)

    aliasing = error & near_edge
    acne = false_shadow & ~near_edge
    peter_panning = false_lit & ~near_edge & contact
    light_leak = false_lit & ~near_edge & ~contact

    classes = np.full(scored.shape, ErrorClass.NOT_SCORED, dtype=np.uint8)
    classes[lit & ~error] = ErrorClass.CORRECT_LIT
    classes[shadowed & ~error] = ErrorClass.CORRECT_SHADOW
    classes[acne] = ErrorClass.ACNE
    classes[peter_panning] = ErrorClass.PETER_PANNING
    classes[light_leak] = ErrorClass.LIGHT_LEAK
    classes[aliasing] = ErrorClass.ALIASING

    n_scored = int(np.count_nonzero(scored))
    n_lit = int(np.count_nonzero(lit))
    n_shadowed = int(np.count_nonzero(shadowed))
    n_error = int(np.count_nonzero(error))
    n_peter_panning = int(np.count_nonzero(peter_panning))

    if n_peter_panning:
        gap = float(np.percentile(occluder[peter_panning], PETER_PANNING_GAP_PERCENTILE))
    else:
        gap = NO_PETER_PANNING_GAP

    boundary_mean, boundary_p95, boundary_hausdorff = _boundary_distances(masks)

    intersection = int(np.count_nonzero(shadowed & masks.technique_shadowed))
    union = int(np.count_nonzero(shadowed | masks.technique_shadowed))

    raw = {
        "scored_pixels": n_scored,
        "geometry_mismatch": int(np.count_nonzero(masks.excluded_mismatch)),
        "false_shadow_rate": _rate(int(np.count_nonzero(false_shadow)), n_lit),
        "false_lit_rate": _rate(int(np.count_nonzero(false_lit)), n_shadowed),
        "acne_rate": _rate(int(np.count_nonzero(acne)), n_lit),
        "peter_panning_rate": _rate(n_peter_panning, n_shadowed),
        "light_leak_rate": _rate(int(np.count_nonzero(light_leak)), n_shadowed),
        "aliasing_rate": _rate(int(np.count_nonzero(aliasing)), n_scored),
        "peter_panning_gap": gap,
        "boundary_mean_px": boundary_mean,
        "boundary_p95_px": boundary_p95,
        "boundary_hausdorff_px": boundary_hausdorff,
        "iou": _rate(intersection, union),
        "agreement": _rate(n_scored - n_error, n_scored),
        "error_pixels": n_error,
        "reference_lit_pixels": n_lit,
        "reference_shadow_pixels": n_shadowed,
        "technique_shadow_pixels": int(np.count_nonzero(masks.technique_shadowed)),
        "acne_pixels": int(np.count_nonzero(acne)),
        "peter_panning_pixels": n_peter_panning,
        "light_leak_pixels": int(np.count_nonzero(light_leak)),
        "aliasing_pixels": int(np.count_nonzero(aliasing)),
    }
    metrics = {name: _json_safe(name, value) for name, value in raw.items()}
    return metrics, classes


def error_class_image(classes: np.ndarray) -> np.ndarray:
    """Colour a class map with the spec's error-class colours.

    Parameters
    ----------
    classes : (H, W) uint8
        :class:`ErrorClass` value per pixel, as returned by :func:`score_hard_shadows`.

    Returns
    -------
    (H, W, 3) uint8
        RGB image, row 0 top, colours from :data:`ERROR_CLASS_COLOURS`.

    Raises
    ------
    MetricsInputError
        If ``classes`` is not a 2-D integer array of :class:`ErrorClass` values.
    """
    classes = np.asarray(classes)
    if classes.ndim != 2 or not np.issubdtype(classes.dtype, np.integer):
        raise MetricsInputError(
            f"classes must be an (H, W) integer class map, got shape {classes.shape} "
            f"and dtype {classes.dtype}"
        )
    valid = (classes >= 0) & (classes < len(_CLASS_PALETTE))
    if not np.all(valid):
        bad = classes[~valid][0]
        raise MetricsInputError(
            f"classes holds {int(bad)}, which is not an ErrorClass value "
            f"(valid: 0 to {len(_CLASS_PALETTE) - 1})"
        )
    return _CLASS_PALETTE[classes]
