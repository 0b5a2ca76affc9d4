"""Acne and peter-panning in an outside render, with the bias window that removes them.

The "outside engine" is the project's own ``shadow_map`` (PCF off, every face drawn, one
bias kind at a time), scored as an EXR with ``score``'s route: too little bias is acne,
too much is peter-panning, a bias inside the window is neither. With the renderer's map
known (``--shadow-map resolution=N``), the finding's windows are the ``bias`` verb's for
that map, number for number, and the bias it estimates from the picture's rate is the one
rendered.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from helpers import builtin, reference_frame, render

from shadowproof.harness import cli
from shadowproof.harness.analysis import bias, prescription
from shadowproof.harness.interop import external, prescriptions
from shadowproof.harness.records.images import write_exr
from shadowproof.harness.scoring.light_texels import projection_record
from shadowproof.raster import light_space
from shadowproof.raster.shadow_map import ShadowMap
from shadowproof.scenes import BUILTIN_DIR

#: The scene and its size: a cube on the ground under a low sun, its shadow touching its
#: base (peter-panning), the lit ground and cube faces at several slopes (acne).
SCENE, WIDTH, HEIGHT = "contact_box", 320, 240
#: The renderer's map: fitted to the scene as shadow_map fits it, 1024 texels a side.
RESOLUTION = 1024

#: The bias verb's windows for this map (``shadowproof bias contact_box -t
#: shadow_map:resolution=1024`` at 320x240), pinned to catch a change of the machinery.
CONSTANT_WINDOW = (0.040672, 0.378587)
SLOPE_WINDOW = (0.499823, 10.7474)


@pytest.fixture(scope="module")
def setup():
    scene = builtin(SCENE, WIDTH, HEIGHT)
    frame = reference_frame(scene)
    soup = scene.camera_relative_soup()
    corners = soup.triangles.reshape(-1, 3).astype(np.float64)
    bounds = np.stack([corners.min(axis=0), corners.max(axis=0)])
    fitted = light_space.fit(
        scene.lights[0], soup.caster_triangles, bounds, soup.origin, RESOLUTION
    )
    record = projection_record(fitted, RESOLUTION)
    return scene, frame, record, prescription.map_bias(scene, frame, 0, record)


def _picture(ctx, scene, frame, path, **biases):
    """An EXR visibility of shadow_map with PCF off and only ``biases`` non-zero."""
    params = {"depth_bias": 0.0, "slope_bias": 0.0, "normal_offset": 0.0, **biases}
    result = render(ctx, scene, "shadow_map", resolution=RESOLUTION, pcf=1, **params)
    seen = frame.hit & (result.primitive_id >= 0)
    write_exr(path, np.where(seen, result.visibility, np.nan).astype(np.float32))
    return path


def _scored(ctx, setup, tmp_path, *, known_map=True, **biases):
    """The picture's metrics and its findings by code, scored with the map known or not."""
    scene, frame, record, map_bias = setup
    path = _picture(ctx, scene, frame, tmp_path / "v.exr", **biases)
    footprint = (
        external.Footprint(projections={0: record}, bias={0: map_bias})
        if known_map
        else external.Footprint()
    )
    values, _, result = external.score_image(scene, frame, 0, path, footprint=footprint)
    return values, {f.code: f for f in result.findings}


@pytest.fixture(scope="module")
def verb_windows(setup):
    """The windows the ``bias`` verb computes for the same light and map."""
    scene, frame, _, _ = setup
    params = ShadowMap.resolve_params({"resolution": RESOLUTION})
    kinds = bias.analyse(scene, frame, 0, params)["kinds"]
    return {kind: kinds[kind]["window"] for kind in ("depth_bias", "slope_bias")}


def _windows_of(finding) -> dict:
    e = finding.evidence
    return {
        "depth_bias": [e["constant_bias_window_low"], e["constant_bias_window_high"]],
        "slope_bias": [e["slope_bias_window_low"], e["slope_bias_window_high"]],
    }


@pytest.mark.parametrize(
    "kind, value, estimate, rate",
    [
        ("depth_bias", 0.01, "estimated_constant_bias", 0.2205),
        ("slope_bias", 0.3, "estimated_slope_bias", 0.1984),
    ],
)
def test_too_little_bias_is_acne_with_the_bias_verbs_window(
    ctx, setup, verb_windows, tmp_path, kind, value, estimate, rate
):
    """22 % (20 %) acne at a constant bias of 0.01 (a slope-scaled bias of 0.3): the
    finding names the bias verb's windows and estimates the bias rendered within 2 %.

    The tolerance: the predicted and the measured acne rate agree within 0.02 % of the
    lit pixels here (22.049 % measured, 22.064 % predicted at 0.01; docs/bias.md finds
    0.2 % at worst), and the acne curve falls some 28 % of ``|L|`` per 0.01 of constant
    bias around the value, so the estimate is off by under 0.1 % of it; 2 % leaves room
    for the raster's interpolated positions on other drivers.
    """
    values, found = _scored(ctx, setup, tmp_path, **{kind: value})
    assert set(found) == {"acne"}
    finding = found["acne"]
    assert values["acne_rate"] == pytest.approx(rate, abs=0.005)
    assert finding.evidence["acne_rate"] == values["acne_rate"]
    assert finding.evidence["acne_pixels"] == values["acne_pixels"]
    assert _windows_of(finding) == verb_windows
    assert verb_windows["depth_bias"] == pytest.approx(list(CONSTANT_WINDOW), rel=1e-3)
    assert verb_windows["slope_bias"] == pytest.approx(list(SLOPE_WINDOW), rel=1e-3)
    assert finding.evidence[estimate] == pytest.approx(value, rel=0.02)
    assert finding.evidence["estimated_constant_bias"] < CONSTANT_WINDOW[0]
    assert finding.evidence["shadow_map_resolution"] == RESOLUTION
    assert f"the constant window starts at {CONSTANT_WINDOW[0]:.3g}" in finding.summary
    assert f"constant bias in [{CONSTANT_WINDOW[0]:.3g}, {CONSTANT_WINDOW[1]:.3g}]" in finding.knob
    assert f"slope-scaled bias in [{SLOPE_WINDOW[0]:.3g}, {SLOPE_WINDOW[1]:.3g}]" in finding.knob


def test_too_much_bias_is_peter_panning_with_how_far_it_is_from_the_window(
    ctx, setup, verb_windows, tmp_path
):
    """A constant bias of 1.0, past the window's end (0.379): 4.2 % of the shadow near the
    cube's base comes loose, and the finding estimates the bias rendered within 5 %.

    The tolerance: the raster loses 0.2 % of ``|D|`` less than predicted (4.19 % measured,
    4.39 % predicted: where the shadow starts at the contact, the raster's interpolated
    positions differ from the reference's hit points), and the peter-panning curve rises
    some 8.5 % of ``|D|`` per unit of bias here, so the estimate sits about 0.02 low (0.979).
    """
    values, found = _scored(ctx, setup, tmp_path, depth_bias=1.0)
    assert set(found) == {"peter_panning"}
    finding = found["peter_panning"]
    assert values["peter_panning_rate"] == pytest.approx(0.0419, abs=0.005)
    assert finding.evidence["peter_panning_pixels"] >= prescriptions.MIN_BIAS_CLASS_PIXELS
    assert _windows_of(finding) == verb_windows
    estimated = finding.evidence["estimated_constant_bias"]
    assert estimated == pytest.approx(1.0, rel=0.05)
    assert estimated > CONSTANT_WINDOW[1]
    assert f"the constant window ends at {CONSTANT_WINDOW[1]:.3g}" in finding.summary


@pytest.mark.parametrize("kind, value", [("depth_bias", 0.2), ("slope_bias", 2.0)])
def test_a_bias_inside_the_window_is_neither(ctx, setup, tmp_path, kind, value):
    """Inside the window, the measured rates keep to the verb's 0.1 % and no bias finding
    is raised."""
    values, found = _scored(ctx, setup, tmp_path, **{kind: value})
    assert not {"acne", "peter_panning"} & set(found)
    assert values["acne_rate"] <= bias.DEFAULT_MAX_RATE
    assert values["peter_panning_rate"] <= bias.DEFAULT_MAX_RATE


def test_without_the_map_the_knob_says_how_to_get_the_window(ctx, setup, tmp_path):
    _, found = _scored(ctx, setup, tmp_path, known_map=False, depth_bias=0.01)
    finding = found["acne"]
    assert "raise the slope-scaled bias" in finding.knob
    assert "--shadow-map resolution=N,fit=scene" in finding.knob
    assert "estimated_constant_bias" not in finding.evidence


def test_the_prescription_reaches_score_output_and_results_json(ctx, setup, tmp_path, capsys):
    """``score --shadow-map resolution=1024`` builds the windows itself: the warning line
    and the case's finding carry them."""
    scene, frame, _, _ = setup
    text = (BUILTIN_DIR / f"{SCENE}.toml").read_text()
    scene_file = tmp_path / f"{SCENE}.toml"
    scene_file.write_text(
        re.sub(r"(?m)^resolution = \[\d+, \d+\]", f"resolution = [{WIDTH}, {HEIGHT}]", text)
    )
    picture = _picture(ctx, scene, frame, tmp_path / "acne.exr", depth_bias=0.01)
    run = tmp_path / "run"
    argv = ["score", "--scene", str(scene_file), "--visibility", str(picture)]
    argv += ["--shadow-map", f"resolution={RESOLUTION}", "--allow-outside-paths", "-o", str(run)]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "warning: acne: " in out and "the constant window starts at 0.0407" in out
    (case,) = json.loads((run / "results.json").read_text())["cases"]
    (finding,) = [f for f in case["diagnostics"]["findings"] if f["code"] == "acne"]
    assert finding["evidence"]["estimated_constant_bias"] == pytest.approx(0.01, rel=0.02)
    assert finding["evidence"]["constant_bias_window_low"] == pytest.approx(
        CONSTANT_WINDOW[0], rel=1e-3
    )


# --------------------------------------------------------------- synthetic, one rule each


def _map_bias(lit_thresholds, shadow_thresholds, lit_total=None, shadow_total=None):
    """A MapBias over given per-pixel thresholds (slope and normal terms 1)."""
    lit_t, shadow_t = np.asarray(lit_thresholds, float), np.asarray(shadow_thresholds, float)
    n = len(lit_t) + len(shadow_t)
    gaps = bias.Gaps(
        gap=np.concatenate([lit_t, shadow_t]),
        slope_term=np.ones(n),
        normal_term=np.ones(n),
        lit=np.r_[np.ones(len(lit_t), bool), np.zeros(len(shadow_t), bool)],
        contact=np.ones(n, bool),
        lit_total=lit_total or len(lit_t),
        shadow_total=shadow_total or len(shadow_t),
        edge_pixels=0,
        texel_world=1.0,
    )
    windows = {kind: bias.window(gaps, kind) for kind in prescription.PRESCRIBED_KINDS}
    return prescription.MapBias(0, 64, "none", bias.DEFAULT_MAX_RATE, 10.0, 1.0, windows, gaps)


def test_the_estimate_inverts_the_predicted_rate_curve():
    """At the estimated bias the predicted rate is the rate given (the curves of
    test_bias's four-pixel maps)."""
    m = _map_bias([0.1, 0.2, 0.3, 0.4], [0.5, 0.6, 0.7, 0.8])
    assert m.equivalent("depth_bias", "acne", 0.5) == pytest.approx(0.2)
    assert m.predicted_rate("depth_bias", "acne", 0.2) == 0.5
    assert m.equivalent("depth_bias", "peter_panning", 0.5) == pytest.approx(0.6)
    assert m.predicted_rate("depth_bias", "peter_panning", 0.6) == 0.5
    # a quarter between two pixels' ranks: a quarter between their thresholds
    assert m.equivalent("depth_bias", "acne", 0.5625) == pytest.approx(0.175)


def test_no_estimate_where_no_bias_gives_the_rate():
    """More acne than no bias gives (two of four lit pixels have gaps under 0: no bias of
    at least 0 shadows them), and more peter-panning than any bias loses, have no
    equivalent bias; the acne no bias gives is that of a bias of 0."""
    m = _map_bias([-0.2, -0.1, 0.3, 0.4], [0.5, 0.6], shadow_total=4)
    assert m.equivalent("depth_bias", "acne", 0.25) == pytest.approx(0.3)
    assert m.equivalent("depth_bias", "acne", 0.5) == 0.0
    assert m.equivalent("depth_bias", "acne", 0.75) is None
    assert m.equivalent("depth_bias", "peter_panning", 0.75) is None


def _values(error_class, pixels, rate, errors, aliasing=0, cut_off=0):
    return {
        f"{error_class}_pixels": pixels,
        f"{error_class}_rate": rate,
        "error_pixels": errors,
        "aliasing_pixels": aliasing,
        "cut_off_pixels": cut_off,
    }


@pytest.mark.parametrize("error_class", ["acne", "peter_panning"])
def test_no_bias_finding_without_enough_evidence(error_class):
    """Each threshold alone keeps a finding back: too few pixels, too low a rate, too small
    a share of the errors away from edges (aliasing does not count against it)."""
    enough = prescriptions.MIN_BIAS_CLASS_PIXELS
    rate = prescriptions.MIN_BIAS_CLASS_RATE
    found = prescriptions.bias_findings(_values(error_class, enough, rate, 10 * enough, 9 * enough))
    assert [f.code for f in found] == [error_class]
    assert not prescriptions.bias_findings(_values(error_class, enough - 1, rate, enough))
    assert not prescriptions.bias_findings(_values(error_class, enough, 0.99 * rate, enough))
    assert not prescriptions.bias_findings(_values(error_class, enough, rate, 3 * enough))


def test_peter_panning_of_a_cut_off_shadow_is_not_counted():
    """False light cut off at a straight border is the frustum's (frustum_cut_off), not the
    bias's: it does not count towards the peter-panning finding."""
    values = _values("peter_panning", 600, 0.2, 600, cut_off=560)
    assert not prescriptions.bias_findings(values)
    assert prescriptions.bias_findings({**values, "cut_off_pixels": 0})
