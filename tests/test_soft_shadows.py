"""Soft shadows: the area-light reference against exact answers, its adaptive sampling
against brute-force uniform sampling, the soft metrics, and pcss against a hard map."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest
import trimesh
from helpers import builtin, reference_frame, render

from shadowproof.harness import cli
from shadowproof.harness.run import runner
from shadowproof.harness.run.suite import make_plan
from shadowproof.harness.scoring import soft
from shadowproof.reference import Reference, ReferenceCache, soft_settings
from shadowproof.reference.area import SoftSettings, trace_area_light
from shadowproof.reference.area_convergence import uniform_error_curve
from shadowproof.reference.area_sampling import receives_area_light
from shadowproof.reference.embree import RayCaster
from shadowproof.reference.frame import merge_bands, trace_frame
from shadowproof.reference.parallel import casters_for
from shadowproof.scenes import parse_scene
from shadowproof.scenes.model import Light, ReferenceSettings

#: Small frames keep the suite fast on two cores.
SIZE = (96, 72)
#: The proof's numbers (issue 4).
TARGET_STDERR = 0.01
MAX_MEAN_ABS_DIFFERENCE = 0.005
MIN_RAY_RATIO = 5.0


def _scene(light: dict, objects=(), resolution=SIZE, **top):
    data = {
        "name": "t",
        "effects": ["soft_shadows"],
        "camera": {
            "position": [0.0, -4.0, 3.0],
            "target": [0.0, 0.0, 0.0],
            "up": [0.0, 0.0, 1.0],
            "resolution": list(resolution),
        },
        "lights": [light],
        "objects": [
            {"name": "ground", "mesh": {"primitive": "plane", "size": [8.0, 8.0]}},
            *objects,
        ],
        **top,
    }
    return parse_scene(data, "test.toml")


RECT = {
    "type": "area",
    "shape": "rect",
    "position": [0.3, 0.2, 2.0],
    "u": [1.5, 0.0, 0.0],
    "v": [0.0, -1.0, 0.0],
}
DISK = {
    "type": "area",
    "shape": "disk",
    "position": [-0.5, 0.5, 1.5],
    "normal": [0.3, -0.2, -1.0],
    "radius": 0.8,
}
SPHERE = {"type": "area", "shape": "sphere", "position": [0.2, 0.4, 1.2], "radius": 0.5}


@pytest.mark.parametrize("light", [RECT, DISK, SPHERE], ids=["rect", "disk", "sphere"])
def test_unoccluded_light_is_exactly_one(light):
    """Nothing between plane and light: V = 1 and s = 0 exactly, however the G weights vary
    (the ratio estimator cannot be biased by them)."""
    frame = reference_frame(_scene(light))
    lv = frame.lights[0]
    assert lv.receives.sum() > 0.5 * frame.hit.sum()
    np.testing.assert_array_equal(lv.visibility[lv.receives], 1.0)
    np.testing.assert_array_equal(lv.stderr[lv.receives], 0.0)
    np.testing.assert_array_equal(lv.samples[lv.receives], 16)  # all agree: no more samples


def test_sphere_light_hidden_behind_a_larger_sphere_is_zero_and_visible_is_one():
    """Exact by geometry: where the light's cone lies inside the occluder's cone, V = 0;
    where the two cones are disjoint, V = 1 (cone half-angles asin(radius / distance))."""
    light_c, light_r = np.array([0.0, 0.0, 3.0]), 0.2
    occ_c, occ_r = np.array([0.0, 0.0, 1.5]), 0.6
    scene = _scene(
        {"type": "area", "shape": "sphere", "position": light_c.tolist(), "radius": light_r},
        [
            {
                "name": "ball",
                "mesh": {"primitive": "uv_sphere", "radius": occ_r, "segments": 96, "rings": 48},
                "transform": {"translate": occ_c.tolist()},
            }
        ],
        camera={
            "position": [0.0, -3.0, 5.0],
            "target": [0.0, 0.0, 0.0],
            "up": [0.0, 0.0, 1.0],
            "resolution": list(SIZE),
        },
    )
    frame = reference_frame(scene)
    lv = frame.lights[0]
    ground = frame.hit & (np.abs(frame.position[..., 2]) < 1e-6)
    p = frame.position[ground]
    to_l, to_o = light_c - p, occ_c - p
    dl, do = np.linalg.norm(to_l, axis=1), np.linalg.norm(to_o, axis=1)
    between = np.arccos(np.clip(np.einsum("ij,ij->i", to_l, to_o) / (dl * do), -1, 1))
    a_light, a_occ = np.arcsin(light_r / dl), np.arcsin(occ_r / do)
    # A tessellated sphere is a little smaller than the sphere: keep a 1% angular margin.
    hidden = between + a_light < 0.99 * a_occ * np.cos(np.pi / 48)
    clear = between - a_light > 1.01 * a_occ
    v = lv.visibility[ground]
    assert hidden.sum() > 50 and clear.sum() > 1000
    np.testing.assert_array_equal(v[hidden], 0.0)
    np.testing.assert_array_equal(v[clear], 1.0)


def test_disk_light_over_coaxial_disk_occluder_matches_the_form_factor():
    """A point facing up on the axis of a disk light (radius a, height h) under a coaxial
    opaque disk (radius b, height h_o) sees the light's rim beyond rho = b h / h_o. The
    point-to-parallel-disk form factor F(rho) = rho^2 / (rho^2 + h^2) gives
    V = 1 - F(min(rho, a)) / F(a)."""
    a, b = 1.0, 0.3
    light = Light(
        type="area", shape="disk", position=np.zeros(3), radius=a, normal=np.array([0.0, 0.0, -1.0])
    )
    h_light, h_occ = np.array([2.0, 3.0, 1.5]), np.array([1.0, 1.0, 1.2])
    disk = trimesh.creation.cylinder(radius=b, height=1e-4, sections=512)
    n = len(h_light)
    points = np.zeros((n, 3))
    points[:, 2] = -h_light
    normals = np.tile([0.0, 0.0, 1.0], (n, 1))
    expected = []
    for k in range(n):
        rho = min(b * h_light[k] / h_occ[k], a)
        f = rho**2 / (rho**2 + h_light[k] ** 2)
        expected.append(1.0 - f / (a**2 / (a**2 + h_light[k] ** 2)))
    vis = []
    for k in range(n):
        tri = (disk.triangles + [0.0, 0.0, -h_light[k] + h_occ[k]]).astype(np.float32)
        lv = trace_area_light(
            light,
            0,
            points[k : k + 1],
            normals[k : k + 1],
            np.ones(1),
            np.ones(1, bool),
            RayCaster(tri),
            np.zeros(3),
            (1, 1),
            SoftSettings(target_stderr=0.002, max_samples=65536),
        )
        vis.append((float(lv.visibility[0, 0]), float(lv.stderr[0, 0])))
    for (v, s), e in zip(vis, expected):
        # The 512-gon's area is 1 - 2.5e-5 of the disk's: far below the sampling error.
        assert abs(v - e) <= 4.0 * s + 1e-3, (v, s, e)


def test_one_sided_emitter_lights_only_its_front():
    light = Light(
        type="area",
        shape="rect",
        position=np.array([0.0, 0.0, 1.0]),
        u=np.array([0.0, 1.0, 0.0]),
        v=np.array([0.0, 0.0, 1.0]),
    )  # emits towards +x
    points = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 3.0]])
    normals = np.tile([0.0, 0.0, 1.0], (3, 1))
    assert receives_area_light(light, points, normals, np.zeros(3)).tolist() == [True, False, False]


def test_reference_is_deterministic_and_independent_of_row_bands():
    scene = builtin("soft_contact", 48, 36)
    soup, everything, shadow = casters_for(scene)
    whole = trace_frame(scene, everything, shadow, soup)
    bands = merge_bands(
        [
            trace_frame(scene, everything, shadow, soup, rows=r)
            for r in ((0, 13), (13, 20), (20, 36))
        ]
    )
    again = reference_frame(scene)
    other_seed = reference_frame(dataclasses.replace(scene, reference=ReferenceSettings(seed=7)))
    for name in ("visibility", "stderr", "samples", "receives"):
        np.testing.assert_array_equal(
            getattr(whole.lights[0], name), getattr(bands.lights[0], name)
        )
        np.testing.assert_array_equal(
            getattr(whole.lights[0], name), getattr(again.lights[0], name)
        )
    assert whole.lights[0].shadow_rays == bands.lights[0].shadow_rays
    assert not np.array_equal(whole.lights[0].visibility, other_seed.lights[0].visibility)


def test_settings_from_scene_and_overrides():
    assert soft_settings(ReferenceSettings()) == SoftSettings()
    capped = soft_settings(ReferenceSettings(samples=100, seed=3))
    assert (capped.max_samples, capped.initial_samples, capped.seed) == (112, 16, 3)
    uniform = soft_settings(ReferenceSettings(samples=64), uniform=True)
    assert uniform.uniform and uniform.initial_samples == uniform.max_samples == 64
    assert soft_settings(ReferenceSettings(samples=64), samples=32).max_samples == 32


def test_samples_cap_and_target_are_obeyed():
    scene = builtin("soft_wide_penumbra", 48, 36)
    frame = Reference(samples=64, target_stderr=0.0).frame(scene)
    lv = frame.lights[0]
    assert lv.samples.max() == 64
    penumbra = lv.receives & (lv.visibility > 0) & (lv.visibility < 1)
    assert np.all(lv.samples[penumbra] == 64)
    assert lv.area_light_samples == int(lv.samples.sum())
    assert lv.shadow_rays <= lv.area_light_samples


def test_cache_round_trip_keeps_the_soft_record(tmp_path):
    scene = builtin("soft_sphere_light", 48, 36)
    cache = ReferenceCache(tmp_path)
    first = Reference(cache).frame(scene)
    second = Reference(cache).frame(scene)
    assert second.cache["status"] == "hit"
    a, b = first.lights[0], second.lights[0]
    for name in ("visibility", "stderr", "samples", "receives"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (a.shadow_rays, a.area_light_samples, a.settings) == (
        b.shadow_rays,
        b.area_light_samples,
        b.settings,
    )
    assert Reference(cache, samples=32).frame(scene).cache["status"] == "miss"  # own key


def test_hard_light_scene_casts_no_area_light_samples():
    frame = reference_frame(builtin("contact_box", *SIZE))
    assert frame.area_light_samples == 0
    assert all(not hasattr(lv, "area_light_samples") for lv in frame.lights)


# --- metrics -----------------------------------------------------------------------------


def _inputs(v, r, s=None, n=None):
    shape = v.shape
    return soft.SoftShadowInputs(
        reference_visibility=v.astype(np.float32),
        reference_stderr=np.zeros(shape, np.float32) if s is None else s.astype(np.float32),
        reference_samples=np.full(shape, 16, np.int32) if n is None else n,
        technique_visibility=r.astype(np.float32),
        scored=np.ones(shape, bool),
        geometry_match=np.ones(shape, bool),
    )


def test_sidak_critical_value():
    """For one test the Šidák level is alpha itself: z = 2.5758 (two-sided 1 %, from tables)."""
    assert soft.sidak_z(1) == pytest.approx(2.5758, abs=1e-4)
    assert soft.sidak_z(100_000) > soft.sidak_z(1_000)


def test_soft_metrics_on_known_images():
    v = np.tile(np.linspace(0.0, 1.0, 32), (16, 1))
    values, fail = soft.score_soft_shadows(_inputs(v, v))
    assert values["visibility_mae"] == 0.0 and values["z_test_fail_rate"] == 0.0
    assert values["ssim"] == pytest.approx(1.0)
    assert values["penumbra_pixels"] == 16 * 30
    v = np.tile(np.linspace(0.05, 0.85, 32), (16, 1))
    shifted = v + 0.1
    values, _ = soft.score_soft_shadows(_inputs(v, shifted, s=np.full(v.shape, 0.001)))
    assert values["penumbra_mae"] == pytest.approx(0.1, abs=1e-6)
    assert values["z_test_fail_rate"] > 0.9
    # The same error inside what a noisy reference explains fails nowhere.
    values, _ = soft.score_soft_shadows(_inputs(v, shifted, s=np.full(v.shape, 0.05)))
    assert values["z_test_fail_rate"] == 0.0
    assert values["reference_max_stderr"] == pytest.approx(0.05)
    json.dumps(values, allow_nan=False)


def test_empty_penumbra_is_null():
    v = np.ones((8, 8))
    values, _ = soft.score_soft_shadows(_inputs(v, v))
    assert values["penumbra_mae"] is None and values["penumbra_pixels"] == 0


def test_error_image_colours():
    v = np.array([[0.5, 0.5, 0.5, np.nan]])
    r = np.array([[1.0, 0.0, 0.5, 0.0]])
    scored = np.array([[True, True, True, False]])
    image = soft.signed_difference_image(v, r, scored, np.zeros_like(scored))
    assert image[0, 0].tolist() == [255, 0, 0]  # too bright: red
    assert image[0, 1].tolist() == [0, 0, 255]  # too dark: blue
    assert image[0, 2].tolist() == [255, 255, 255]  # equal: white
    assert image[0, 3].tolist() == [0, 0, 0]  # missed


# --- techniques --------------------------------------------------------------------------


def _score(frame, result):
    lv = frame.lights[0]
    values, _ = soft.score_soft_shadows(
        soft.SoftShadowInputs(
            lv.visibility,
            lv.stderr,
            lv.samples,
            result.visibility,
            frame.hit & lv.receives,
            result.primitive_id == frame.primitive_id,
        )
    )
    return values


def test_pcss_beats_a_hard_shadow_map_on_the_wide_penumbra(ctx):
    scene = builtin("soft_wide_penumbra", 128, 96)
    frame = reference_frame(scene)
    hard = _score(frame, render(ctx, scene, "shadow_map", resolution=512))
    pcss = _score(frame, render(ctx, scene, "pcss", resolution=512))
    print(
        f"penumbra_mae hard {hard['penumbra_mae']:.4f} pcss {pcss['penumbra_mae']:.4f}; "
        f"ssim hard {hard['ssim']:.4f} pcss {pcss['ssim']:.4f}"
    )
    assert pcss["penumbra_mae"] < 0.5 * hard["penumbra_mae"]
    assert pcss["ssim"] > hard["ssim"]


def test_shadow_maps_leave_the_back_of_a_one_sided_emitter_dark(ctx):
    """A rect light standing upright and emitting towards +x: the ground at x < 0 receives
    nothing, in the reference and in both techniques."""
    scene = _scene(
        {
            "type": "area",
            "shape": "rect",
            "position": [0.0, 0.0, 1.0],
            "u": [0.0, 1.0, 0.0],
            "v": [0.0, 0.0, 1.0],
        }
    )
    frame = reference_frame(scene)
    behind = frame.hit & (frame.position[..., 0] < -0.05)
    assert behind.sum() > 500
    assert not frame.lights[0].receives[behind].any()
    for technique in ("shadow_map", "pcss"):
        result = render(ctx, scene, technique, resolution=256)
        assert np.all(result.visibility[behind] == 0.0), technique
        front = frame.hit & (frame.position[..., 0] > 0.05)
        assert np.mean(result.visibility[front] == 1.0) > 0.99, technique


def test_runner_counters_for_soft_and_hard_cases(tmp_path):
    soft_file = tmp_path / "soft.toml"
    hard_file = tmp_path / "hard.toml"
    base = builtin("soft_contact").source_path.read_text()
    soft_file.write_text(base.replace("resolution = [320, 240]", "resolution = [64, 48]"))
    hard = builtin("contact_box").source_path.read_text()
    hard_file.write_text(hard.replace("resolution = [640, 480]", "resolution = [64, 48]"))
    plan = make_plan(
        [str(soft_file), str(hard_file)], ["shadow_map:resolution=256", "pcss:resolution=256"]
    )
    results = runner.run(
        plan, tmp_path / "out", cache_dir=tmp_path / "cache", repetitions=1, reference_samples=512
    )
    json.dumps(results, allow_nan=False)
    cases = {(c["scene"], c["technique"]): c for c in results["cases"]}
    assert set(cases) == {
        ("soft_contact", "shadow_map"),
        ("soft_contact", "pcss"),
        ("contact_box", "shadow_map"),
    }
    soft_case = cases[("soft_contact", "pcss")]
    assert soft_case["effect"] == "soft_shadows"
    assert soft_case["counters"]["area_light_samples"] > 16 * 1000
    assert 0 < soft_case["counters"]["shadow_rays"] <= soft_case["counters"]["area_light_samples"]
    assert set(soft.SOFT_SHADOW_METRIC_NAMES) <= set(soft_case["metrics"])
    hard_case = cases[("contact_box", "shadow_map")]
    assert hard_case["counters"]["area_light_samples"] == 0
    assert "acne_rate" in hard_case["metrics"]


@pytest.mark.parametrize(
    "flag,value",
    [
        ("--reference-samples", "0"),
        ("--reference-samples", "-16"),
        ("--reference-stderr", "1.5"),
        ("--reference-stderr", "-0.01"),
    ],
)
def test_bad_reference_flags_exit_2(capsys, tmp_path, flag, value):
    """Bad reference settings are a user error: exit 2, one line naming the flag and the
    value, before any work (nothing is written). argparse bounds on the flag (exit through
    SystemExit) and the command's own check (return code) must both read so."""
    out = tmp_path / "o"
    try:
        code = cli.main(["run", "soft_contact", "-o", str(out), flag, value])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and re.search(f"{flag}.*{re.escape(value)}", err[0]), err
    assert err[0].startswith("shadowproof: error: ")
    assert not out.exists()


# --- the proof: adaptive against uniform --------------------------------------------------


@pytest.mark.slow
def test_adaptive_reference_agrees_with_uniform_with_five_times_fewer_rays():
    """On soft_contact (penumbra under a quarter of the scored pixels): the adaptive
    reference reaches max s <= 0.01, agrees with a 4096-sample uniform reference of another
    seed to a mean absolute difference <= 0.005, and uniform sampling needs at least five
    times its shadow rays to reach the same maximum error (counted at every count in steps
    of 16 samples per pixel)."""
    scene = builtin("soft_contact", 64, 48)
    frame = reference_frame(scene)
    lv = frame.lights[0]
    scored = lv.receives
    penumbra = scored & (lv.visibility > 0) & (lv.visibility < 1)
    assert penumbra.sum() < 0.25 * scored.sum()
    assert lv.max_stderr <= TARGET_STDERR
    curve = uniform_error_curve(scene, frame, 0, 4096, seed=scene.reference.seed + 1)
    np.testing.assert_array_equal(curve.receives, scored)
    mad = float(np.abs(curve.visibility[scored] - lv.visibility[scored]).mean())
    k = curve.needed(TARGET_STDERR)
    assert k is not None
    ratio = curve.shadow_rays[k] / lv.shadow_rays
    print(
        f"MAD {mad:.5f}; adaptive {lv.shadow_rays} rays, uniform {curve.shadow_rays[k]} rays "
        f"({curve.samples_per_pixel[k]} per pixel): ratio {ratio:.1f}"
    )
    assert mad <= MAX_MEAN_ABS_DIFFERENCE
    assert ratio >= MIN_RAY_RATIO
    # The z-test's calibration: a near-exact independent estimate passes almost everywhere.
    values, _ = soft.score_soft_shadows(
        soft.SoftShadowInputs(
            lv.visibility, lv.stderr, lv.samples, curve.visibility, scored, np.ones_like(scored)
        )
    )
    print(f"z_test_fail_rate of the uniform reference: {values['z_test_fail_rate']:.4f}")
    assert values["z_test_fail_rate"] <= 0.01
    assert math.isfinite(ratio)
