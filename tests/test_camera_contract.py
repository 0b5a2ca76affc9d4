"""The camera contract: reference and raster sample the same pixel centres (scene-format.md)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import builtin, reference_frame, render

from shadowproof import scenes

#: Share of covered pixels where raster and reference must see the same triangle; only
#: silhouette pixels may differ (issue 2).
MIN_PRIMITIVE_AGREEMENT = 0.995


def test_ray_directions_follow_the_spec_formula():
    scene = builtin("contact_box")
    cam = scene.camera
    f, r, u = cam.basis()
    i, j = 37, 411
    w, h = cam.width, cam.height
    x = 2 * (i + 0.5) / w - 1
    y = 1 - 2 * (j + 0.5) / h
    t = np.tan(np.radians(cam.fov_y) / 2)
    expected = f + x * t * (w / h) * r + y * t * u
    expected /= np.linalg.norm(expected)
    np.testing.assert_allclose(cam.ray_directions()[j, i], expected, atol=1e-12)


def test_projection_maps_a_pixel_ray_to_that_pixel_centre():
    cam = builtin("spot_light").camera
    dirs = cam.ray_directions()
    clip_from_eye = cam.projection_matrix() @ cam.view_matrix()
    for j, i in [(0, 0), (479, 639), (123, 456)]:
        p = np.append(dirs[j, i] * 7.3, 1.0)  # a point on the ray, camera-relative
        clip = clip_from_eye @ p
        ndc = clip[:3] / clip[3]
        col = (ndc[0] + 1) / 2 * cam.width - 0.5
        row_from_bottom = (ndc[1] + 1) / 2 * cam.height - 0.5
        np.testing.assert_allclose([col, cam.height - 1 - row_from_bottom], [i, j], atol=1e-9)


@pytest.mark.parametrize("camera_depth", ["depth24", "reversed_z"])
@pytest.mark.parametrize("name", scenes.builtin_scene_names())
def test_raster_and_reference_see_the_same_primitive(ctx, name, camera_depth):
    """Every built-in scene, both camera depth modes. Scenes tagged ``depth-range`` exist
    to show a 24-bit depth buffer failing (z-fighting): there it must fail, visibly."""
    scene = builtin(name, 320, 240)
    frame = reference_frame(scene)
    result = render(ctx, scene, resolution=512, camera_depth=camera_depth)
    covered = frame.hit | (result.primitive_id >= 0)
    share = np.mean(result.primitive_id[covered] == frame.primitive_id[covered])
    print(
        f"{name} {camera_depth}: primitive agreement {share:.5f} over {covered.sum()} "
        "covered pixels"
    )
    if camera_depth == "depth24" and "depth-range" in scene.tags:
        assert share < MIN_PRIMITIVE_AGREEMENT
    else:
        assert share >= MIN_PRIMITIVE_AGREEMENT
