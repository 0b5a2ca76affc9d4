"""Issue 5's proof: planar reflections by stencil and by texture match the mirror rays of the
reference in every built-in mirror scene, clipping at the mirror plane is what keeps what
lies behind it out, shadows show in the mirror, and scenes without mirrors simulate none.
Issue 9: shadows from either shadow technique (shadow map or stencil shadow volumes) appear
in the reflection."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from helpers import agreement, builtin, reference_frame, render

from shadowproof import scenes
from shadowproof.harness.run import runner
from shadowproof.harness.run.suite import make_plan
from shadowproof.harness.scoring import scorers
from shadowproof.harness.scoring.reflection import score_reflections
from shadowproof.raster.mirror_geometry import (
    mirror_planes,
    oblique_projection,
    reflection_matrix,
)
from shadowproof.raster.technique import TechniqueError
from shadowproof.reference import Reference, ReferenceCache
from shadowproof.reference.frame import merge_bands, trace_frame
from shadowproof.reference.parallel import casters_for
from shadowproof.scenes.errors import SceneError
from shadowproof.scenes.model import Material

#: Issue 5: each method's reflected_geometry_mismatch_rate in every built-in mirror scene.
MAX_MISMATCH = 0.01
#: Issue 9: the unmirrored scene's visibility agreement with shadows = shadow_volume.
MIN_SCENE_AGREEMENT = 0.998
#: Test size of the camera (issue 5: small resolutions suffice).
SIZE = (160, 120)

MIRROR_SCENES = [
    name
    for name in scenes.builtin_scene_names()
    if "planar_reflections" in scenes.load_builtin(name).effects
]


def _scene_file(tmp_path: Path, name: str) -> Path:
    """Built-in scene ``name`` written to ``tmp_path`` at the test size (for the runner)."""
    text = (scenes.BUILTIN_DIR / f"{name}.toml").read_text()
    text = text.replace("resolution = [640, 480]", f"resolution = [{SIZE[0]}, {SIZE[1]}]")
    assert f"resolution = [{SIZE[0]}" in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_the_builtin_mirror_scenes_exist():
    assert {"mirror_floor", "mirror_rotated", "mirror_hidden_shadow"} <= set(MIRROR_SCENES)


def test_mirror_rays_obey_the_law_of_reflection():
    """Each reflected point lies along the primary direction reflected about the floor's
    normal (+Z), from the primary hit: checked against the analytic reflection."""
    scene = builtin("mirror_floor", *SIZE)
    frame = reference_frame(scene)
    m = frame.mirror
    assert m.reflection_rays == int(m.is_mirror.sum()) > 0  # one bounce per mirror pixel
    landed = m.is_mirror & (m.primitive_id >= 0)
    assert landed.sum() > 500
    d = scene.camera.ray_directions()[landed]
    expected = d * np.array([1.0, 1.0, -1.0])
    step = m.position[landed] - frame.position[landed]
    along = np.einsum("ij,ij->i", step, expected)
    off_ray = np.linalg.norm(step - along[:, None] * expected, axis=1)
    assert (along > 0).all()
    assert off_ray.max() < 1e-4  # scene units: float32 hit points of a scene about 10 across
    assert (m.position[landed][:, 2] > 0).all()  # nothing under the floor is ever reflected
    sunken = [k for k, o in enumerate(scene.objects) if o.name == "sunken_box"][0]
    soup = scene.camera_relative_soup()
    assert not np.isin(m.primitive_id[landed], np.flatnonzero(soup.object_index == sunken)).any()


def test_bands_merge_into_the_whole_frame():
    scene = builtin("mirror_rotated", *SIZE)
    soup, everything, shadow = casters_for(scene)
    whole = trace_frame(scene, everything, shadow, soup)
    bands = merge_bands(
        [trace_frame(scene, everything, shadow, soup, rows=r) for r in ((0, 50), (50, SIZE[1]))]
    )
    for name in ("is_mirror", "primitive_id", "visibility", "receives"):
        np.testing.assert_array_equal(getattr(bands.mirror, name), getattr(whole.mirror, name))
    assert bands.reflection_rays == whole.reflection_rays


def test_the_cache_keeps_the_mirror_record(tmp_path):
    scene = builtin("mirror_floor", *SIZE)
    cache = ReferenceCache(tmp_path)
    traced = Reference(cache).frame(scene)
    loaded = Reference(cache).frame(scene)
    assert loaded.cache["status"] == "hit"
    for name in ("is_mirror", "primitive_id", "visibility", "occluder_distance"):
        np.testing.assert_array_equal(getattr(loaded.mirror, name), getattr(traced.mirror, name))
    assert loaded.reflection_rays == traced.reflection_rays


@pytest.mark.parametrize("method", ["stencil", "texture"])
@pytest.mark.parametrize("name", MIRROR_SCENES)
def test_each_method_shows_what_the_mirror_rays_hit(ctx, name, method):
    scene = builtin(name, *SIZE)
    frame = reference_frame(scene)
    result = render(ctx, scene, "planar_reflection", method=method)
    values, _, _ = score_reflections(scene, frame, 0, result)
    print(
        f"{name} {method}: reflected_geometry_mismatch_rate "
        f"{values['reflected_geometry_mismatch_rate']:.4%} of {values['reflection_pixels']}, "
        f"reflected agreement {values['reflected_agreement']}"
    )
    assert values["reflection_pixels"] > 1000
    assert values["reflected_geometry_mismatch_rate"] <= MAX_MISMATCH
    assert result.diagnostics["reflection_passes"] == 1


@pytest.mark.parametrize("method", ["stencil", "texture"])
@pytest.mark.parametrize("name", MIRROR_SCENES)
def test_shadow_volumes_shadow_the_reflection_at_least_as_well_as_the_map(ctx, name, method):
    """Issue 9: with shadows = shadow_volume the volumes are counted in the mirrored view, so
    the reflected shadows agree with the mirror rays' shadow rays at least as well as the
    shadow map's, the reflected surfaces are those of the other shadow modes, and the scene's
    own shadows are the shadow_volume technique's."""
    scene = builtin(name, *SIZE)
    frame = reference_frame(scene)
    scored = {}
    for shadows in ("shadow_map", "shadow_volume"):
        result = render(ctx, scene, "planar_reflection", method=method, shadows=shadows)
        values, _, _ = score_reflections(scene, frame, 0, result)
        scored[shadows] = values, result
        print(
            f"{name} {method} {shadows}: reflected agreement "
            f"{values['reflected_agreement']:.5f}, mismatch "
            f"{values['reflected_geometry_mismatch_rate']:.4%}, scene agreement "
            f"{agreement(frame, result):.5f}"
        )
    values, result = scored["shadow_volume"]
    assert values["reflected_geometry_mismatch_rate"] <= MAX_MISMATCH
    assert values["reflected_agreement"] >= scored["shadow_map"][0]["reflected_agreement"]
    assert agreement(frame, result) >= MIN_SCENE_AGREEMENT
    lv = frame.mirror.light(0)
    in_shadow = (
        frame.mirror.is_mirror
        & lv.receives
        & (lv.visibility == 0)
        & (result.reflected_primitive_id == frame.mirror.primitive_id)
    )
    assert in_shadow.sum() > 20  # there are reflected shadows to agree on
    assert np.mean(result.reflected_visibility[in_shadow] < 0.5) >= 0.95
    assert result.diagnostics["shadows"] == "shadow_volume"
    assert result.diagnostics["clip_method"] == "user_clip_plane"
    assert result.texel_footprint_px is None and result.reflected_texel_footprint_px is None
    np.testing.assert_array_equal(
        result.reflected_primitive_id, scored["shadow_map"][1].reflected_primitive_id
    )


def test_the_harness_reports_the_leak_without_clipping(tmp_path):
    """Through the runner: clip = true stays within 1 %, clip = false shows the box under the
    floor and the crossing box's lower half in the mirror (more than 1 %)."""
    path = _scene_file(tmp_path, "mirror_floor")
    plan = make_plan([str(path)], ["planar_reflection:method=stencil|texture,clip=true|false"])
    results = runner.run(plan, tmp_path / "out", cache_dir=tmp_path / "cache", repetitions=1)
    rates = {
        (c["params"]["method"], c["params"]["clip"]): c["metrics"][
            "reflected_geometry_mismatch_rate"
        ]
        for c in results["cases"]
    }
    print(rates)
    assert len(rates) == 4
    for method in ("stencil", "texture"):
        assert rates[(method, True)] <= MAX_MISMATCH
        assert rates[(method, False)] > MAX_MISMATCH
    for case in results["cases"]:
        assert case["effect"] == "planar_reflections"
        assert case["counters"]["reflection_rays"] > 0
        assert case["counters"]["reflection_passes"] == 1
        assert (tmp_path / "out" / case["artifacts"]["technique_reflected_visibility"]).is_file()
    on_disk = json.loads((tmp_path / "out" / "results.json").read_text())
    assert on_disk["scenes"]["mirror_floor"]["effects"] == ["hard_shadows", "planar_reflections"]


def test_a_hard_shadow_scene_casts_no_mirror_rays_and_runs_no_reflection_pass(tmp_path):
    path = _scene_file(tmp_path, "contact_box")
    plan = make_plan([str(path)], ["shadow_map", "planar_reflection"])
    results = runner.run(plan, tmp_path / "out", cache_dir=tmp_path / "cache", repetitions=1)
    assert results["cases"], "the shadow_map case runs"
    assert all(c["technique"] != "planar_reflection" for c in results["cases"])
    for case in results["cases"]:
        assert case["counters"]["reflection_rays"] == 0
        assert case["counters"]["reflected_shadow_rays"] == 0
        assert case["counters"]["reflection_passes"] == 0
    frame = reference_frame(builtin("contact_box", *SIZE))
    assert frame.mirror is None and frame.reflection_rays == 0


def test_a_shadow_seen_only_in_the_mirror_is_scored_there(ctx):
    """The post's shadow on the box's back face: no pixel sees that face directly, the mirror
    shows it, with its shadow, and the shadow map draws that shadow in the reflection."""
    scene = builtin("mirror_hidden_shadow", *SIZE)
    frame = reference_frame(scene)
    soup = scene.camera_relative_soup()
    box = [k for k, o in enumerate(scene.objects) if o.name == "box"][0]
    back_face = np.flatnonzero((soup.object_index == box) & (soup.normals[:, 1] > 0.99))
    assert len(back_face) == 2
    assert not np.isin(frame.primitive_id, back_face).any()
    m = frame.mirror
    seen_in_mirror = np.isin(m.primitive_id, back_face)
    shadowed = seen_in_mirror & m.receives[..., 0] & (m.visibility[..., 0] == 0)
    assert shadowed.sum() > 20 and (seen_in_mirror & (m.visibility[..., 0] == 1)).sum() > 20

    result = render(ctx, scene, "planar_reflection", method="stencil", shadows="shadow_map")
    values, _, _ = score_reflections(scene, frame, 0, result)
    print({k: v for k, v in values.items() if k.startswith("reflected_")})
    assert values["reflected_iou"] >= 0.9
    drawn = shadowed & (result.reflected_primitive_id == m.primitive_id)
    # The stripe is a few pixels wide at this size: its edge pixels (aliasing) are many.
    assert np.mean(result.reflected_visibility[drawn] < 0.5) >= 0.8

    for method in ("stencil", "texture"):
        counted = render(ctx, scene, "planar_reflection", method=method, shadows="shadow_volume")
        drawn = shadowed & (counted.reflected_primitive_id == m.primitive_id)
        assert drawn.sum() > 20
        assert np.mean(counted.reflected_visibility[drawn] < 0.5) >= 0.95

    unshadowed = render(ctx, scene, "planar_reflection", method="stencil", shadows="none")
    values_none, _, _ = score_reflections(scene, frame, 0, unshadowed)
    assert values_none["reflected_false_lit_rate"] == 1.0  # no shadow anywhere in the mirror


def test_a_rotated_mirror_is_not_axis_aligned():
    scene = builtin("mirror_rotated", *SIZE)
    (mirror,) = mirror_planes(scene, scene.camera_relative_soup())
    assert np.abs(mirror.plane[:3]).max() < 0.95
    m = mirror.reflection
    assert np.isclose(np.linalg.det(m[:3, :3]), -1.0)
    np.testing.assert_allclose(m @ m, np.eye(4), atol=1e-12)


def test_a_curved_mirror_is_refused_by_name(ctx):
    scene = builtin("mirror_floor", *SIZE)
    cube = scenes.load_builtin("contact_box").objects[1]  # a closed box: not planar
    bent = dataclasses.replace(cube, name="bent_mirror", material=Material(mirror=True))
    scene = dataclasses.replace(scene, objects=scene.objects + (bent,))
    with pytest.raises(TechniqueError, match="'bent_mirror' is a mirror but not planar"):
        render(ctx, scene, "planar_reflection")


def test_oblique_near_plane_clips_at_the_plane_and_keeps_the_pixels():
    """Points on either side of an eye-space plane land either side of the near clip plane;
    x, y and w rows (the pixel a point projects to) are those of the original projection."""
    projection = builtin("mirror_floor").camera.projection_matrix()
    plane = np.array([0.3, 0.2, -0.9, -2.0])
    plane[:3] /= np.linalg.norm(plane[:3])
    oblique = oblique_projection(projection, plane)
    np.testing.assert_array_equal(oblique[[0, 1, 3]], projection[[0, 1, 3]])
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-3, 3, (200, 2)), rng.uniform(-20, -0.5, 200), np.ones(200)]
    clip = points @ oblique.T
    inside_near = clip[:, 2] >= -clip[:, 3]
    np.testing.assert_array_equal(inside_near, points @ plane >= 0)


def test_reflection_matrix_mirrors_points_about_the_plane():
    plane = np.array([0.0, 0.0, 1.0, -0.5])  # z = 0.5
    m = reflection_matrix(plane)
    np.testing.assert_allclose(m @ [1.0, 2.0, 3.0, 1.0], [1.0, 2.0, -2.0, 1.0])


TWO_MIRRORS = """
name = "two_mirrors"
effects = ["hard_shadows", "planar_reflections"]
[camera]
position = [3.0, -4.0, 2.0]
target = [0.0, 0.5, 0.5]
up = [0.0, 0.0, 1.0]
resolution = [160, 120]
[reference]
mirror_bounces = BOUNCES
[[lights]]
type = "directional"
direction = [0.3, 0.5, -1.0]
[[objects]]
name = "floor_mirror"
mesh = { primitive = "plane", size = [6.0, 6.0] }
material = { mirror = true }
[[objects]]
name = "wall_mirror"
mesh = { primitive = "plane", size = [6.0, 3.0] }
material = { mirror = true }
transform = { rotate = [[1.0, 0.0, 0.0, 90.0]], translate = [0.0, 3.0, 1.5] }
[[objects]]
name = "box"
mesh = { primitive = "box", extents = [0.8, 0.8, 0.8] }
transform = { translate = [0.0, 0.5, 0.4] }
"""


def test_mirror_bounces_are_configurable_and_two_mirrors_reflect_each_other(ctx, tmp_path):
    frames = {}
    for bounces in (1, 2):
        path = tmp_path / f"two_mirrors_{bounces}.toml"
        path.write_text(TWO_MIRRORS.replace("BOUNCES", str(bounces)))
        frames[bounces] = reference_frame(scenes.load_scene(path))
    one, two = frames[1].mirror, frames[2].mirror
    assert one.reflection_rays == one.is_mirror.sum()
    assert two.reflection_rays > two.is_mirror.sum()  # mirror-in-mirror pixels bounce again
    assert (two.bounces == 2).sum() == two.reflection_rays - two.is_mirror.sum()

    scene = scenes.load_scene(tmp_path / "two_mirrors_1.toml")
    for method in ("stencil", "texture"):
        for shadows in ("shadow_map", "shadow_volume"):
            result = render(ctx, scene, "planar_reflection", method=method, shadows=shadows)
            values, _, _ = score_reflections(scene, frames[1], 0, result)
            print(
                method,
                shadows,
                values["reflected_geometry_mismatch_rate"],
                values["reflected_agreement"],
            )
            assert result.diagnostics["reflection_passes"] == 2
            assert values["reflected_geometry_mismatch_rate"] <= MAX_MISMATCH


def test_mirror_bounces_must_be_positive(tmp_path):
    path = tmp_path / "zero.toml"
    path.write_text(TWO_MIRRORS.replace("BOUNCES", "0"))
    with pytest.raises(SceneError, match="reference.mirror_bounces"):
        scenes.load_scene(path)


def test_a_scene_without_the_effect_traces_no_mirror_rays_even_with_a_mirror():
    """Effects drive the work: a mirror in a scene that lists only hard_shadows is drawn and
    shadowed, never reflected."""
    scene = builtin("mirror_floor", *SIZE)
    hard_only = dataclasses.replace(scene, effects=("hard_shadows",))
    frame = reference_frame(hard_only)
    assert frame.mirror is None and frame.reflection_rays == 0
    assert scorers.case_effects(hard_only, hard_only.lights[0]) == ["hard_shadows"]
    assert scorers.case_effects(scene, scene.lights[0]) == ["hard_shadows", "planar_reflections"]
