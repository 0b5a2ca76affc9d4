"""``shadowproof bias``: the bias window predicted from the geometry, against analytic planes
and against the real shadow_map swept over the same values."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import builtin, reference_frame

from shadowproof.harness import cli
from shadowproof.harness.analysis import bias, bias_sweep
from shadowproof.harness.cli import bias as cli_bias
from shadowproof.harness.scoring.scorers import score_hard as score
from shadowproof.raster import light_space
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.raster.shadow_map import ShadowMap


def _gaps(lit_thresholds, shadow_thresholds, lit_total=None, shadow_total=None):
    lit_t, shadow_t = np.asarray(lit_thresholds, float), np.asarray(shadow_thresholds, float)
    n = len(lit_t) + len(shadow_t)
    return bias.Gaps(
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


def test_window_edges_are_single_pixel_thresholds():
    gaps = _gaps(lit_thresholds=[0.1, 0.2, 0.3], shadow_thresholds=[0.9, 0.5, 0.7])
    w = bias.window(gaps, "depth_bias", max_rate=0.0)
    assert (w.low, w.high, w.unsatisfiable) == (0.3, 0.5, 0)
    # one lit pixel in three may show acne at a third: the edge moves to the next pixel
    assert bias.window(gaps, "depth_bias", max_rate=0.34).low == 0.2


def test_an_empty_window_counts_the_pixels_no_bias_satisfies():
    gaps = _gaps(lit_thresholds=[0.1, 0.6, 0.7], shadow_thresholds=[0.5, 0.65, 0.9])
    w = bias.window(gaps, "depth_bias", max_rate=0.0)
    assert w.empty and w.acne_edge == 0.7 and w.lost_edge == 0.5
    # every bias leaves two wrong: below 0.5 the 0.6 and 0.7 lit pixels, from 0.6 to 0.7
    # the 0.7 lit pixel and the 0.5 shadow pixel, from 0.7 the 0.5 and 0.65 shadow pixels
    assert w.unsatisfiable == 2


def test_predicted_rates_are_shares_of_L_and_D():
    gaps = _gaps([0.1, 0.2, 0.3, -np.inf], [0.15, 0.25], lit_total=8, shadow_total=4)
    r = bias.rates(gaps, "depth_bias", [0.0, 0.2, 1.0])
    assert r["acne_rate"] == [3 / 8, 1 / 8, 0.0]
    assert r["peter_panning_rate"] == [0.0, 1 / 4, 2 / 4]


def _plane_gradient(scene, resolution):
    """The light-space depth slope of a lone plane: |dz/dx| + |dz/dy| per texel."""
    soup = scene.camera_relative_soup()
    tri = soup.triangles.reshape(-1, 3).astype(np.float64)
    bounds = np.stack([tri.min(axis=0), tri.max(axis=0)])
    proj = light_space.fit(scene.lights[0], soup.caster_triangles, bounds, soup.origin, resolution)
    n_view = proj.views[0][:3, :3] @ soup.normals[0].astype(np.float64)
    return (abs(n_view[0]) + abs(n_view[1])) / abs(n_view[2]) * proj.texel_world


@pytest.mark.parametrize("name", ["grazing_plane", "bias_plane_60"])
def test_acne_threshold_of_a_plane_is_half_a_texel_of_its_depth_slope(name):
    """A plane's depth is linear across a texel, so the largest gap between a point and its
    texel's centre is half the texel's depth change along each axis, summed."""
    scene = builtin(name, 240, 180)
    analytic = 0.5 * _plane_gradient(scene, 512)
    gaps = bias.gaps_for(scene, reference_frame(scene), 0, resolution=512)
    w = bias.window(gaps, "depth_bias")
    assert gaps.shadow_total == 0 and w.high == np.inf
    assert 0.95 * analytic <= w.low <= analytic * (1 + 1e-6)


def _measured(ctx, scene, frame, params, kind, values):
    gpu_scene = GPUScene(ctx, scene)
    try:
        out = []
        for v in values:
            p = ShadowMap.resolve_params({**params, **bias_sweep.SWEEP_ZEROES, kind: float(v)})
            metrics, _ = score(scene, frame, 0, ShadowMap().render(ctx, gpu_scene, 0, p, 1))
            out.append(metrics)
        return out
    finally:
        gpu_scene.release()


@pytest.mark.parametrize(
    "name, cull, kind, rate",
    [
        ("grazing_plane", "none", "depth_bias", "acne_rate"),
        ("bias_plane_60", "none", "slope_bias", "acne_rate"),
        ("contact_box", "back", "depth_bias", "peter_panning_rate"),
        ("contact_box", "back", "depth_bias", "acne_rate"),
    ],
)
def test_predicted_curve_is_what_the_real_shadow_map_measures(ctx, name, cull, kind, rate):
    scene = builtin(name, 240, 180)
    frame = reference_frame(scene)
    params = {"resolution": 512, "cull": cull, "pcf": 1}
    record = bias.analyse(scene, frame, 0, ShadowMap.resolve_params(params), steps=10)
    entry = record["kinds"][kind]
    measured = [m[rate] or 0.0 for m in _measured(ctx, scene, frame, params, kind, entry["values"])]
    np.testing.assert_allclose(measured, entry["predicted"][rate], atol=2e-3)
    assert max(measured) > 0.005  # the sweep crosses the edge: the check can fail


def test_the_sweep_scorers_rates_are_score_hards(ctx):
    """The verify sweep's rates (reference-side work done once, registration only where
    an error lies beyond the edge tolerance) against the full scorer's, on a sweep that
    meets every path: no error beyond the tolerance, errors the registration leaves
    alone, errors it calls misregistration (the normal offset moves the shadow), and
    renders whose masks repeat (every kind's 0)."""
    scene = builtin("contact_box", 240, 180)
    frame = reference_frame(scene)
    params = ShadowMap.resolve_params({"resolution": 512, "cull": "back", "pcf": 1})
    sweeps = {"depth_bias": [0.0, 0.05, 0.3, 0.6], "normal_offset": [0.0, 2.0, 6.0]}
    scorer = bias_sweep.SweepScorer(scene, frame, 0)
    gpu_scene = GPUScene(ctx, scene)
    misregistered = []
    try:
        for kind, values in sweeps.items():
            for v in values:
                p = ShadowMap.resolve_params({**params, **bias_sweep.SWEEP_ZEROES, kind: v})
                result = ShadowMap().render(ctx, gpu_scene, 0, p, 0)
                metrics, _ = score(scene, frame, 0, result)
                expected = tuple(metrics[name] for name in bias_sweep.MEASURED_RATES)
                assert scorer.rates(result) == expected, (kind, v)
                misregistered.append(metrics["misregistration_pixels"] > 0)
    finally:
        gpu_scene.release()
    assert any(misregistered) and not all(misregistered)


def test_normal_offset_rates_traced_once_a_texel_are_those_traced_per_value():
    """Each texel traced once for every value (:func:`bias.traced_normal_offset_rates`)
    against every pixel's texel traced afresh at each value, as the analysis did before."""
    scene = builtin("spot_light", 240, 180)
    frame = reference_frame(scene)
    space = bias.LightSpace(scene, frame, 0, resolution=256, cull="none")
    gaps = bias.gaps_for(scene, frame, 0, resolution=256, space=space)
    values = [0.0, 0.5, 1.0, 3.0]
    lt, st = max(gaps.lit_total, 1), max(gaps.shadow_total, 1)
    per_value = []
    for k in values:
        points = space.p + space.n * (k * space.texel)[:, None]
        z, tc, faces = space._project(points)
        texels = space.texel_keys(tc, faces)
        z_map = np.array([space.texel_depth(texels[i : i + 1])[0] for i in range(0, len(z), 97)])
        np.testing.assert_array_equal(space.stored_depth(texels)[::97], z_map)
        acne, pp, leak = bias._rates_from_gaps(gaps, space.gap(k)[space.away])
        per_value.append((acne / lt, pp / st, leak / st))
    traced = bias.traced_normal_offset_rates(space, gaps, values)
    names = ("acne_rate", "peter_panning_rate", "light_leak_rate")
    assert list(zip(*(traced[n] for n in names))) == per_value


@pytest.mark.parametrize("kind", ["orthographic", "perspective", "other"])
def test_clip_uv_is_the_matrix_products(kind):
    """A shadow map's projection has one non-zero entry in clip x, y and w: the product
    alone is the matrix product's bits; another projection gets the matrix product."""
    rng = np.random.default_rng(7)
    view_pos = np.c_[rng.normal(size=(1000, 2)), -rng.uniform(0.5, 20.0, 1000), np.ones(1000)]
    projection = {
        "orthographic": light_space.orthographic(3.7, 0.1, 25.0),
        "perspective": light_space.perspective(71.0, 1.0, 0.1, 25.0),
        "other": light_space.perspective(71.0, 1.0, 0.1, 25.0) + 0.01,
    }[kind]
    clip = view_pos @ projection.T
    expected = (clip[:, :2] / clip[:, 3:4]) * 0.5 + 0.5
    np.testing.assert_array_equal(bias._clip_uv(view_pos, projection), expected)


def test_no_constant_bias_works_on_a_thin_caster_by_a_steep_wall_but_slope_bias_does():
    scene = builtin("bias_thin_caster", 320, 240)
    record = bias.analyse(
        scene, reference_frame(scene), 0, ShadowMap.resolve_params({"resolution": 1024})
    )
    depth, slope = record["kinds"]["depth_bias"], record["kinds"]["slope_bias"]
    assert depth["window"] is None and depth["unsatisfiable_pixels"] > 0
    low, high = slope["window"]
    assert 0 < low < high and slope["unsatisfiable_pixels"] == 0


def test_bias_command_writes_the_window_and_its_page(tmp_path, capsys):
    out = tmp_path / "bias"
    assert (
        cli.main(["bias", "grazing_plane", "-t", "shadow_map:resolution=256", "-o", str(out)]) == 0
    )
    printed = capsys.readouterr().out
    assert "grazing_plane light 0" in printed and "depth_bias" in printed
    doc = json.loads((out / "bias.json").read_text())
    assert doc["kind"] == "bias" and doc["lights"][0]["kinds"]["depth_bias"]["window"][0] > 0
    assert (out / "bias.html").is_file() and (out / "bias" / "0.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "argv, match",
    [
        (["-t", "vsm"], "computed for shadow_map"),
        (["-t", "shadow_map:resolution=256|512"], "one configuration"),
        (["--max-rate", "2"], "--max-rate: 2.0: expected a share"),
        (["--steps", "1"], "--steps: 1: expected 2 to 200"),
    ],
)
def test_bias_refuses_what_it_cannot_analyse(tmp_path, capsys, argv, match):
    assert cli.main(["bias", "grazing_plane", *argv, "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err
    assert not (tmp_path / "o").exists()


def test_the_bias_verb_default_rate_is_the_analysis_default():
    assert cli_bias.Bias.DEFAULT_MAX_RATE == bias.DEFAULT_MAX_RATE


def test_the_bias_page_says_what_a_one_value_normal_offset_window_means(tmp_path):
    """Issue 26: the page showed ``0.9457 .. 0.9457`` without saying why. A sampled window
    of a single value says it is narrower than the sweep's step; a wider one says its edges
    are known to one step; an exact window says nothing."""
    from shadowproof.reports import bias as bias_page

    out = tmp_path / "bias"
    assert (
        cli.main(["bias", "grazing_plane", "-t", "shadow_map:resolution=256", "-o", str(out)]) == 0
    )
    doc = json.loads((out / "bias.json").read_text())
    kinds = doc["lights"][0]["kinds"]
    assert bias_page.window_note(kinds["depth_bias"]) == ""  # exact
    offset = kinds["normal_offset"]
    values = offset["values"]
    step = values[1] - values[0]
    offset["window"] = [values[5], values[5]]
    note = bias_page.window_note(offset)
    assert note.startswith("a single value of the sweep") and f"{step:.4g}" in note
    offset["window"] = [values[3], values[6]]
    assert bias_page.window_note(offset) == f"sampled every {step:.4g} {offset['unit']}: " + (
        "each edge is known to one step"
    )
    offset["window"] = [values[5], values[5]]
    page = bias_page.write_bias_report(doc, tmp_path / "again")
    assert "narrower than its step" in page.read_text()
