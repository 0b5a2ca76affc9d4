"""The inputs of the hard-shadow metrics, checked and turned into masks, and the pixel
distances every metric measures on them. CPU only, pure numpy/scipy."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

# The spec binarises R at 0.5 with R >= 0.5 counting as lit: a PCF result exactly halfway
# between lit and shadowed is given the benefit of the doubt, so a technique is never
# charged with false shadow for a tie.
BINARISE_THRESHOLD = 0.5


# Values of the reference visibility V for hard lights.
REFERENCE_LIT = 1.0


REFERENCE_SHADOWED = 0.0


class MetricsInputError(ValueError):
    """Inputs to the metrics violate their documented shape, dtype or value contract."""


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
    reference, fields = _checked_fields(inp)
    shape = reference.shape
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
    return _Masks(
        scored=scored,
        excluded_mismatch=excluded_mismatch,
        reference_lit=scored & (reference == REFERENCE_LIT),
        reference_shadowed=scored & (reference == REFERENCE_SHADOWED),
        technique_lit=technique_lit,
        technique_shadowed=scored & ~technique_lit,
        edge_tolerance=_checked_tolerance(inp, shape, scored),
        occluder_distance=np.asarray(fields["occluder_distance"], dtype=np.float64),
    )


def _checked_fields(inp: HardShadowInputs) -> tuple[np.ndarray, dict]:
    """The reference visibility and the other per-pixel inputs as arrays, their shapes
    and mask dtypes checked, and the contact distance checked."""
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
    contact = float(inp.contact_distance)
    if not (math.isfinite(contact) and contact >= 0.0):
        raise MetricsInputError(
            f"contact_distance is {contact!r}; it must be a finite distance >= 0 in scene "
            "units (scoring.contact_distance, default 2 % of the bounding-box diagonal)"
        )
    return reference, fields


def _checked_tolerance(inp: HardShadowInputs, shape: tuple, scored: np.ndarray) -> np.ndarray:
    """The edge tolerance as an (H, W) float64 image, finite and >= 0 where scored."""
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
    return tolerance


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


def _nearest_indices(known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row, column) of every pixel's nearest ``known`` pixel (its own where known), ties
    broken as ``distance_transform_edt`` breaks them: always on the whole image."""
    rows, cols = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return rows, cols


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
