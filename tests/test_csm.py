"""Cascaded shadow maps: splits, view fits and stabilisation, the technique, the metrics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import agreement, builtin, reference_frame, render

from shadowproof.harness.scoring.cascades import cascade_metrics, cascade_seams
from shadowproof.harness.scoring.error_classes import ErrorClass
from shadowproof.raster import light_space
from shadowproof.raster.csm import CascadedShadowMap, fit_cascades
from shadowproof.raster.technique import TechniqueError
from shadowproof.scenes.model import Camera, Light

SUN = Light(
    type="directional", direction=np.array([0.3, 0.2, -1.0]) / np.linalg.norm([0.3, 0.2, -1.0])
)
BOUNDS = np.array([[-50.0, -50.0, -5.0], [50.0, 50.0, 5.0]])  # camera-relative


def test_splits_of_each_scheme():
    np.testing.assert_allclose(
        light_space.cascade_splits(1.0, 100.0, 2, "uniform"), [1.0, 50.5, 100.0]
    )
    np.testing.assert_allclose(light_space.cascade_splits(1.0, 100.0, 2, "log"), [1.0, 10.0, 100.0])
    np.testing.assert_allclose(
        light_space.cascade_splits(1.0, 100.0, 2, "practical", 0.5), [1.0, 30.25, 100.0]
    )
    with pytest.raises(ValueError, match="split scheme 'cubic'"):
        light_space.cascade_splits(1.0, 100.0, 2, "cubic")


def _camera(x=0.0):
    return Camera(
        position=np.array([x, 0.0, 3.0]),
        target=np.array([x + 10.0, 4.0, 0.0]),
        up=np.array([0.0, 0.0, 1.0]),
        fov_y=50.0,
        resolution=(64, 48),
        near=0.5,
        far=60.0,
    )


def _grid(projection, origin):
    """The map's texel size and its centre in world-anchored light space, in texels."""
    rotation = projection.views[0][:3, :3]
    centre_world = -projection.views[0][:2, 3] + rotation[:2] @ origin
    return projection.texel_world, centre_world / projection.texel_world


@pytest.mark.parametrize("shift_texels", [0.1, 0.37, 0.49])
def test_sub_texel_camera_move_leaves_a_stabilised_texel_grid_unchanged(shift_texels):
    corners = light_space.frustum_slice_corners(_camera(), 0.5, 20.0)
    first = light_space.fit_view(SUN, corners, BOUNDS, _camera().position, 1024, True)
    move = shift_texels * first.texel_world
    # Camera-relative corners do not change when the camera only translates.
    second = light_space.fit_view(SUN, corners, BOUNDS, _camera(move).position, 1024, True)
    (texel_a, centre_a), (texel_b, centre_b) = (
        _grid(first, _camera().position),
        _grid(second, _camera(move).position),
    )
    assert texel_a == texel_b
    # Whole texels of a grid fixed in the world, and the same texels for both cameras.
    np.testing.assert_allclose(centre_a, np.round(centre_a), atol=1e-6)
    np.testing.assert_allclose(centre_b, centre_a, atol=1e-6)


def test_an_unstabilised_fit_moves_its_texel_grid_with_the_camera():
    corners = light_space.frustum_slice_corners(_camera(), 0.5, 20.0)
    first = light_space.fit_view(SUN, corners, BOUNDS, _camera().position, 1024, False)
    move = 0.37 * first.texel_world
    second = light_space.fit_view(SUN, corners, BOUNDS, _camera(move).position, 1024, False)
    (_, centre_a), (_, centre_b) = (
        _grid(first, _camera().position),
        _grid(second, _camera(move).position),
    )
    shift = np.linalg.norm(centre_b - centre_a)
    assert 0.2 < shift < 0.5  # the grid slides by a fraction of a texel (0.37 along x)


def test_stabilised_size_does_not_change_as_the_camera_turns():
    turned = dataclasses.replace(_camera(), target=np.array([4.0, 10.0, 0.0]))
    sizes = [
        light_space.fit_view(
            SUN, light_space.frustum_slice_corners(c, 0.5, 20.0), BOUNDS, c.position, 1024, True
        ).texel_world
        for c in (_camera(), turned)
    ]
    assert sizes[0] == sizes[1]
    loose = [
        light_space.fit_view(
            SUN, light_space.frustum_slice_corners(c, 0.5, 20.0), BOUNDS, c.position, 1024, False
        ).texel_world
        for c in (_camera(), turned)
    ]
    assert loose[0] != loose[1]


def test_cascades_tile_the_view_and_grow_with_distance():
    params = CascadedShadowMap.resolve_params({"cascades": 4, "split": "log"})
    splits, projections = fit_cascades(_camera(), SUN, BOUNDS, _camera().position, params)
    np.testing.assert_allclose(splits, 0.5 * (60.0 / 0.5) ** (np.arange(5) / 4))
    texels = [p.texel_world for p in projections]
    assert texels == sorted(texels) and texels[-1] > 10 * texels[0]
    # Every cascade holds every caster along the light: the whole scene's depth range.
    assert all(p.near < -5.0 and p.far > 5.0 for p in projections)


def test_seams_and_per_cascade_error_rates_on_a_known_image():
    index = np.zeros((6, 10), np.int8)
    index[:, 5:] = 1
    index[0, 0] = -1  # nothing drawn: never a change
    seams = cascade_seams(index)
    # Changes between columns 4 and 5; within 2 px: columns 3 to 6.
    np.testing.assert_array_equal(seams.any(axis=0), [False] * 3 + [True] * 4 + [False] * 3)
    classes = np.full((6, 10), ErrorClass.CORRECT_LIT, np.uint8)
    classes[0, 0] = ErrorClass.NOT_SCORED
    classes[2, 4] = ErrorClass.ALIASING  # on the seam, cascade 0
    classes[3, 9] = ErrorClass.ACNE  # off the seam, cascade 1
    values = cascade_metrics(classes, index, 3)
    assert values["cascade_seam_pixels"] == 24
    assert values["cascade_seam_error_rate"] == pytest.approx(1 / 24)
    assert values["cascade_error_rate"][0] == pytest.approx(1 / 29)
    assert values["cascade_error_rate"][1] == pytest.approx(1 / 30)
    assert values["cascade_error_rate"][2] is None  # covers no pixel


def test_cascade_rates_count_every_wrong_pixel_misregistration_included():
    """docs/metrics.md: the cascade rates count every wrong pixel. A frame whose every
    scored pixel is a displaced shadow reads 1.0 on the seam and in each cascade, not 0."""
    index = np.zeros((6, 10), np.int8)
    index[:, 5:] = 1
    classes = np.full((6, 10), ErrorClass.MISREGISTRATION, np.uint8)
    values = cascade_metrics(classes, index, 2)
    assert values["cascade_seam_error_rate"] == 1.0 and values["cascade_seam_pixels"] == 24
    assert values["cascade_error_rate"] == [1.0, 1.0]


def test_csm_agrees_with_the_reference_and_records_its_cascades(ctx):
    scene = builtin("contact_box", 160, 120)
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, near=1.0))
    frame = reference_frame(scene)
    result = render(ctx, scene, "csm", cascades=3, resolution=512)
    assert agreement(frame, result) > 0.99
    d = result.diagnostics
    assert len(d["cascade_splits"]) == 4 and len(d["cascade_texel_world"]) == 3
    assert d["cascade_splits"] == sorted(d["cascade_splits"]) and d["map_size"] == [1536, 512]
    index = result.cascade_index
    assert index.shape == (120, 160) and set(np.unique(index)) <= {-1, 0, 1, 2}
    np.testing.assert_array_equal(index == -1, result.primitive_id == -1)
    # Interval selection: a pixel's cascade grows with its distance from the camera.
    drawn = index >= 0
    depth = np.linalg.norm(frame.position - scene.camera.position, axis=-1)
    means = [depth[drawn & (index == c)].mean() for c in np.unique(index[drawn])]
    assert means == sorted(means)


def test_one_cascade_at_scene_fit_is_a_view_fitted_shadow_map(ctx):
    scene = builtin("contact_box", 96, 72)
    one = render(ctx, scene, "csm", cascades=1, resolution=256, stabilize=True)
    plain = render(ctx, scene, "shadow_map", resolution=256, fit="view", stabilize=True)
    assert one.diagnostics["cascade_texel_world"][0] == pytest.approx(
        plain.diagnostics["texel_world"], rel=1e-12
    )
    assert np.mean((one.visibility >= 0.5) == (plain.visibility >= 0.5)) > 0.999


def test_csm_refuses_a_point_light(ctx):
    scene = builtin("point_room", 32, 24)
    with pytest.raises(TechniqueError, match="csm: light 0 is a point light"):
        render(ctx, scene, "csm")


def test_view_fit_refuses_a_spot_light(ctx):
    scene = builtin("spot_light", 32, 24)
    with pytest.raises(TechniqueError, match="fit: 'view' needs a directional light"):
        render(ctx, scene, "shadow_map", fit="view")


def test_csm_is_not_in_the_default_technique_set():
    from shadowproof.harness.run.suite import default_techniques

    names = {c.name for c in default_techniques(builtin("contact_box"))}
    assert "shadow_map" in names and "csm" not in names
