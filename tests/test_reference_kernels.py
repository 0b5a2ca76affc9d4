"""The one-pass hard reference (reference.kernels) gives the array code's bits, and Embree
through its C API (reference.embree4) gives embreex's.

The array code (reference.rays: primary_rays, surface_points; reference.hard:
trace_hard_light) is the readable statement of what the reference computes; the kernel is
its per-pixel form. Every built-in scene, a scene far from the origin and a spot light are
compared array for array, bit for bit (NaN where NaN).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import EmbreexCaster

from shadowproof import scenes
from shadowproof.reference import Reference, make_pool
from shadowproof.reference.frame import hard_lights, trace_frame
from shadowproof.reference.hard import trace_hard_light
from shadowproof.reference.parallel import casters_for
from shadowproof.reference.rays import (
    hard_shadow_rays,
    primary_rays,
    surface_points,
    triangle_table,
)
from shadowproof.scenes import parse_scene


def array_frame(scene):
    """The hard part of a frame by the array functions: (primitive, position, normal, lights)."""
    soup, everything, shadow = casters_for(scene)
    cam = scene.camera
    origins, dirs, tfar = primary_rays(cam)
    hits = everything.intersect(origins, dirs, tfar)
    hit = hits.hit
    seen = surface_points(triangle_table(soup), hits, hit, dirs[hit])
    n = hit.size
    position = np.full((n, 3), np.nan)
    position[hit] = seen.points + soup.origin
    normal = np.full((n, 3), np.nan, np.float32)
    normal[hit] = seen.normals
    lights = {
        k: trace_hard_light(
            scene.lights[k],
            seen.points,
            seen.normals,
            seen.magnitude,
            hit,
            shadow,
            soup.origin,
            (cam.height, cam.width),
        )
        for k in hard_lights(scene)
    }
    prim = np.where(hit, hits.primitive, -1).astype(np.int32)
    return (
        prim.reshape(cam.height, cam.width),
        position.reshape(cam.height, cam.width, 3),
        normal.reshape(cam.height, cam.width, 3),
        lights,
    )


def assert_same_bits(frame, expected):
    prim, position, normal, lights = expected
    np.testing.assert_array_equal(frame.primitive_id, prim)
    np.testing.assert_array_equal(frame.position, position)  # NaN matches NaN
    np.testing.assert_array_equal(frame.normal, normal)
    assert lights, "no hard light compared"
    for k, lv in lights.items():
        got = frame.lights[k]
        for f in dataclasses.fields(lv):
            np.testing.assert_array_equal(
                getattr(got, f.name), getattr(lv, f.name), err_msg=f"light {k} {f.name}"
            )


def hard_scenes():
    names = [n for n in scenes.builtin_scene_names() if hard_lights(scenes.load_builtin(n))]
    assert len(names) >= 10
    return names


@pytest.mark.parametrize("name", hard_scenes())
def test_kernel_frame_equals_the_array_code_on_every_builtin_scene(name):
    scene = scenes.load_builtin(name)
    soup, everything, shadow = casters_for(scene)
    assert_same_bits(trace_frame(scene, everything, shadow, soup), array_frame(scene))


def _scene(lights, offset=0.0):
    data = {
        "name": "kernel_oracle",
        "camera": {
            "position": [3.0 + offset, -4.0, 3.0],
            "target": [offset, 0.0, 0.3],
            "up": [0.0, 0.0, 1.0],
            "resolution": [160, 120],
            "fov_y": 45,
        },
        "lights": lights,
        "objects": [
            {
                "name": "ground",
                "mesh": {"primitive": "plane", "size": [8.0, 8.0]},
                "transform": {"translate": [offset, 0.0, 0.0]},
            },
            {
                "name": "ball",
                "mesh": {"primitive": "sphere", "radius": 0.5},
                "transform": {"translate": [offset, 0.0, 0.8]},
            },
            {
                "name": "box",
                "mesh": {"primitive": "box", "extents": [0.6, 0.6, 0.6]},
                "transform": {"translate": [offset + 1.2, 0.5, 0.3]},
            },
        ],
    }
    return parse_scene(data, None, allow_outside=True)


@pytest.mark.parametrize("offset", [0.0, 1e5])
def test_kernel_frame_equals_the_array_code_for_spot_point_and_sun_far_from_the_origin(offset):
    scene = _scene(
        [
            {
                "type": "spot",
                "position": [offset + 1.0, -1.0, 4.0],
                "direction": [-0.2, 0.2, -1.0],
                "cone_half_angle": 30.0,
            },
            {"type": "point", "position": [offset - 2.0, 1.0, 3.0]},
            {"type": "directional", "direction": [0.3, 0.4, -1.0]},
        ],
        offset,
    )
    soup, everything, shadow = casters_for(scene)
    frame = trace_frame(scene, everything, shadow, soup)
    expected = array_frame(scene)
    assert_same_bits(frame, expected)
    spot = frame.lights[0]
    assert 0 < spot.receives.sum() < spot.receives.size  # the cone cuts the ground
    assert all((lv.visibility == 0).sum() > 100 for lv in frame.lights)  # real shadows


def test_threaded_bands_equal_the_whole_frame_traced_in_one_call():
    scene = _scene([{"type": "point", "position": [-2.0, 1.0, 3.0]}])
    scene = dataclasses.replace(
        scene, camera=dataclasses.replace(scene.camera, resolution=(256, 200))
    )
    soup, everything, shadow = casters_for(scene)
    whole = trace_frame(scene, everything, shadow, soup)
    with make_pool(2) as pool:
        banded = Reference(pool=pool).frame(scene)
    assert banded.primary_rays == whole.primary_rays == 256 * 200
    for name in ("primitive_id", "position", "normal"):
        np.testing.assert_array_equal(getattr(banded, name), getattr(whole, name))
    for f in dataclasses.fields(whole.lights[0]):
        np.testing.assert_array_equal(
            getattr(banded.lights[0], f.name), getattr(whole.lights[0], f.name)
        )


def assert_hits_equal(hits, expected):
    hit = expected["primID"] >= 0
    np.testing.assert_array_equal(hits.primitive, expected["primID"])
    np.testing.assert_array_equal(hits.distance, expected["tfar"])
    np.testing.assert_array_equal(hits.u[hit], expected["u"][hit])
    np.testing.assert_array_equal(hits.v[hit], expected["v"][hit])
    np.testing.assert_array_equal(hits.u[~hit], 0.0)  # nothing left over from a packet
    np.testing.assert_array_equal(hits.v[~hit], 0.0)


@pytest.mark.parametrize("name", scenes.builtin_scene_names())
def test_packet_queries_answer_as_embreex_single_ray_loop(name):
    """RayCaster casts 16-ray packets (reference.embree4); embreex casts one ray at a time
    (rtcIntersect1, rtcOccluded1). Same closest hits (triangle, distance, barycentrics)
    and any-hit answers, bit for bit, for every built-in scene's camera rays and every
    hard light's shadow rays, the last packet of each batch part full (N % 16 != 0)."""
    scene = scenes.load_builtin(name)
    soup, everything, shadow = casters_for(scene)
    origins, dirs, tfar = (a[:-7] for a in primary_rays(scene.camera))
    assert len(origins) % 16 != 0
    single_all = EmbreexCaster(soup.triangles)
    hits = everything.intersect(origins, dirs, tfar)
    assert_hits_equal(hits, single_all.intersect(origins, dirs, tfar))
    np.testing.assert_array_equal(
        everything.occluded(origins, dirs, tfar), single_all.occluded(origins, dirs, tfar)
    )
    hit = hits.hit
    assert 0.05 < hit.mean() <= 1.0
    seen = surface_points(triangle_table(soup), hits, hit, dirs[hit])
    if not len(shadow.triangles):
        return
    single_shadow = EmbreexCaster(shadow.triangles)
    for k in hard_lights(scene):
        _, o, d, t = hard_shadow_rays(
            scene.lights[k], seen.points, seen.normals, seen.magnitude, soup.origin
        )
        blocked = shadow.occluded(o, d, t)
        np.testing.assert_array_equal(blocked, single_shadow.occluded(o, d, t))
        found = shadow.intersect(o, d, t)
        expected = single_shadow.intersect(o, d, t)
        expected["primID"] = np.where(
            expected["primID"] >= 0, shadow.soup_primitive(expected["primID"]), -1
        )
        assert_hits_equal(found, expected)


def test_a_scene_where_nothing_casts_shadows_is_lit_wherever_it_faces_the_light():
    """No shadow casters: no Embree scene for the shadow rays, and every receiving pixel is
    lit (the array code's answer), by hard and area lights alike."""
    scene = _scene(
        [
            {"type": "point", "position": [-2.0, 1.0, 3.0]},
            {"type": "directional", "direction": [0.3, 0.4, -1.0]},
        ]
    )
    silent = dataclasses.replace(
        scene, objects=[dataclasses.replace(o, casts_shadows=False) for o in scene.objects]
    )
    soup, everything, shadow = casters_for(silent)
    assert len(shadow.triangles) == 0
    frame = trace_frame(silent, everything, shadow, soup)
    assert_same_bits(frame, array_frame(silent))
    for lv in frame.lights:
        assert lv.receives.sum() > 1000
        np.testing.assert_array_equal(lv.visibility[lv.receives], 1.0)
        assert np.isnan(lv.occluder_distance).all() and (lv.occluder_primitive == -1).all()
    with make_pool(2) as pool:
        banded = Reference(pool=pool).frame(
            dataclasses.replace(
                silent, camera=dataclasses.replace(silent.camera, resolution=(256, 200))
            )
        )
    assert all((lv.visibility[lv.receives] == 1.0).all() for lv in banded.lights)
