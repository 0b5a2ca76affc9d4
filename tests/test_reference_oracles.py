"""The reference against answers known exactly: convex casters over a plane, lone planes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import builtin, reference_frame
from scipy.spatial import ConvexHull

from shadowproof.scenes import parse_scene
from shadowproof.scenes.model import Light, unit

#: Pixels this close (in pixels) to the projected hull's outline may go either way.
OUTLINE_MARGIN_PX = 1.0


def _to_screen(cam, points):
    """World points -> (col, row) continuous pixel coordinates, row 0 at the top."""
    rel = np.c_[points - cam.position, np.ones(len(points))]
    clip = (cam.projection_matrix() @ cam.view_matrix() @ rel.T).T
    ndc = clip[:, :2] / clip[:, 3:4]
    col = (ndc[:, 0] + 1) / 2 * cam.width
    row = (1 - ndc[:, 1]) / 2 * cam.height
    return np.c_[col, row]


def _distance_to_polygon(px, polygon):
    """Distance from points (N, 2) to the closed polyline ``polygon`` (M, 2)."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ab = b - a
    t = np.clip(
        np.einsum("nmk,mk->nm", px[:, None] - a[None], ab) / np.einsum("mk,mk->m", ab, ab), 0, 1
    )
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(px[:, None] - closest, axis=2).min(axis=1)


@pytest.mark.parametrize("direction", [(0.3, 0.4, -1.0), (-0.6, 0.1, -0.7), (0.05, -0.02, -1.0)])
def test_convex_caster_shadow_is_the_projected_hull(direction):
    scene = builtin("convex_caster", 320, 240)
    scene = dataclasses.replace(scene, lights=(Light("directional", direction=unit(direction)),))
    frame = reference_frame(scene)
    ground, caster = scene.objects
    assert np.allclose(ground.vertices[:, 2], 0.0)  # the plane z = 0
    d = unit(direction)
    v = caster.vertices
    on_plane = v[:, :2] - d[:2] * (v[:, 2:3] / d[2])
    hull = ConvexHull(on_plane)

    ground_tris = len(ground.faces)
    plane_pixels = (frame.primitive_id >= 0) & (frame.primitive_id < ground_tris)
    p = frame.position[plane_pixels][:, :2]
    inside = np.all(p @ hull.equations[:, :2].T + hull.equations[:, 2] <= 0, axis=1)
    expected = np.where(inside, 0.0, 1.0)

    outline = _to_screen(scene.camera, np.c_[on_plane[hull.vertices], np.zeros(len(hull.vertices))])
    rows, cols = np.nonzero(plane_pixels)
    dist = _distance_to_polygon(np.c_[cols + 0.5, rows + 0.5], outline)
    clear = dist > OUTLINE_MARGIN_PX
    got = frame.lights[0].visibility[plane_pixels]
    assert inside[clear].sum() > 500  # the shadow is really in view
    wrong = np.flatnonzero(clear & (got != expected))
    assert wrong.size == 0, f"{wrong.size} plane pixels disagree with the hull, e.g. {wrong[:5]}"


def _lone_plane(elevation_deg, offset, scale=1.0):
    e = np.radians(elevation_deg)
    o = np.asarray(offset, float)
    data = {
        "name": "lone_plane",
        "camera": {
            "position": list(o + scale * np.array([0.0, -6.0, 4.0])),
            "target": list(o),
            "up": [0.0, 0.0, 1.0],
            "resolution": [200, 150],
            "near": 0.05 * scale,
            "far": 1000.0 * scale,
        },
        "lights": [
            {"type": "directional", "direction": [np.cos(e) * 0.6, np.cos(e) * 0.8, -np.sin(e)]}
        ],
        "objects": [
            {
                "name": "plane",
                "mesh": {"primitive": "plane", "size": [12.0, 12.0]},
                "transform": {"scale": scale, "translate": list(o)},
            }
        ],
    }
    return parse_scene(data, None)


@pytest.mark.parametrize("offset", [0.0, 1e3, 1e5])
@pytest.mark.parametrize("elevation", [1, 2, 5, 10, 30, 60, 89])
def test_lone_plane_never_shadows_itself(elevation, offset):
    scene = _lone_plane(elevation, [offset, -offset, offset])
    lv = reference_frame(scene).lights[0]
    assert lv.receives.sum() > 10000
    assert np.count_nonzero(lv.visibility[lv.receives] == 0.0) == 0


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_lone_plane_never_shadows_itself_at_any_scale(scale):
    scene = _lone_plane(1.0, [0.0, 0.0, 0.0], scale=scale)
    lv = reference_frame(scene).lights[0]
    assert lv.receives.sum() > 10000
    assert np.count_nonzero(lv.visibility[lv.receives] == 0.0) == 0


def test_occluder_distance_is_the_hit_distance_to_the_caster():
    """A floating cube's shadow: t_occ is the distance along the ray to its bottom face."""
    data = {
        "name": "float_cube",
        "camera": {
            "position": [6.0, -0.5, 5.0],
            "target": [0.0, 0.0, 0.0],
            "up": [0, 0, 1],
            "resolution": [160, 120],
            "fov_y": 30,
        },
        "lights": [{"type": "directional", "direction": [0.0, 0.0, -1.0]}],
        "objects": [
            {"name": "ground", "mesh": {"primitive": "plane", "size": [10, 10]}},
            {
                "name": "cube",
                "mesh": {"primitive": "box"},
                "transform": {"translate": [0.0, 0.0, 3.0]},
            },
        ],
    }
    scene = parse_scene(data, None)
    frame = reference_frame(scene)
    lv = frame.lights[0]
    on_ground = frame.primitive_id < 2
    shadowed = on_ground & (lv.visibility == 0.0) & lv.receives
    assert shadowed.sum() > 100
    np.testing.assert_allclose(lv.occluder_distance[shadowed], 2.5, atol=1e-4)
