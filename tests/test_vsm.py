"""The vsm technique: variance shadow maps against the reference."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import CONTACT_LIGHTS, assert_agreement, builtin, reference_frame, render

from shadowproof.harness.scoring.scorers import score_hard as score
from shadowproof.raster.technique import TechniqueError


@pytest.mark.parametrize("kind", list(CONTACT_LIGHTS))
def test_vsm_agrees_with_the_reference_for_every_light_type(ctx, kind, tmp_path):
    scene = dataclasses.replace(builtin("contact_box", 240, 180), lights=(CONTACT_LIGHTS[kind],))
    frame = reference_frame(scene)
    share = assert_agreement(
        frame, render(ctx, scene, "vsm", resolution=1024), 0.99, tmp_path, f"vsm-{kind}"
    )
    print(f"vsm {kind}: agreement {share:.5f}")


def test_the_blur_filters_shadow_edges_into_fractions(ctx):
    scene = builtin("contact_box", 160, 120)
    sharp = render(ctx, scene, "vsm", resolution=512, blur=1).visibility
    soft = render(ctx, scene, "vsm", resolution=512, blur=9).visibility
    fractional = [np.count_nonzero((v > 0.02) & (v < 0.98)) for v in (sharp, soft)]
    print("fractional pixels, blur 1 and 9:", fractional)
    assert fractional[1] > 2 * fractional[0] > 0
    assert soft.min() >= 0.0 and soft.max() <= 1.0


def test_a_lone_plane_at_grazing_light_has_no_acne(ctx):
    scene = builtin("grazing_plane", 160, 120)
    metrics, _ = score(scene, reference_frame(scene), 0, render(ctx, scene, "vsm", resolution=512))
    assert metrics["acne_rate"] == 0.0


def test_bleed_reduction_must_stay_below_one(ctx):
    scene = builtin("contact_box", 64, 48)
    with pytest.raises(TechniqueError, match="bleed_reduction: 1.0 must be below 1"):
        render(ctx, scene, "vsm", bleed_reduction=1.0)
