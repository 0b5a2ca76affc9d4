"""Hard-shadow metrics on synthetic masks, one cause of error at a time.

Every expected number is known by construction from the masks each test builds; the
docstrings say how.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from shadowproof.harness.scoring.error_classes import (
    ERROR_CLASS_COLOURS,
    ErrorClass,
    error_class_image,
)
from shadowproof.harness.scoring.masks import HardShadowInputs, MetricsInputError
from shadowproof.harness.scoring.metrics import HARD_SHADOW_METRIC_NAMES, score_hard_shadows

# Scene-unit contact distance g used by the synthetic cases; any positive value would do.
CONTACT = 0.5
# The spec's default scoring.edge_tolerance_px.
DEFAULT_TOLERANCE_PX = 1.5
# t_occ of reference-shadowed pixels that the tests never expect to be read: far beyond g.
FAR_OCCLUDER = 10.0


def _inputs(
    reference,
    technique,
    *,
    scored=None,
    geometry_match=None,
    occluder_distance=None,
    edge_tolerance_px=DEFAULT_TOLERANCE_PX,
    contact_distance=CONTACT,
):
    reference = np.asarray(reference, dtype=np.float32)
    if scored is None:
        scored = np.isfinite(reference)
    if geometry_match is None:
        geometry_match = np.ones(reference.shape, dtype=bool)
    if occluder_distance is None:
        occluder_distance = np.where(reference == 0.0, FAR_OCCLUDER, np.nan)
    return HardShadowInputs(
        reference_visibility=reference,
        technique_visibility=np.asarray(technique, dtype=np.float32),
        scored=scored,
        geometry_match=geometry_match,
        occluder_distance=np.asarray(occluder_distance, dtype=np.float32),
        edge_tolerance_px=edge_tolerance_px,
        contact_distance=contact_distance,
    )


def _score(inp):
    """Score and check what every result must satisfy: names, types, strict JSON."""
    metrics, classes = score_hard_shadows(inp)
    assert set(HARD_SHADOW_METRIC_NAMES) <= set(metrics)
    assert "agreement" in metrics
    for name, value in metrics.items():
        assert value is None or type(value) in (int, float), (name, type(value))
        assert value is None or math.isfinite(value), name
    json.dumps(metrics, allow_nan=False)
    assert classes.shape == inp.reference_visibility.shape
    assert classes.dtype == np.uint8
    return metrics, classes


def _half_shadow(shape=(16, 16), shadow_columns=8):
    """V with columns [0, shadow_columns) shadowed and the rest lit."""
    reference = np.ones(shape, dtype=np.float32)
    reference[:, :shadow_columns] = 0.0
    return reference


def _only_nonzero(metrics, names):
    """Assert the given rates are > 0 and every other defined rate is exactly 0.0."""
    rates = [
        "false_shadow_rate",
        "false_lit_rate",
        "acne_rate",
        "peter_panning_rate",
        "light_leak_rate",
        "aliasing_rate",
    ]
    for name in rates:
        if name in names:
            assert metrics[name] > 0.0, name
        elif metrics[name] is not None:
            assert metrics[name] == 0.0, name


def test_perfect_agreement_scores_zero_everywhere():
    """R == V, with a top row the primary rays miss (NaN V, NaN R, not scored)."""
    reference = _half_shadow()
    reference[0, :] = np.nan
    technique = reference.copy()
    metrics, classes = _score(_inputs(reference, technique))

    assert metrics["scored_pixels"] == 15 * 16
    assert metrics["geometry_mismatch"] == 0
    for name in (
        "false_shadow_rate",
        "false_lit_rate",
        "acne_rate",
        "peter_panning_rate",
        "light_leak_rate",
        "aliasing_rate",
    ):
        assert metrics[name] == 0.0, name
    assert metrics["peter_panning_gap"] == 0.0
    assert metrics["iou"] == 1.0
    assert metrics["agreement"] == 1.0
    assert metrics["error_pixels"] == 0
    assert metrics["boundary_mean_px"] == 0.0
    assert metrics["boundary_p95_px"] == 0.0
    assert metrics["boundary_hausdorff_px"] == 0.0
    assert np.all(classes[0] == ErrorClass.NOT_SCORED)
    assert np.all(classes[1:, :8] == ErrorClass.CORRECT_SHADOW)
    assert np.all(classes[1:, 8:] == ErrorClass.CORRECT_LIT)


def test_isolated_false_shadows_on_lit_surface_are_acne():
    """All lit, 3 technique-shadow pixels: D is empty, so d_edge is infinite -> acne 3/1024."""
    reference = np.ones((32, 32), dtype=np.float32)
    technique = reference.copy()
    acne_pixels = [(5, 5), (20, 7), (10, 25)]
    for pixel in acne_pixels:
        technique[pixel] = 0.0
    metrics, classes = _score(_inputs(reference, technique))

    _only_nonzero(metrics, {"acne_rate", "false_shadow_rate"})
    assert metrics["acne_rate"] == 3 / 1024
    assert metrics["false_shadow_rate"] == 3 / 1024
    assert metrics["aliasing_rate"] == 0.0
    assert metrics["acne_pixels"] == 3
    assert metrics["agreement"] == 1021 / 1024
    # No reference shadow: the rates over D have no denominator.
    assert metrics["false_lit_rate"] is None
    assert metrics["peter_panning_rate"] is None
    assert metrics["light_leak_rate"] is None
    # D is empty, Dr has 3 pixels: intersection 0 over union 3.
    assert metrics["iou"] == 0.0
    # Only the technique has a boundary: no distance is defined.
    assert metrics["boundary_mean_px"] is None
    assert metrics["boundary_p95_px"] is None
    assert metrics["boundary_hausdorff_px"] is None
    for pixel in acne_pixels:
        assert classes[pixel] == ErrorClass.ACNE
    assert np.count_nonzero(classes == ErrorClass.ACNE) == 3


def test_square_shifted_by_one_pixel_is_aliasing():
    """A 10x10 shadow square at rows/cols 10-19 whose technique copy sits at cols 11-20.

    Errors: col 10 (V=0, R=1) and col 20 (V=1, R=0), rows 10-19, each 1 px from the other
    reference class -> 20 aliasing pixels of 1024. Boundaries are the two 36-pixel
    perimeters; per directed set, 18 pixels lie on the other perimeter (distance 0) and 18
    are 1 px from it, so mean 0.5, p95 1, hausdorff 1. IoU = 90 / 110.
    """
    reference = np.ones((32, 32), dtype=np.float32)
    reference[10:20, 10:20] = 0.0
    technique = np.ones((32, 32), dtype=np.float32)
    technique[10:20, 11:21] = 0.0
    metrics, classes = _score(_inputs(reference, technique))

    _only_nonzero(metrics, {"aliasing_rate", "false_shadow_rate", "false_lit_rate"})
    assert metrics["aliasing_rate"] == 20 / 1024
    assert metrics["aliasing_pixels"] == 20
    assert metrics["false_lit_rate"] == 10 / 100
    assert metrics["false_shadow_rate"] == 10 / 924
    assert metrics["acne_rate"] == 0.0
    assert metrics["peter_panning_rate"] == 0.0
    assert metrics["light_leak_rate"] == 0.0
    assert metrics["iou"] == 90 / 110
    assert metrics["boundary_mean_px"] == 0.5
    assert metrics["boundary_p95_px"] == 1.0
    assert metrics["boundary_hausdorff_px"] == 1.0
    assert np.all(classes[10:20, 10] == ErrorClass.ALIASING)
    assert np.all(classes[10:20, 20] == ErrorClass.ALIASING)


def test_straight_edge_shifted_by_one_pixel_has_boundary_distance_one():
    """Shadow edge between cols 15|16 moved to 16|17: every boundary pixel is 1 px off."""
    reference = _half_shadow((16, 32), shadow_columns=16)
    technique = _half_shadow((16, 32), shadow_columns=17)
    metrics, _ = _score(_inputs(reference, technique))

    _only_nonzero(metrics, {"aliasing_rate", "false_shadow_rate"})
    assert metrics["aliasing_rate"] == 16 / 512
    assert metrics["boundary_mean_px"] == 1.0
    assert metrics["boundary_p95_px"] == 1.0
    assert metrics["boundary_hausdorff_px"] == 1.0
    assert metrics["iou"] == 16 / 17


def _detached_band_case(band_occluder_distance):
    """32x32, D = cols 0-19 (640 px), L = cols 20-31; the technique lights col 3, rows 5-25.

    The band's 21 pixels are 17 px from the lit region, far beyond the 1.5 px tolerance.
    """
    reference = _half_shadow((32, 32), shadow_columns=20)
    technique = reference.copy()
    technique[5:26, 3] = 1.0
    occluder = np.where(reference == 0.0, FAR_OCCLUDER, np.nan)
    occluder[5:26, 3] = band_occluder_distance
    return _inputs(reference, technique, occluder_distance=occluder)


def test_detached_shadow_near_occluder_is_peter_panning_with_gap():
    """Band t_occ = k/64 for k = 1..21 (shuffled), all <= g = 0.5 -> peter_panning.

    The 95th percentile of 21 sorted values with linear interpolation sits at index
    0.95 * 20 = 19 exactly, so the gap is the 20th value, 20/64 (exact in float32).
    """
    band = np.arange(1, 22, dtype=np.float64) / 64.0
    np.random.default_rng(7).shuffle(band)
    metrics, classes = _score(_detached_band_case(band))

    _only_nonzero(metrics, {"peter_panning_rate", "false_lit_rate"})
    assert metrics["peter_panning_rate"] == 21 / 640
    assert metrics["false_lit_rate"] == 21 / 640
    assert metrics["peter_panning_pixels"] == 21
    assert metrics["light_leak_rate"] == 0.0
    assert metrics["aliasing_rate"] == 0.0
    assert metrics["acne_rate"] == 0.0
    assert metrics["peter_panning_gap"] == 20 / 64
    assert np.all(classes[5:26, 3] == ErrorClass.PETER_PANNING)
    assert np.count_nonzero(classes == ErrorClass.PETER_PANNING) == 21


def test_occluder_exactly_at_contact_distance_is_peter_panning():
    """The rule is t_occ <= g, so t_occ == g is still a contact."""
    metrics, _ = _score(_detached_band_case(CONTACT))
    assert metrics["peter_panning_rate"] == 21 / 640
    assert metrics["light_leak_rate"] == 0.0
    assert metrics["peter_panning_gap"] == CONTACT


def test_detached_shadow_far_from_occluder_is_light_leak():
    """Same band with t_occ = g + k/64 > g -> light_leak, and no peter-panning gap."""
    band = CONTACT + np.arange(1, 22, dtype=np.float64) / 64.0
    metrics, classes = _score(_detached_band_case(band))

    _only_nonzero(metrics, {"light_leak_rate", "false_lit_rate"})
    assert metrics["light_leak_rate"] == 21 / 640
    assert metrics["light_leak_pixels"] == 21
    assert metrics["peter_panning_rate"] == 0.0
    assert metrics["peter_panning_gap"] == 0.0
    assert np.all(classes[5:26, 3] == ErrorClass.LIGHT_LEAK)


@pytest.mark.parametrize("missing", [np.nan, np.inf])
def test_false_lit_without_recorded_occluder_is_light_leak(missing):
    """No finite t_occ means no nearby occluder: light_leak, never peter_panning."""
    metrics, _ = _score(_detached_band_case(missing))
    assert metrics["light_leak_rate"] == 21 / 640
    assert metrics["peter_panning_rate"] == 0.0


def test_no_reference_shadow_gives_none_not_nan_or_zero():
    """All lit and all agreed: the rates over D, and the IoU, have empty denominators."""
    reference = np.ones((8, 8), dtype=np.float32)
    metrics, _ = _score(_inputs(reference, reference.copy()))

    assert metrics["false_lit_rate"] is None
    assert metrics["peter_panning_rate"] is None
    assert metrics["light_leak_rate"] is None
    assert metrics["iou"] is None
    assert metrics["false_shadow_rate"] == 0.0
    assert metrics["acne_rate"] == 0.0
    assert metrics["aliasing_rate"] == 0.0
    assert metrics["agreement"] == 1.0
    assert metrics["peter_panning_gap"] == 0.0
    # Neither side has a boundary: they agree, distance 0.
    assert metrics["boundary_mean_px"] == 0.0
    assert metrics["boundary_p95_px"] == 0.0
    assert metrics["boundary_hausdorff_px"] == 0.0


def test_nothing_scored_gives_none_for_every_rate():
    """Every primary ray misses: no denominator exists, and no NaN leaks through."""
    reference = np.full((4, 4), np.nan, dtype=np.float32)
    metrics, classes = _score(_inputs(reference, reference.copy()))

    assert metrics["scored_pixels"] == 0
    for name in (
        "false_shadow_rate",
        "false_lit_rate",
        "acne_rate",
        "peter_panning_rate",
        "light_leak_rate",
        "aliasing_rate",
        "iou",
        "agreement",
    ):
        assert metrics[name] is None, name
    assert np.all(classes == ErrorClass.NOT_SCORED)


def test_geometry_mismatch_pixels_are_counted_and_excluded():
    """Two scored pixels whose raster primitive differs are excluded and counted.

    (8, 8) is the only reference-shadow pixel but is mismatched, so D is empty and the
    false shadow at its neighbour (8, 9) has infinite d_edge: acne, not aliasing. The
    mismatched (2, 2) has a wrong R but is no error. The unscored, mismatched (0, 0) is
    not counted, as rule 2 only excludes pixels that would otherwise be scored.
    """
    reference = np.ones((16, 16), dtype=np.float32)
    reference[8, 8] = 0.0
    reference[0, 0] = np.nan
    technique = np.ones((16, 16), dtype=np.float32)
    technique[8, 8] = 0.0
    technique[8, 9] = 0.0
    technique[2, 2] = 0.0
    geometry_match = np.ones((16, 16), dtype=bool)
    geometry_match[[8, 2, 0], [8, 2, 0]] = False
    metrics, classes = _score(_inputs(reference, technique, geometry_match=geometry_match))

    assert metrics["geometry_mismatch"] == 2
    assert metrics["scored_pixels"] == 256 - 3
    assert metrics["acne_rate"] == 1 / 253
    assert metrics["aliasing_rate"] == 0.0
    assert metrics["error_pixels"] == 1
    assert metrics["false_lit_rate"] is None
    assert classes[8, 9] == ErrorClass.ACNE
    for pixel in [(8, 8), (2, 2), (0, 0)]:
        assert classes[pixel] == ErrorClass.NOT_SCORED


@pytest.mark.parametrize(
    ("technique_value", "expected_acne_pixels"),
    [(0.5, 0), (0.75, 0), (0.4999, 1), (0.25, 1)],
)
def test_fractional_technique_visibility_binarises_at_one_half(
    technique_value, expected_acne_pixels
):
    """R >= 0.5 is lit (no error on a lit surface); R < 0.5 is shadow (acne there)."""
    reference = np.ones((8, 8), dtype=np.float32)
    technique = reference.copy()
    technique[4, 4] = technique_value
    metrics, _ = _score(_inputs(reference, technique))
    assert metrics["acne_pixels"] == expected_acne_pixels
    assert metrics["acne_rate"] == expected_acne_pixels / 64


def test_fractional_technique_visibility_in_shadow():
    """In reference shadow, R = 0.5 counts as lit (an error), R = 0.49 as shadow."""
    reference = np.zeros((8, 8), dtype=np.float32)
    technique = reference.copy()
    technique[2, 2] = 0.5
    technique[5, 5] = 0.49
    metrics, _ = _score(_inputs(reference, technique))
    assert metrics["false_lit_rate"] == 1 / 64


def test_error_class_image_uses_the_spec_colours():
    """One pixel of each class; colours written out here from the spec's hex codes (and
    docs/metrics.md's for misregistration, version 1.1)."""
    spec_hex = {
        ErrorClass.NOT_SCORED: "000000",
        ErrorClass.CORRECT_LIT: "d9d9d9",
        ErrorClass.CORRECT_SHADOW: "595959",
        ErrorClass.ACNE: "e41a1c",
        ErrorClass.PETER_PANNING: "377eb8",
        ErrorClass.LIGHT_LEAK: "ff00ff",
        ErrorClass.ALIASING: "ffd92f",
        ErrorClass.MISREGISTRATION: "4daf4a",
    }
    classes = np.array([[int(c) for c in ErrorClass]], dtype=np.uint8)
    image = error_class_image(classes)

    assert image.shape == (1, len(ErrorClass), 3)
    assert image.dtype == np.uint8
    for column, member in enumerate(ErrorClass):
        expected = tuple(bytes.fromhex(spec_hex[member]))
        assert tuple(int(v) for v in image[0, column]) == expected, member.name
        assert ERROR_CLASS_COLOURS[member.name.lower()] == expected


def test_error_class_image_keeps_row_order():
    """Row 0 of the class map is row 0 of the image (top), no vertical flip."""
    classes = np.full((3, 2), ErrorClass.CORRECT_LIT, dtype=np.uint8)
    classes[0, 1] = ErrorClass.ACNE
    image = error_class_image(classes)
    assert tuple(image[0, 1]) == ERROR_CLASS_COLOURS["acne"]
    assert tuple(image[2, 1]) == ERROR_CLASS_COLOURS["correct_lit"]


def test_error_class_image_rejects_unknown_class():
    with pytest.raises(MetricsInputError, match="not an ErrorClass value"):
        error_class_image(np.full((2, 2), len(ErrorClass), dtype=np.uint8))


def _one_false_shadow_four_pixels_from_edge(edge_tolerance_px):
    """D = cols 0-3; a false shadow at (8, 7), exactly 4 px from the nearest D pixel (8, 3)."""
    reference = _half_shadow((16, 16), shadow_columns=4)
    technique = reference.copy()
    technique[8, 7] = 0.0
    return _inputs(reference, technique, edge_tolerance_px=edge_tolerance_px)


@pytest.mark.parametrize(
    ("tolerance_at_pixel", "expected"),
    [(5.0, ErrorClass.ALIASING), (4.0, ErrorClass.ALIASING), (3.99, ErrorClass.ACNE)],
)
def test_per_pixel_edge_tolerance_is_honoured(tolerance_at_pixel, expected):
    """The same error is aliasing where w(p) >= d_edge = 4 and acne where w(p) < 4."""
    tolerance = np.full((16, 16), DEFAULT_TOLERANCE_PX)
    tolerance[8, 7] = tolerance_at_pixel
    metrics, classes = _score(_one_false_shadow_four_pixels_from_edge(tolerance))
    assert classes[8, 7] == expected
    if expected == ErrorClass.ALIASING:
        assert (metrics["aliasing_rate"], metrics["acne_rate"]) == (1 / 256, 0.0)
    else:
        assert (metrics["aliasing_rate"], metrics["acne_rate"]) == (0.0, 1 / 192)


def test_scalar_edge_tolerance_applies_everywhere():
    _, wide = _score(_one_false_shadow_four_pixels_from_edge(4.0))
    _, narrow = _score(_one_false_shadow_four_pixels_from_edge(DEFAULT_TOLERANCE_PX))
    assert wide[8, 7] == ErrorClass.ALIASING
    assert narrow[8, 7] == ErrorClass.ACNE


def test_fractional_reference_visibility_is_rejected():
    reference = np.ones((4, 4), dtype=np.float32)
    reference[1, 1] = 0.5
    with pytest.raises(MetricsInputError, match="exactly 0 or 1"):
        score_hard_shadows(_inputs(reference, np.ones((4, 4))))


def test_scored_pixel_without_reference_hit_is_rejected():
    reference = np.ones((4, 4), dtype=np.float32)
    reference[1, 1] = np.nan
    inp = _inputs(reference, np.ones((4, 4)), scored=np.ones((4, 4), dtype=bool))
    with pytest.raises(MetricsInputError, match="primary ray missed"):
        score_hard_shadows(inp)


def test_non_bool_mask_is_rejected():
    reference = np.ones((4, 4), dtype=np.float32)
    inp = _inputs(reference, reference, scored=np.ones((4, 4), dtype=np.float32))
    with pytest.raises(MetricsInputError, match="scored must be a bool mask"):
        score_hard_shadows(inp)


def test_shape_mismatch_is_rejected():
    reference = np.ones((4, 4), dtype=np.float32)
    with pytest.raises(MetricsInputError, match="technique_visibility has shape"):
        score_hard_shadows(_inputs(reference, np.ones((4, 5))))


def test_wrong_tolerance_shape_is_rejected():
    reference = np.ones((4, 4), dtype=np.float32)
    inp = _inputs(reference, reference, edge_tolerance_px=np.ones((2, 2)))
    with pytest.raises(MetricsInputError, match="edge_tolerance_px has shape"):
        score_hard_shadows(inp)


def test_non_finite_technique_at_scored_pixel_is_rejected():
    reference = np.ones((4, 4), dtype=np.float32)
    technique = reference.copy()
    technique[0, 0] = np.nan
    with pytest.raises(MetricsInputError, match="technique_visibility is NaN or inf"):
        score_hard_shadows(_inputs(reference, technique))


def test_negative_contact_distance_is_rejected():
    reference = np.ones((4, 4), dtype=np.float32)
    with pytest.raises(MetricsInputError, match="contact_distance is -1.0"):
        score_hard_shadows(_inputs(reference, reference, contact_distance=-1.0))
