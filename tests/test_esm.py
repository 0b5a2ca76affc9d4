"""Issue 25: the esm technique, exponential shadow maps, against the reference.

A high exponent is close to the binary test; a low one draws a faint umbra (visibility well
above 0 inside the shadow), one of the engine faults the diagnoses must recognise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import CONTACT_LIGHTS, assert_agreement, builtin, reference_frame, render
from scipy import ndimage

from shadowproof.harness import cli
from shadowproof.harness.run.suite import default_techniques
from shadowproof.raster import registry

WIDTH, HEIGHT = 160, 120
MAP_RESOLUTION = 1024
#: Pixels a reference-shadowed pixel must lie from any reference-lit one to be umbra: the
#: default 5-texel blur reaches about one pixel at this map and image size.
UMBRA_MARGIN_PX = 3.0


@pytest.fixture(scope="module")
def contact():
    scene = builtin("contact_box", WIDTH, HEIGHT)
    return scene, reference_frame(scene)


def _umbra_median(frame, result) -> float:
    """Median technique visibility over the reference's umbra (0 is right)."""
    lv = frame.lights[0]
    scored = frame.hit & lv.receives & (result.primitive_id == frame.primitive_id)
    lit, shadow = scored & (lv.visibility == 1.0), scored & (lv.visibility == 0.0)
    umbra = shadow & (ndimage.distance_transform_edt(~lit) > UMBRA_MARGIN_PX)
    assert np.count_nonzero(umbra) > 200  # 377 at 160 x 120
    return float(np.median(result.visibility[umbra]))


@pytest.mark.parametrize("kind", list(CONTACT_LIGHTS))
def test_a_high_exponent_agrees_with_the_reference_for_every_light_type(ctx, kind, tmp_path):
    scene = dataclasses.replace(
        builtin("contact_box", WIDTH, HEIGHT), lights=(CONTACT_LIGHTS[kind],)
    )
    frame = reference_frame(scene)
    result = render(ctx, scene, "esm", resolution=MAP_RESOLUTION)  # exponent 80, blur 5
    # measured 0.99701 (directional), 0.99953 (spot), 0.99963 (point)
    share = assert_agreement(frame, result, 0.99, tmp_path, f"esm-{kind}")
    print(f"esm {kind}: agreement {share:.5f}")
    assert np.all(np.isfinite(result.visibility))
    assert result.visibility.min() >= 0.0 and result.visibility.max() <= 1.0


def test_a_low_exponent_draws_a_faint_umbra(ctx, contact):
    scene, frame = contact
    medians = {
        c: _umbra_median(frame, render(ctx, scene, "esm", resolution=MAP_RESOLUTION, exponent=c))
        for c in (5.0, 20.0, 40.0, 80.0)
    }
    print("umbra medians by exponent:", {c: round(m, 4) for c, m in medians.items()})
    assert medians[5.0] > 0.5  # measured 0.6862: exp(-5 dz), dz about 0.075 of the depth range
    assert medians[80.0] < 0.05  # measured 0.0025
    # exp(-c dz) darkens as c grows: measured 0.6862, 0.2220, 0.0494, 0.0025
    assert medians[5.0] > medians[20.0] > medians[40.0] > medians[80.0]


def test_a_low_exponents_faint_umbra_binarises_as_lit(ctx, contact):
    """Why the binarised error classes miss the fault: at exponent 5 every umbra pixel
    reads above 0.5, so agreement falls to the reference-lit share (0.96008 here)."""
    scene, frame = contact
    faint = render(ctx, scene, "esm", resolution=MAP_RESOLUTION, exponent=5.0)
    unshadowed = render(ctx, scene, "esm", resolution=MAP_RESOLUTION, exponent=0.0)
    lv = frame.lights[0]
    scored = frame.hit & lv.receives & (faint.primitive_id == frame.primitive_id)
    # exponent 0: no shadow at all (1 to float32 rounding of the bilinear weights' logs)
    assert unshadowed.visibility[scored].min() > 1.0 - 1e-6
    lit_share = float(np.mean(lv.visibility[scored] == 1.0))
    binarised = float(np.mean((faint.visibility[scored] >= 0.5) == (lv.visibility[scored] == 1)))
    assert binarised == pytest.approx(lit_share, abs=0.002)


def test_the_blur_filters_shadow_edges_into_fractions(ctx, contact):
    scene, _ = contact
    sharp = render(ctx, scene, "esm", resolution=512, blur=1, exponent=80.0).visibility
    soft = render(ctx, scene, "esm", resolution=512, blur=9, exponent=80.0).visibility
    fractional = [np.count_nonzero((v > 0.02) & (v < 0.98)) for v in (sharp, soft)]
    print("fractional pixels, blur 1 and 9:", fractional)
    assert fractional[1] > 2 * fractional[0] > 0  # measured 362 and 133
    assert soft.min() >= 0.0 and soft.max() <= 1.0


def test_the_largest_exponent_and_blur_neither_overflow_nor_fail(ctx, contact):
    """Depths are stored and filtered in log space: no exp(c * d) is ever stored."""
    scene, _ = contact
    result = render(ctx, scene, "esm", resolution=256, exponent=10000.0, blur=255)
    assert np.all(np.isfinite(result.visibility))
    assert result.visibility.min() >= 0.0 and result.visibility.max() <= 1.0
    assert result.diagnostics["exponent"] == 10000.0


def test_esm_is_listed_with_its_parameters_and_opted_into_by_name(capsys):
    assert cli.main(["techniques"]) == 0
    lines = capsys.readouterr().out.splitlines()
    start = lines.index("esm  (effects: hard_shadows)")
    block = []
    for line in lines[start + 1 :]:
        if not line.startswith(" "):
            break
        block.append(line.split())
    listed = {words[0]: words[1:4] for words in block[1:]}  # after the summary line
    assert listed["exponent"] == ["float", "default", "80"]  # as typed (issue 26)
    assert listed["blur"] == ["int", "default", "5"]
    assert listed["resolution"] == ["int", "default", "1024"]
    assert {"depth_bias", "slope_bias", "normal_offset", "camera_depth"} <= set(listed)
    assert registry.get("esm").name == "esm"
    names = [config.name for config in default_techniques(builtin("contact_box"))]
    assert "esm" not in names and "shadow_map" in names
