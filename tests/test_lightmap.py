"""The lightmap technique (issue 16, part 2): visibility baked into an xatlas atlas, the
reference oracle that bakes it, and ``uv_seam_error_rate``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import (
    CONTACT_LIGHTS,
    assert_agreement,
    builtin,
    cube_scene_toml,
    reference_frame,
    render,
)

from shadowproof.harness.run.oracle import ReferenceOracle
from shadowproof.harness.scoring.error_classes import ErrorClass
from shadowproof.harness.scoring.scorers import score_hard
from shadowproof.harness.scoring.seams import seam_band, seam_pixels, uv_seam_metrics
from shadowproof.harness.scoring.soft import score_case as score_soft
from shadowproof.raster import lightmap
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.raster.technique import TechniqueError


def _error(scene, frame, result) -> tuple[float, float | None]:
    """``1 - agreement`` and ``uv_seam_error_rate`` of a hard-shadow result."""
    values, _ = score_hard(scene, frame, 0, result)
    return 1.0 - values["agreement"], values["uv_seam_error_rate"]


# --- the atlas -----------------------------------------------------------------------------


def test_welding_a_cube_soup_gives_eight_vertices_in_triangle_order():
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float32)
    faces = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    vertices, welded = lightmap.weld(corners[faces])
    assert vertices.shape == (8, 3)
    np.testing.assert_array_equal(vertices[welded], corners[faces])


def test_the_atlas_keeps_every_triangle_on_a_chart_and_inside_the_unit_square(ctx):
    scene = builtin("box_stack", 32, 24)
    soup = scene.camera_relative_soup()
    atlas = lightmap.unwrap(soup, 8.0, 2)
    assert atlas.uv.shape == (len(soup.triangles), 3, 2)
    assert np.all(atlas.chart >= 0) and atlas.charts == len(np.unique(atlas.chart))
    assert atlas.uv.min() >= 0.0 and atlas.uv.max() <= 1.0
    # Welded meshes give charts of many triangles (a box face is one chart, not two).
    assert atlas.charts < len(soup.triangles) / 1.5
    # texels_per_unit: the atlas area grows with the square of the density.
    denser = lightmap.unwrap(soup, 16.0, 2)
    ratio = np.prod(denser.size) / np.prod(atlas.size)
    print("atlas sizes", atlas.size, denser.size, "charts", atlas.charts)
    assert 3.0 < ratio < 5.0


def test_dilation_fills_one_ring_per_pass_with_the_neighbours_mean():
    values = np.zeros((5, 5))
    covered = np.zeros((5, 5), bool)
    values[2, 1], values[2, 3] = 1.0, 0.5
    covered[2, 1] = covered[2, 3] = True
    once, filled = lightmap.dilate(values, covered, 1)
    assert filled.sum() == 15  # the 3 x 3 blocks around both: rows 1..3, columns 0..4
    assert once[2, 2] == pytest.approx(0.75)  # both neighbours
    assert once[1, 0] == 1.0 and once[3, 4] == 0.5
    _, all_filled = lightmap.dilate(values, covered, 3)
    assert all_filled.all()
    _, none = lightmap.dilate(values, covered, 0)
    assert none.sum() == 2


# --- the oracle ----------------------------------------------------------------------------


def test_the_oracle_sees_what_the_reference_sees_at_its_own_hit_points():
    scene = builtin("box_stack", 96, 72)
    frame = reference_frame(scene)
    hit = frame.hit
    points = frame.position[hit] - scene.camera_relative_soup().origin
    visibility = ReferenceOracle(scene).hard(
        0, points, frame.normal[hit].astype(np.float64), frame.primitive_id[hit]
    )
    expected = frame.lights[0].visibility[hit]
    same = float(np.mean(visibility == expected))
    print(f"oracle against reference: {same:.6f} of {hit.sum()} points agree")
    assert same >= 0.9995
    assert set(np.unique(visibility)) == {0.0, 1.0}


def test_the_oracle_area_estimate_agrees_with_the_soft_reference():
    scene = builtin("soft_contact", 64, 48)
    frame = reference_frame(scene)
    lv = frame.lights[0]
    hit = frame.hit
    points = frame.position[hit] - scene.camera_relative_soup().origin
    estimate = ReferenceOracle(scene).area(
        0, points, frame.normal[hit].astype(np.float64), frame.primitive_id[hit], samples=64
    )
    mae = float(np.mean(np.abs(estimate - lv.visibility[hit])))
    print(f"oracle area estimate, 64 samples: mean |error| {mae:.4f}")
    assert 0.0 <= estimate.min() and estimate.max() <= 1.0
    assert mae < 0.01


# --- the technique -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", list(CONTACT_LIGHTS))
def test_lightmap_agrees_with_the_reference_for_every_light_type(ctx, kind, tmp_path):
    scene = dataclasses.replace(builtin("contact_box", 160, 120), lights=(CONTACT_LIGHTS[kind],))
    frame = reference_frame(scene)
    share = assert_agreement(
        frame,
        render(ctx, scene, "lightmap", texels_per_unit=16.0),
        0.99,
        tmp_path,
        f"lightmap-{kind}",
    )
    print(f"lightmap {kind}: agreement {share:.5f}")


def test_a_baked_area_light_is_a_soft_shadow(ctx):
    scene = builtin("soft_contact", 96, 72)
    frame = reference_frame(scene)
    result = render(ctx, scene, "lightmap", texels_per_unit=16.0)
    values, _ = score_soft(scene, frame, 0, result)
    hard = render(ctx, scene, "lightmap", texels_per_unit=16.0, bake="shadow_map")
    hard_values, _ = score_soft(scene, frame, 0, hard)
    print(
        "visibility_mae raytrace",
        values["visibility_mae"],
        "shadow_map (centre)",
        hard_values["visibility_mae"],
        "penumbra_mae",
        values["penumbra_mae"],
        hard_values["penumbra_mae"],
    )
    fractional = np.count_nonzero((result.visibility > 0.05) & (result.visibility < 0.95))
    assert fractional > 100
    assert values["penumbra_mae"] < 0.5 * hard_values["penumbra_mae"]


@pytest.mark.parametrize("name", ["box_stack", "mesh_on_plane"])
def test_error_falls_as_the_texel_density_rises(ctx, name):
    scene = builtin(name, 160, 120)
    frame = reference_frame(scene)
    errors = [
        _error(scene, frame, render(ctx, scene, "lightmap", texels_per_unit=t))[0]
        for t in (4.0, 8.0, 16.0, 32.0)
    ]
    print(name, "1 - agreement at 4, 8, 16, 32 texels per unit:", errors)
    assert all(b < a for a, b in zip(errors, errors[1:]))
    assert errors[-1] < 0.3 * errors[0]


def test_bilinear_filtering_beats_nearest_at_the_same_density(ctx):
    scene = builtin("mesh_on_plane", 160, 120)
    frame = reference_frame(scene)
    for t in (8.0, 16.0):
        nearest = _error(
            scene, frame, render(ctx, scene, "lightmap", texels_per_unit=t, filter="nearest")
        )[0]
        bilinear = _error(scene, frame, render(ctx, scene, "lightmap", texels_per_unit=t))[0]
        print(f"texels_per_unit {t}: 1 - agreement nearest {nearest:.5f}, bilinear {bilinear:.5f}")
        assert bilinear < 0.8 * nearest


def test_without_dilation_the_seams_bleed_and_the_default_removes_it(ctx):
    scene = builtin("mesh_on_plane", 160, 120)
    frame = reference_frame(scene)
    default = _error(scene, frame, render(ctx, scene, "lightmap", texels_per_unit=16.0))
    bare = _error(scene, frame, render(ctx, scene, "lightmap", texels_per_unit=16.0, dilate=0))
    print("(1 - agreement, uv_seam_error_rate): default", default, "dilate=0", bare)
    assert bare[1] > 1.4 * default[1]
    assert bare[0] > default[0]


def test_supersampling_changes_the_bake(ctx):
    scene = builtin("mesh_on_plane", 96, 72)
    one = render(ctx, scene, "lightmap", texels_per_unit=8.0, supersample=1)
    four = render(ctx, scene, "lightmap", texels_per_unit=8.0, supersample=4)
    assert four.diagnostics["bake_points"] > 12 * one.diagnostics["bake_points"]
    fractional = [
        np.count_nonzero((r.visibility > 0.05) & (r.visibility < 0.95)) for r in (one, four)
    ]
    print(
        "bake points",
        one.diagnostics["bake_points"],
        four.diagnostics["bake_points"],
        "fractional pixels",
        fractional,
    )
    assert fractional[1] > fractional[0]


def test_a_shadow_map_bake_agrees_with_the_ray_traced_one(ctx):
    scene = builtin("box_stack", 160, 120)
    frame = reference_frame(scene)
    traced = render(ctx, scene, "lightmap", texels_per_unit=16.0)
    mapped = render(ctx, scene, "lightmap", texels_per_unit=16.0, bake="shadow_map")
    same = float(np.mean((traced.visibility >= 0.5) == (mapped.visibility >= 0.5)))
    errors = _error(scene, frame, traced)[0], _error(scene, frame, mapped)[0]
    print(f"bakes agree on {same:.5f} of pixels; 1 - agreement {errors}")
    assert same > 0.995 and errors[1] < 0.01


def test_timing_keeps_the_bake_apart_from_the_frame(ctx):
    scene = builtin("contact_box", 64, 48)
    result = render(ctx, scene, "lightmap", texels_per_unit=4.0, repetitions=3)
    timing = result.timing
    assert timing["repetitions"] == 3
    for key in ("bake_ms", "unwrap_ms", "technique_gpu_ms", "technique_cpu_ms"):
        assert timing[key] >= 0.0, key
    assert result.diagnostics["bake_points"] > 0
    assert result.chart_id.shape == result.primitive_id.shape
    np.testing.assert_array_equal(result.chart_id < 0, result.primitive_id < 0)
    assert np.isfinite(result.texel_footprint_px).all()


def test_raytrace_without_an_oracle_names_the_fix(ctx):
    scene = builtin("contact_box", 32, 24)
    bare = GPUScene(ctx, scene)
    try:
        with pytest.raises(
            TechniqueError,
            match=r"bake: raytrace needs a visibility oracle.*"
            r"ReferenceOracle.*bake=shadow_map",
        ):
            render(ctx, scene, "lightmap", gpu_scene=bare)
        result = render(
            ctx, scene, "lightmap", gpu_scene=bare, bake="shadow_map", texels_per_unit=4.0
        )
        assert result.visibility.shape == (24, 32)
    finally:
        bare.release()


@pytest.mark.parametrize(
    "params, message",
    [
        ({"bake": "photon"}, "parameter bake: 'photon' is not one of raytrace, shadow_map"),
        ({"filter": "trilinear"}, "parameter filter: 'trilinear' is not one of nearest, bilinear"),
        ({"texels_per_unit": 0.0}, "parameter texels_per_unit: 0.0 is below the minimum 0.25"),
        ({"texels_per_unit": 5000.0}, "parameter texels_per_unit: 5000.0 is above the maximum"),
        ({"supersample": 0}, "parameter supersample: 0 is below the minimum 1"),
        ({"padding": -1}, "parameter padding: -1 is below the minimum 0"),
        ({"dilate": 65}, "parameter dilate: 65 is above the maximum 64"),
        ({"area_samples": 0}, "parameter area_samples: 0 is below the minimum 1"),
    ],
)
def test_bad_parameters_are_one_line_errors(params, message):
    with pytest.raises(TechniqueError, match=f"technique lightmap: {message}"):
        lightmap.Lightmap.resolve_params(params)


def test_a_bake_beyond_the_point_budget_is_refused_before_unwrapping(ctx):
    scene = builtin("contact_box", 32, 24)
    with pytest.raises(
        TechniqueError,
        match=r"texels_per_unit=1024, supersample=16: about .* "
        r"bake points on this scene; at most 16777216",
    ):
        render(ctx, scene, "lightmap", texels_per_unit=1024.0, supersample=16)


# --- uv_seam_error_rate ----------------------------------------------------------------------


def test_seam_pixels_are_those_beside_another_chart():
    chart = np.full((4, 6), -1)
    chart[:, 1:3] = 0
    chart[:, 3:5] = 1
    seams = seam_pixels(chart)
    expected = np.zeros((4, 6), bool)
    expected[:, 2:4] = True  # the columns either side of the 0|1 border; -1 is no chart
    np.testing.assert_array_equal(seams, expected)
    band = seam_band(np.repeat(chart, 2, axis=1).repeat(2, axis=0))
    # The border lies between columns 5 and 6 of 12; centres within 2 px of it are those at
    # 0.5 and 1.5 px: columns 4..7, the same band a cascade seam gets (partitions.py).
    assert band.sum() == 8 * 4
    np.testing.assert_array_equal(band.any(axis=0), [False] * 4 + [True] * 4 + [False] * 4)


def test_the_seam_rate_counts_errors_in_the_band_over_scored_pixels_there():
    chart = np.zeros((8, 16), int)
    chart[:, 8:] = 1  # a border between columns 7 and 8: the band is columns 6..9
    classes = np.full((8, 16), ErrorClass.CORRECT_LIT, np.uint8)
    classes[:, 0] = ErrorClass.ACNE  # far from the seam: not counted
    classes[0, 6] = ErrorClass.ALIASING  # in the band: an error
    classes[1, 9] = ErrorClass.LIGHT_LEAK  # in the band: an error
    classes[2, 7] = ErrorClass.NOT_SCORED  # in the band, not scored
    classes[3, 5] = ErrorClass.MISREGISTRATION  # 2.5 px from the border: outside the band
    values = uv_seam_metrics(chart, classes)
    assert values["uv_seam_pixels"] == 4 * 8 - 1
    assert values["uv_seam_error_rate"] == pytest.approx(2 / 31)
    classes[3, 6] = ErrorClass.MISREGISTRATION  # in the band: a wrong pixel like any other
    assert uv_seam_metrics(chart, classes)["uv_seam_error_rate"] == pytest.approx(3 / 31)
    assert uv_seam_metrics(np.zeros((4, 4), int), classes[:4, :4]) == {
        "uv_seam_error_rate": None,
        "uv_seam_pixels": 0,
    }


def test_only_atlas_techniques_get_the_seam_metric(ctx):
    scene = builtin("contact_box", 64, 48)
    frame = reference_frame(scene)
    values, _ = score_hard(scene, frame, 0, render(ctx, scene, "shadow_map", resolution=256))
    assert "uv_seam_error_rate" not in values
    values, _ = score_hard(scene, frame, 0, render(ctx, scene, "lightmap", texels_per_unit=8.0))
    assert values["uv_seam_pixels"] > 0 and 0.0 <= values["uv_seam_error_rate"] <= 1.0


def test_pareto_can_use_the_bake_time_as_cost():
    from shadowproof.harness.compare import pareto

    def case(id_, technique, agreement, timing):
        return {
            "id": id_,
            "scene": "s",
            "light": 0,
            "effect": "hard_shadows",
            "technique": technique,
            "params": {},
            "metrics": {"agreement": agreement},
            "timing": timing,
        }

    results = {
        "cases": [
            case("coarse", "lightmap", 0.99, {"technique_gpu_ms": 1.0, "bake_ms": 50.0}),
            case("fine", "lightmap", 0.999, {"technique_gpu_ms": 1.0, "bake_ms": 900.0}),
            case("map", "shadow_map", 0.998, {"technique_gpu_ms": 30.0}),
        ]
    }
    per_frame = pareto.pareto_fronts(results)[0]
    assert [p.case_id for p in per_frame.front] == ["fine"]
    baked = pareto.pareto_fronts(results, time="bake_ms")[0]
    assert [p.case_id for p in baked.front] == ["coarse", "fine"]
    assert [p.gpu_ms for p in baked.front] == [50.0, 900.0]
    assert baked.skipped == ("map",)
    assert "against timing.bake_ms" in pareto.format_fronts([baked])


#: The contact cube (helpers.cube_scene_toml) under a sun that swings over three frames.
MOVING_SUN = (
    cube_scene_toml("lm_moving_sun")
    + """
[animation]
frames = 3
[[animation.lights]]
light = 0
frame = 0
direction = [0.9, 0.35, -0.7]
[[animation.lights]]
light = 0
frame = 2
direction = [0.3, 0.9, -0.7]
"""
)


def test_a_light_map_baked_at_frame_0_misses_the_moving_light(tmp_path):
    """A precomputed technique keeps frame 0's lights in an animated scene: its shadow
    does not follow the sun, which the temporal miss rate and the per-frame agreement show;
    shadow volumes follow it."""
    import json

    from shadowproof.harness import cli

    scene = tmp_path / "moving.toml"
    scene.write_text(MOVING_SUN)
    out = tmp_path / "run"
    assert (
        cli.main(
            [
                "run",
                str(scene),
                "-t",
                "lightmap",
                "-t",
                "shadow_volume",
                "--repetitions",
                "1",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    cases = {c["technique"]: c for c in json.loads((out / "results.json").read_text())["cases"]}
    baked, volumes = cases["lightmap"], cases["shadow_volume"]
    agreement = baked["sequence"]["metrics"]["agreement"]
    assert agreement[0] > 0.99 and agreement[-1] < agreement[0] - 0.02
    assert baked["metrics"]["flicker_rate"] == 0.0  # a baked shadow never changes
    assert baked["metrics"]["temporal_miss_rate"] > 10 * volumes["metrics"]["temporal_miss_rate"]
    assert min(volumes["sequence"]["metrics"]["agreement"]) > 0.999


def test_a_runs_first_bake_keeps_the_one_off_start_up_in_setup_ms(tmp_path):
    """Issue 26: a run's first light-map case counted the process's start-up in bake_ms
    (numba's import and the reference kernels' load at the oracle's first query: 864 ms
    against 302 ms for a bake four times larger), so ``pareto --time bake_ms`` dropped the
    cheapest configuration. Three bakes of the same work (the filter and one dilation pass
    more do not change the points traced) in one fresh process with the reference cached:
    the first bakes within a small factor of the warm ones, and the start-up is in its
    setup_ms. Ratios within one run only, never absolute times."""
    import json
    import os
    import subprocess
    import sys

    scene = tmp_path / "cube.toml"
    scene.write_text(cube_scene_toml("lm_first_bake"))

    def run(out, *techniques):
        argv = [sys.executable, "-m", "shadowproof.harness.cli", "run", str(scene)]
        for technique in techniques:
            argv += ["-t", technique]
        argv += ["--repetitions", "1", "-o", str(out)]
        subprocess.run(argv, check=True, capture_output=True, env=os.environ)
        return json.loads((out / "results.json").read_text())["cases"]

    run(tmp_path / "traced", "shadow_volume")  # the reference is cached: nothing traces next
    cases = run(
        tmp_path / "baked",
        "lightmap:texels_per_unit=8,filter=bilinear|nearest",
        "lightmap:texels_per_unit=8,dilate=3",
    )
    assert [(c["params"]["filter"], c["params"]["dilate"]) for c in cases] == [
        ("bilinear", 2),
        ("nearest", 2),
        ("bilinear", 3),
    ]
    assert {c["diagnostics"]["reference_cache"] for c in cases} == {"hit"}
    first, *warm = (c["timing"] for c in cases)
    warm_bake = sum(t["bake_ms"] for t in warm) / len(warm)
    print(
        "bake_ms", [round(t["bake_ms"], 1) for t in (first, *warm)],
        "setup_ms", [round(t["setup_ms"], 1) for t in (first, *warm)],
    )  # fmt: skip
    assert first["bake_ms"] < 2.0 * warm_bake
    assert all(isinstance(t["setup_ms"], float) and t["setup_ms"] >= 0.0 for t in warm)
    # The start-up did not vanish: the first case's setup holds it.
    assert first["setup_ms"] > max(t["setup_ms"] for t in warm)
