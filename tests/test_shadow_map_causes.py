"""One cause at a time: each shadow-map failure shows up as its own error class."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import CONTACT_LIGHTS, agreement, assert_agreement, builtin, reference_frame, render

from shadowproof.harness.scoring.scorers import score_hard as score

NO_BIAS = dict(depth_bias=0.0, slope_bias=0.0, normal_offset=0.0)


def _case(ctx, scene, frame=None, light=0, **params):
    frame = frame or reference_frame(scene)
    result = render(ctx, scene, light=light, **params)
    metrics, classes = score(scene, frame, light, result)
    return metrics, classes, result


def test_lone_plane_without_bias_shows_acne_and_nothing_else(ctx):
    scene = builtin("grazing_plane", 320, 240)
    m, _, _ = _case(ctx, scene, **NO_BIAS)
    assert m["acne_rate"] > 0.05
    assert m["aliasing_rate"] == 0.0
    assert m["false_shadow_rate"] == m["acne_rate"]
    # Nothing can shadow a lone plane: the rates over shadowed pixels have no denominator.
    assert m["peter_panning_rate"] is None and m["light_leak_rate"] is None


def test_lone_plane_with_the_default_bias_has_no_acne(ctx):
    m, _, _ = _case(ctx, builtin("grazing_plane", 320, 240))
    assert m["acne_rate"] == 0.0


def test_large_depth_bias_detaches_the_shadow_and_the_gap_grows(ctx):
    """The map holds the cube's back faces (``cull=front``, the usual acne fix), so a
    ground point next to the cube compares against the face it touches: the bias shows
    as a gap of about its own size. (With front faces in the map a solid cube only
    detaches once the bias exceeds its thickness.)"""
    scene = builtin("contact_box", 320, 240)
    frame = reference_frame(scene)
    gaps, rates = [], []
    biases = (0.05, 0.1, 0.2, 0.4)
    for bias in biases:
        m, _, _ = _case(
            ctx,
            scene,
            frame,
            resolution=2048,
            depth_bias=bias,
            slope_bias=0.0,
            normal_offset=0.0,
            cull="front",
        )
        gaps.append(m["peter_panning_gap"])
        rates.append(m["peter_panning_rate"])
        assert m["acne_rate"] == 0.0
    print("peter_panning_gap", gaps, "rate", rates)
    assert rates[0] > 0.01
    assert all(a < b for a, b in zip(gaps, gaps[1:]))
    assert all(a < b for a, b in zip(rates, rates[1:]))
    # The gap is the bias itself, seen along the shadow ray (up to a texel).
    np.testing.assert_allclose(gaps, biases, rtol=0.1)


def test_aliasing_shrinks_as_resolution_grows(ctx):
    """Edge errors shrink with the texels. Since metrics v1.1 part of them may be
    misregistration: the default normal offset (half a texel along the normal) displaces
    the shadow by 0.5 sin(theta) texel, about 0.34 texel here, which at 128 texels is 6.8 px
    and is labelled so (0.39 % of the pixels); both classes are texel-sized edge errors."""
    scene = builtin("contact_box", 320, 240)
    frame = reference_frame(scene)
    rates = []
    for res in (64, 128, 256, 512, 1024):
        m, _, _ = _case(ctx, scene, frame, resolution=res)
        rates.append(m["aliasing_rate"] + m["misregistration_rate"])
        assert m["acne_rate"] < 0.001 and m["light_leak_rate"] < 0.001
    print("aliasing_rate by resolution", rates)
    assert rates[0] > 0.005
    assert all(a > b for a, b in zip(rates, rates[1:]))


def test_a_single_sided_caster_missed_by_the_map_is_a_light_leak(ctx):
    scene = builtin("fence", 320, 240)
    frame = reference_frame(scene)
    missed, _, _ = _case(ctx, scene, frame, cull="front")
    drawn, _, _ = _case(ctx, scene, frame, cull="none")
    print("light_leak_rate cull=front", missed["light_leak_rate"], "none", drawn["light_leak_rate"])
    assert missed["light_leak_rate"] > 0.2
    assert drawn["light_leak_rate"] < 0.002


#: The tuned configuration: a fine map and the default slope-scaled and normal-offset bias.
GOOD = dict(resolution=4096, pcf=1)


@pytest.mark.parametrize("kind", list(CONTACT_LIGHTS))
def test_a_good_configuration_agrees_with_the_reference(ctx, kind, tmp_path):
    scene = dataclasses.replace(builtin("contact_box", 320, 240), lights=(CONTACT_LIGHTS[kind],))
    frame = reference_frame(scene)
    lv = frame.lights[0]
    assert (lv.visibility[lv.receives] == 0).sum() > 1000  # there is a shadow to get right
    params = dict(GOOD, resolution=2048) if kind == "point" else GOOD
    result = render(ctx, scene, **params)
    share = assert_agreement(frame, result, 0.99, tmp_path, f"shadow_map-{kind}")
    print(f"{kind}: agreement {share:.5f}")


def test_depth32f_maps_work_for_every_light_type(ctx):
    scene = builtin("contact_box", 320, 240)
    for kind, light in CONTACT_LIGHTS.items():
        one = dataclasses.replace(scene, lights=(light,))
        share = agreement(
            reference_frame(one), render(ctx, one, resolution=2048, depth_format="depth32f")
        )
        assert share >= 0.99, kind


def test_pcf_reports_fractional_visibility(ctx):
    scene = builtin("contact_box", 160, 120)
    result = render(ctx, scene, resolution=256, pcf=5)
    v = result.visibility
    assert np.any((v > 0.0) & (v < 1.0))
    assert v.min() >= 0.0 and v.max() <= 1.0


def test_wide_pcf_does_not_shadow_its_own_tilted_receiver(ctx):
    """Receiver-plane depth: each PCF tap compares at the receiver's own plane, so a lone
    plane lit at 8 degrees stays fully lit under a 9x9 kernel; comparing every tap at the
    pixel's own depth darkens it (the PCF acne the option exists to remove)."""
    scene = builtin("grazing_plane", 160, 120)
    frame = reference_frame(scene)
    lit = frame.lights[0].receives
    plane = render(ctx, scene, pcf=9, pcf_receiver_plane=True).visibility[lit]
    flat = render(ctx, scene, pcf=9, pcf_receiver_plane=False).visibility[lit]
    print(
        f"mean visibility of a lone plane under 9x9 PCF: receiver plane {plane.mean():.4f}, "
        f"pixel depth {flat.mean():.4f}"
    )
    assert plane.mean() > 0.999
    assert flat.mean() < 0.98


def test_a_plane_lit_head_on_is_lit_everywhere(ctx, tmp_path):
    """A scene with no depth along a directional light (a lone plane lit straight down)
    used to divide by zero in the orthographic fit (near == far)."""
    from shadowproof.scenes import load_scene

    path = tmp_path / "flat.toml"
    path.write_text(
        'name = "flat"\n[camera]\nposition = [0.0, -6.0, 4.0]\n'
        "target = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, 1.0]\nresolution = [128, 96]\n"
        "[[lights]]\n"
        'type = "directional"\ndirection = [0.0, 0.0, -1.0]\n[[objects]]\n'
        'name = "plane"\nmesh = { primitive = "plane", size = [4.0, 4.0] }\n'
    )
    metrics, _, _ = _case(ctx, load_scene(path), **NO_BIAS)
    assert metrics["agreement"] == 1.0 and metrics["scored_pixels"] > 2000
