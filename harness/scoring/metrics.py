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

import concurrent.futures
import enum
import functools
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
    "ShadowOffset",
    "error_class_image",
    "texel_footprint_px",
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
    MISREGISTRATION = 7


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
    # Version 1.1 (docs/metrics.md): green, the one ColorBrewer Set1 hue the others leave.
    "misregistration": _hex_rgb("#4daf4a"),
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
    light_texel_coordinates : (H, W, 2) float64, optional
        Where each pixel's surface point falls in the technique's shadow map, in texels
        (``u`` right, ``v`` up the map; a cube map's faces at their atlas tiles); NaN where
        unknown. With it the shadow's misregistration is also given in texels, along the
        map's own axes (docs/metrics.md, version 1.1).
    texel_footprint_px : (H, W) float or float, optional
        Pixels per shadow-map texel (its largest screen extent). Without texel
        coordinates it turns the offset's length into texels (no direction).
    """

    reference_visibility: np.ndarray
    technique_visibility: np.ndarray
    scored: np.ndarray
    geometry_match: np.ndarray
    occluder_distance: np.ndarray
    edge_tolerance_px: np.ndarray | float
    contact_distance: float
    light_texel_coordinates: np.ndarray | None = None
    texel_footprint_px: np.ndarray | float | None = None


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

    # Computed once per case, on first use (a frozen dataclass keeps them in __dict__).
    @functools.cached_property
    def nearest_scored(self) -> tuple[np.ndarray, np.ndarray]:
        """(row, column) of every pixel's nearest pixel of ``S``: one feature transform
        that both shadow fields and the misregistration check share."""
        return _nearest_indices(self.scored)

    @functools.cached_property
    def shadow_field(self) -> np.ndarray:
        """:func:`_shadow_field`."""
        rows, cols = self.nearest_scored
        return self.reference_shadowed.astype(np.float64)[rows, cols]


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


def _bounding_window(mask: np.ndarray, margin: int = 0) -> tuple[slice, slice]:
    """The bounding box of a non-empty (H, W) ``mask``, grown by ``margin`` pixels on each
    side and clipped to the image: (row slice, column slice)."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return (
        slice(max(int(rows[0]) - margin, 0), min(int(rows[-1]) + margin + 1, mask.shape[0])),
        slice(max(int(cols[0]) - margin, 0), min(int(cols[-1]) + margin + 1, mask.shape[1])),
    )


def _distance_to_within(targets: np.ndarray, window: tuple[slice, slice]) -> np.ndarray:
    """:func:`_distance_to` on ``window`` only, where it is the same: every pixel of
    ``targets`` lies inside ``window``, and a distance measures offsets, not positions.

    Returns
    -------
    (h, w) float64
        The distances of the window's pixels.
    """
    return _distance_to(targets[window])


def _inner_boundary(region: np.ndarray) -> np.ndarray:
    """Pixels of ``region`` with a 4-neighbour in the image outside ``region``.

    The nearest ``region`` pixel ``q`` of a pixel ``p`` outside it is one of these: the
    neighbour of ``q`` one step towards ``p`` is nearer to ``p`` than ``q``, so it is not
    in ``region``, and it lies in the image (between ``p`` and ``q``).
    """
    outside = np.pad(~region, 1, constant_values=False)
    return region & (
        outside[:-2, 1:-1] | outside[2:, 1:-1] | outside[1:-1, :-2] | outside[1:-1, 2:]
    )


def _nearest_distances(sites: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Euclidean pixel distance from each pixel of ``queries`` (row-major order) to the
    nearest pixel of ``sites`` (both (H, W) bool, ``sites`` non-empty).

    The same numbers as ``distance_transform_edt`` (the square root of the squared
    integer offset to a nearest site, in float64), from a k-d tree over the sites.
    """
    from scipy.spatial import cKDTree

    site_at = np.argwhere(sites)
    query_at = np.argwhere(queries)
    if not len(query_at):
        return np.zeros(0)
    _, nearest = cKDTree(site_at).query(query_at)
    offset = (site_at[nearest] - query_at).astype(np.float64)
    return np.sqrt(offset[:, 0] * offset[:, 0] + offset[:, 1] * offset[:, 1])


def _edge_distance(masks: _Masks, at: np.ndarray) -> np.ndarray:
    """``d_edge(p)`` at the pixels ``at`` of S: distance to the other reference class in S.

    Only the error pixels' distances decide a class, so only those are measured (the
    nearest pixel of a class to a pixel outside it is on its :func:`_inner_boundary`).

    Returns
    -------
    (H, W) float64
        For ``L`` pixels of ``at`` the distance to the nearest ``D`` pixel and vice versa,
        ``inf`` when the other class is empty; ``inf`` elsewhere (never read there).
    """
    edge = np.full(masks.scored.shape, np.inf)
    for own, other in (
        (masks.reference_lit, masks.reference_shadowed),
        (masks.reference_shadowed, masks.reference_lit),
    ):
        query = at & own
        if other.any() and query.any():
            edge[query] = _nearest_distances(_inner_boundary(other), query)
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


# ------------------------------------------------------------------ misregistration (v1.1)
#
# A shadow right in shape but displaced (a half-texel or texel-centre bug in the lookup)
# errs along its whole outline: false light on one side, false shadow on the other. The
# displacement is estimated from the boundaries alone, then checked by moving the
# reference's shadow by it: when that removes most of the errors, the errors it removes
# are misregistration rather than acne, peter-panning, leaks or aliasing.

#: Boundary pixels paired farther apart than this (pixels) are different shadows, not one
#: shadow displaced: they take no part in the estimate.
MISREGISTRATION_SEARCH_PX = 8.0

#: Smoothing of both shadows for the registration, coarse to fine (pixels): the coarse
#: pass reaches offsets of a few pixels, the fine one resolves a fraction of one.
REGISTRATION_SMOOTHING_PX = (4.0, 2.0, 1.0)
#: Most Gauss-Newton steps per smoothing, and the step (offset units) that ends them early.
REGISTRATION_STEPS = 8
REGISTRATION_CONVERGED = 1e-3
#: Fewest boundary pixels per image for an estimate: below it a few stair steps would
#: decide the offset.
MIN_BOUNDARY_PIXELS = 16
#: Smallest offset (pixels) whose errors are called misregistration: the spec's default
#: edge tolerance. A shadow displaced by less errs only within it, where version 1 already
#: forgives the errors as aliasing (and where a binarised image cannot say which pixels a
#: sub-pixel offset moved); its offset is still measured and reported.
MIN_MISREGISTRATION_PX = 1.5
#: The offset must remove at least this share of the errors: a shadow that detached at its
#: contact (peter-panning) or lost a part is not improved by moving it, a displaced one is
#: (by 36 % to 47 % for half- and one-texel offsets measured on convex_caster, where the
#: texels' own stair steps stay; ``tests/test_misregistration.py``).
MISREGISTRATION_ERROR_REDUCTION = 1.0 / 3.0
#: ... and create at most this many new errors per error it explains: moving a shadow that
#: was cut short (a frustum cut-off) explains the lost part but uncovers as much on the
#: other side (0.56 for the synthetic cut-off of tests/test_misregistration.py), a displaced
#: shadow's stair steps far fewer (0.29 to 0.42 on the shifted maps and pyrender's).
MAX_CREATED_PER_EXPLAINED = 0.5
#: Boundary-normal directions whose share of the normal matrix's largest eigenvalue is
#: below this are unconstrained (a single straight edge says nothing along itself); the
#: offset has no component along them.
MIN_NORMAL_SPREAD = 0.05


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


def _nearest_indices(known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row, column) of every pixel's nearest ``known`` pixel (its own where known), ties
    broken as ``distance_transform_edt`` breaks them: always on the whole image."""
    rows, cols = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return rows, cols


def _nearest_filled(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``values`` with every pixel outside ``known`` set to its nearest known pixel's value."""
    rows, cols = _nearest_indices(known)
    return values[rows, cols]


def _shadow_field(masks: _Masks) -> np.ndarray:
    """The reference shadow as 1.0 (shadowed) / 0.0 (lit), unscored pixels filled from the
    nearest scored one, so that neither smoothing nor shifting sees the unscored set as
    light."""
    return masks.shadow_field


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


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares ``x`` of ``a @ x = b`` for (N, 2) ``a``; directions ``a`` leaves
    unconstrained (a single straight edge says nothing along itself) get no component."""
    values, vectors = np.linalg.eigh(a.T @ a)
    inverse = np.zeros_like(values)
    constrained = values > MIN_NORMAL_SPREAD * max(values.max(), np.finfo(float).tiny)
    inverse[constrained] = 1.0 / values[constrained]
    return vectors @ (inverse * (vectors.T @ (a.T @ b)))


def _shadow_offset(masks: _Masks, coordinates=None, footprint=None):
    """The systematic displacement of the technique's shadow against the reference's.

    Image registration (Lucas and Kanade 1981) of the two shadow masks, smoothed, over the
    scored pixels near either boundary: Gauss-Newton steps on the squared difference of the
    technique's shadow and the reference's moved by the offset, coarse to fine over
    :data:`REGISTRATION_SMOOTHING_PX`. With the technique's texel coordinates the offset is
    one vector ``t`` in the map, seen at each pixel as ``J^-1 t`` (``J`` the Jacobian of the
    coordinates: a receiver's slope and distance change how far a texel moves on screen);
    without them it is one vector in pixels, its length turned into texels by the
    footprint when one is given.

    Returns
    -------
    offset : ShadowOffset or None
        None when either shadow has fewer than :data:`MIN_BOUNDARY_PIXELS` boundary pixels.
    shift : callable or None
        ``shift()`` is the offset per pixel in pixels ``(dx, dy)``, (H, W, 2) float64
        (made on demand: most cases never need it).
    """
    reference_boundary = _region_boundary(masks.reference_shadowed, masks.scored)
    technique_boundary = _region_boundary(masks.technique_shadowed, masks.scored)
    if (
        min(np.count_nonzero(reference_boundary), np.count_nonzero(technique_boundary))
        < MIN_BOUNDARY_PIXELS
    ):
        return None, None
    shape = masks.scored.shape
    if coordinates is not None:
        jacobian = _texel_jacobian(coordinates)
        known = _known_texels(jacobian, masks.scored)
        if np.count_nonzero(known & reference_boundary) < MIN_BOUNDARY_PIXELS:
            return None, None
        nearest = _nearest_indices(known)

    # Pixels beyond the boundaries' window grown by the search distance are farther than
    # it from both boundaries (whole pixels: at least floor(distance) + 1 away).
    boundaries = reference_boundary | technique_boundary
    near = _bounding_window(boundaries, int(math.floor(MISREGISTRATION_SEARCH_PX)))
    band = np.zeros(shape, bool)
    band[near] = masks.scored[near] & (
        _distance_to_within(boundaries, near) <= MISREGISTRATION_SEARCH_PX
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
    texels = None
    if footprint is not None:
        footprint_at = np.broadcast_to(np.asarray(footprint, np.float64), shape)[reference_boundary]
        footprint_at = footprint_at[np.isfinite(footprint_at) & (footprint_at > 0.0)]
        if len(footprint_at):
            texels = math.hypot(dx, dy) / float(np.median(footprint_at))
    return ShadowOffset(dx, dy, None, None, texels, int(np.count_nonzero(band))), shift


#: Gaussian kernels reach this many standard deviations (scipy's default, given explicitly
#: because the registration window's margin depends on it).
GAUSSIAN_TRUNCATE = 4.0
#: Pixels the registration's window reaches beyond the band: the widest Gaussian's radius,
#: one for the gradient, one for the bilinear sample's second pixel, and room for offsets
#: of that many more pixels (a larger offset registers on the whole image).
REGISTRATION_WINDOW_MARGIN_PX = (
    int(GAUSSIAN_TRUNCATE * max(REGISTRATION_SMOOTHING_PX) + 0.5)
    + 2
    + int(MISREGISTRATION_SEARCH_PX)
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
    rows, cols = (index[window] for index in masks.nearest_scored)
    return (
        masks.reference_shadowed[rows, cols].astype(np.float64),
        masks.technique_shadowed[rows, cols].astype(np.float64),
    )


def _register(
    reference: np.ndarray,
    technique: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    k: np.ndarray,
    window: tuple[slice, slice],
    shape: tuple[int, int],
):
    """Gauss-Newton registration of the smoothed ``technique`` shadow against the
    ``reference`` moved by the offset, at the band pixels ``(rows, cols)`` of an image of
    ``shape``, smoothing and sampling only ``window`` of it (``reference`` and
    ``technique`` are the window's fields).

    Smoothing is separable and the same at every pixel, so values of the window more than
    a kernel radius (plus one for the gradient) from a side it does not share with the
    image equal the whole image's, bit for bit; a bilinear sample reads two pixels per
    axis, at coordinates shifted by the window's whole-pixel origin (an exact subtraction).

    Returns
    -------
    (2,) float64 or None
        The offset; None when a sample would read outside that exact part of the window.
    """
    r0, c0 = window[0].start, window[1].start
    local_rows, local_cols = rows - r0, cols - c0
    offset = np.zeros(2)
    for sigma in REGISTRATION_SMOOTHING_PX:
        reach = int(GAUSSIAN_TRUNCATE * float(sigma) + 0.5)
        # Band pixels read the smoothed technique; samples read two pixels of the
        # smoothed reference and of its gradient (one more in).
        spans = [_exact_span(window[axis], shape[axis], reach + 1) for axis in (0, 1)]
        if not all(
            _inside(at, *_exact_span(window[axis], shape[axis], reach))
            for axis, at in ((0, rows), (1, cols))
        ):
            return None
        r_smooth = ndimage.gaussian_filter(reference, sigma, truncate=GAUSSIAN_TRUNCATE)
        t_smooth = ndimage.gaussian_filter(technique, sigma, truncate=GAUSSIAN_TRUNCATE)[
            local_rows, local_cols
        ]
        g_row, g_col = np.gradient(r_smooth)
        for _ in range(REGISTRATION_STEPS):
            moved = k @ offset  # (N, 2): (dx, dy)
            where = [rows - moved[:, 1], cols - moved[:, 0]]
            if not all(_inside_pair(at, *spans[axis]) for axis, at in enumerate(where)):
                return None
            where = [where[0] - r0, where[1] - c0]
            warped = ndimage.map_coordinates(r_smooth, where, order=1, mode="nearest")
            gx = ndimage.map_coordinates(g_col, where, order=1, mode="nearest")
            gy = ndimage.map_coordinates(g_row, where, order=1, mode="nearest")
            # d(warped) / d(offset_j) = -(g . k[:, :, j])
            jac = -(gx[:, None] * k[:, 0, :] + gy[:, None] * k[:, 1, :])
            step = _solve(jac, t_smooth - warped)
            offset = offset + step
            if np.hypot(*step) < REGISTRATION_CONVERGED:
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
    the technique there. Empty unless the offset is at least :data:`MIN_MISREGISTRATION_PX`
    long and removes at least :data:`MISREGISTRATION_ERROR_REDUCTION` of the errors."""
    none = np.zeros_like(error)
    if offset is None or offset.px < MIN_MISREGISTRATION_PX:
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
    if remaining > (1.0 - MISREGISTRATION_ERROR_REDUCTION) * np.count_nonzero(error):
        return none
    explained = error & agrees
    created = np.count_nonzero(masks.scored & ~agrees & ~error)
    if created > MAX_CREATED_PER_EXPLAINED * np.count_nonzero(explained):
        return none
    return explained


# ------------------------------------------------------------------ shadow cut-off (v1.1)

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

    classes = np.full(scored.shape, ErrorClass.NOT_SCORED, dtype=np.uint8)
    classes[lit & ~error] = ErrorClass.CORRECT_LIT
    classes[shadowed & ~error] = ErrorClass.CORRECT_SHADOW
    classes[acne] = ErrorClass.ACNE
    classes[peter_panning] = ErrorClass.PETER_PANNING
    classes[light_leak] = ErrorClass.LIGHT_LEAK
    classes[aliasing] = ErrorClass.ALIASING
    classes[misregistration] = ErrorClass.MISREGISTRATION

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

    raw = {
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
