"""Misregistration (metrics v1.1): a shadow right in shape but displaced is named as such.

The built-in shadow map with a deliberate lookup offset (``texel_offset``, the classic
half-texel / texel-centre bug) is scored against the reference on convex_caster, an
oracle scene whose shadow falls on a plane; ``normal_offset=0`` keeps the map's own
lookup unshifted (a normal offset of 0.5 texel moves the shadow by 0.5 sin(theta) texel
on a receiver lit at theta off its normal: 0.22 texel on convex_caster's ground, which the
registration measures). The synthetic cases build their masks by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import builtin, reference_frame, render

from shadowproof.harness.scoring import scorers
from shadowproof.harness.scoring.error_classes import ErrorClass
from shadowproof.harness.scoring.masks import HardShadowInputs
from shadowproof.harness.scoring.metrics import score_hard_shadows

#: "The right offset within 0.1 texel" of the issue.
OFFSET_TOLERANCE_TEXELS = 0.1
#: A map coarse enough that half a texel is a few pixels at 640x480 (about 6.8 px a texel
#: on convex_caster's ground), so that the displaced shadow errs beyond the edge tolerance.
MAP_RESOLUTION = 256


@pytest.fixture(scope="module")
def convex_caster():
    scene = builtin("convex_caster")
    return scene, reference_frame(scene)


def _score(ctx, convex_caster, texel_offset):
    scene, frame = convex_caster
    result = render(
        ctx, scene, resolution=MAP_RESOLUTION, normal_offset=0.0, texel_offset=texel_offset
    )
    return scorers.score_hard(scene, frame, 0, result)


@pytest.mark.parametrize("texel_offset", [0.5, 1.0])
def test_shifted_lookup_is_misregistration_with_its_offset(ctx, convex_caster, texel_offset):
    """A lookup at tc + o draws the shadow at tc - o: the offset is (-o, -o) texels."""
    values, classes = _score(ctx, convex_caster, texel_offset)
    assert values["misregistration_pixels"] > 0.25 * values["error_pixels"]
    assert values["misregistration_pixels"] == np.count_nonzero(
        classes == ErrorClass.MISREGISTRATION
    )
    assert (
        values["misregistration_rate"] == values["misregistration_pixels"] / values["scored_pixels"]
    )
    assert values["shadow_offset_du_texels"] == pytest.approx(
        -texel_offset, abs=OFFSET_TOLERANCE_TEXELS
    )
    assert values["shadow_offset_dv_texels"] == pytest.approx(
        -texel_offset, abs=OFFSET_TOLERANCE_TEXELS
    )
    assert values["shadow_offset_texels"] == pytest.approx(
        np.hypot(values["shadow_offset_du_texels"], values["shadow_offset_dv_texels"])
    )
    assert values["shadow_offset_px"] > 1.5  # beyond the edge tolerance


def test_unshifted_lookup_is_not_misregistration(ctx, convex_caster):
    values, classes = _score(ctx, convex_caster, 0.0)
    assert values["misregistration_pixels"] == 0 and values["misregistration_rate"] == 0.0
    assert not np.any(classes == ErrorClass.MISREGISTRATION)
    assert abs(values["shadow_offset_du_texels"]) < OFFSET_TOLERANCE_TEXELS
    assert abs(values["shadow_offset_dv_texels"]) < OFFSET_TOLERANCE_TEXELS
    assert values["error_pixels"] > 0  # the texels' stair steps: aliasing, not displacement
    assert values["aliasing_pixels"] == values["error_pixels"]


def test_texel_offset_zero_keeps_case_ids():
    """texel_offset at its default is left out of the resolved parameters (their hash is
    the case id)."""
    from shadowproof.raster.shadow_map import ShadowMap

    assert "texel_offset" not in ShadowMap.resolve_params({})
    assert ShadowMap.resolve_params({"texel_offset": 0.5})["texel_offset"] == 0.5


def _inputs(reference, technique, **kw):
    reference = np.asarray(reference, np.float32)
    return HardShadowInputs(
        reference_visibility=reference,
        technique_visibility=np.asarray(technique, np.float32),
        scored=np.ones(reference.shape, bool),
        geometry_match=np.ones(reference.shape, bool),
        occluder_distance=np.where(reference == 0.0, 10.0, np.nan).astype(np.float32),
        edge_tolerance_px=1.5,
        contact_distance=0.5,
        **kw,
    )


def _disc(shape, centre, radius):
    rows, cols = np.indices(shape)
    return np.hypot(rows - centre[0], cols - centre[1]) <= radius


def test_disc_moved_by_four_pixels_is_misregistration():
    """A disc of radius 12 moved 4 px right and 2 px up: every error is the displacement,
    fitted within 0.1 px; its length in texels follows from a 2 px footprint."""
    shape = (64, 64)
    reference = np.where(_disc(shape, (32, 30), 12), 0.0, 1.0)
    technique = np.where(_disc(shape, (30, 34), 12), 0.0, 1.0)
    values, classes = score_hard_shadows(_inputs(reference, technique, texel_footprint_px=2.0))
    assert values["shadow_offset_dx_px"] == pytest.approx(4.0, abs=0.1)
    assert values["shadow_offset_dy_px"] == pytest.approx(-2.0, abs=0.1)
    assert values["shadow_offset_texels"] == pytest.approx(values["shadow_offset_px"] / 2.0)
    assert values["shadow_offset_du_texels"] is None  # no map axes without coordinates
    assert values["misregistration_pixels"] >= 0.9 * values["error_pixels"]
    assert values["acne_pixels"] == values["light_leak_pixels"] == 0
    errors = (reference == 0.0) != (technique == 0.0)
    assert np.all(np.isin(classes[errors], [ErrorClass.MISREGISTRATION, ErrorClass.ALIASING]))


def test_shrunk_shadow_is_not_misregistration():
    """A disc whose technique copy has a smaller radius (the shadow lost its rim, as a
    too-large bias does): moving it explains nothing, so nothing is misregistration."""
    shape = (64, 64)
    reference = np.where(_disc(shape, (32, 32), 14), 0.0, 1.0)
    technique = np.where(_disc(shape, (32, 32), 10), 0.0, 1.0)
    values, classes = score_hard_shadows(_inputs(reference, technique))
    assert values["misregistration_pixels"] == 0
    assert values["shadow_offset_px"] < 0.1
    assert values["light_leak_pixels"] > 0


def test_shadow_recall_is_the_share_of_the_reference_shadow_drawn():
    """Reference shadow: 20 columns of 16 rows; the technique draws 5 of them."""
    reference = np.ones((16, 40), np.float32)
    reference[:, :20] = 0.0
    technique = np.ones((16, 40), np.float32)
    technique[:, :5] = 0.0
    values, _ = score_hard_shadows(_inputs(reference, technique))
    assert values["shadow_recall"] == 5 / 20
    assert values["iou"] == 5 / 20
    assert values["agreement"] == (640 - 15 * 16) / 640


def test_shadow_cut_at_a_straight_line_is_diagnosed_as_cut_off():
    """Reference shadow: a 30x24 block far above its occluder contact (t_occ 10 > g); the
    technique draws only its left 12 columns, as a shadow map whose frustum ends there."""
    reference = np.ones((40, 60), np.float32)
    reference[8:32, 10:40] = 0.0
    technique = np.ones((40, 60), np.float32)
    technique[8:32, 10:22] = 0.0
    values, classes = score_hard_shadows(_inputs(reference, technique))
    lost = (reference == 0.0) & (technique == 1.0)
    assert (
        values["cut_off_pixels"]
        == np.count_nonzero(
            lost & np.isin(classes, [ErrorClass.PETER_PANNING, ErrorClass.LIGHT_LEAK])
        )
        > 0
    )


def test_detached_contact_band_is_not_cut_off():
    """A band lost along the occluder's contact (t_occ from 0 there): peter-panning."""
    reference = np.ones((40, 60), np.float32)
    reference[8:32, 10:40] = 0.0
    occluder = np.where(reference == 0.0, 10.0, np.nan).astype(np.float32)
    occluder[8:32, 10:16] = np.linspace(0.0, 0.4, 6)[None, :]  # the contact, left edge
    technique = reference.copy()
    technique[8:32, 10:16] = 1.0
    inp = _inputs(reference, technique)
    from dataclasses import replace

    values, classes = score_hard_shadows(replace(inp, occluder_distance=occluder))
    assert values["peter_panning_pixels"] > 0
    assert values["cut_off_pixels"] == 0
