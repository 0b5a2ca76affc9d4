"""Issue 25: shadow_map's fault-injection parameters reproduce real engines' faults.

``ambient`` (a shadowed picture with ambient light: a faint umbra), ``aspect_fault`` (the
map drawn at the window's aspect ratio, looked up at aspect 1) and ``light_offset`` (the map
drawn from a light placed wrongly), each measured against the reference on the contact
cube; at their defaults they change neither the render nor the case id.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import builtin, reference_frame, render
from scipy import ndimage

from shadowproof.harness.records.results import TechniqueConfig, params_hash
from shadowproof.harness.run.oracle import ReferenceOracle
from shadowproof.raster.shadow_map import ShadowMap

WIDTH, HEIGHT = 160, 120
MAP_RESOLUTION = 1024
#: Pixels a shadowed (lit) pixel must lie from the reference's other class to be umbra
#: (core lit): beyond the map's aliasing at this size.
CORE_MARGIN_PX = 3.0
DEFAULTS = {"ambient": 0.0, "aspect_fault": False, "light_offset": 0.0}


@pytest.fixture(scope="module")
def contact():
    scene = builtin("contact_box", WIDTH, HEIGHT)
    return scene, reference_frame(scene)


def _scored(frame, result):
    lv = frame.lights[0]
    return frame.hit & lv.receives & (result.primitive_id == frame.primitive_id)


def _core(frame, scored):
    """The umbra and the core lit pixels: each farther than CORE_MARGIN_PX from the other."""
    reference = frame.lights[0].visibility
    lit, shadow = scored & (reference == 1.0), scored & (reference == 0.0)
    umbra = shadow & (ndimage.distance_transform_edt(~lit) > CORE_MARGIN_PX)
    core_lit = lit & (ndimage.distance_transform_edt(~shadow) > CORE_MARGIN_PX)
    return umbra, core_lit


def _ground(frame, scored):
    """Scored pixels on the ground's top face (z = 0, normal up)."""
    return scored & (np.abs(frame.position[..., 2]) < 1e-4) & (frame.normal[..., 2] > 0.99)


def _map_frame(scene, result):
    """Camera-relative positions' light-view x (scene units) and the map's x axis, world."""
    view = np.asarray(result.diagnostics["light_projection"]["views"][0])
    return view[0, :3], view[0, 3]


def _oracle_at(scene, frame, pixels, points):
    """The reference's visibility at camera-relative ``points`` (ground points: normal up)."""
    normals = np.broadcast_to([0.0, 0.0, 1.0], points.shape)
    return ReferenceOracle(scene).hard(0, points, normals, frame.primitive_id[pixels])


def test_the_faults_at_their_defaults_keep_the_render_and_the_case_id(ctx, contact):
    scene, _ = contact
    plain = render(ctx, scene, resolution=MAP_RESOLUTION)
    given = render(ctx, scene, resolution=MAP_RESOLUTION, **DEFAULTS)
    for name in ("visibility", "primitive_id", "texel_footprint_px"):
        assert np.array_equal(getattr(plain, name), getattr(given, name)), name
    assert given.diagnostics == plain.diagnostics
    assert "injected_faults" not in plain.diagnostics
    defaults = ShadowMap.resolve_params({})
    assert ShadowMap.resolve_params(DEFAULTS) == defaults
    assert not set(DEFAULTS) & set(defaults)
    # the id of the default shadow_map in the landed default suite's results
    assert params_hash(TechniqueConfig("shadow_map", defaults)) == "5b3aed"
    faulty = ShadowMap.resolve_params({"ambient": 0.4, "aspect_fault": "true"})
    assert faulty["ambient"] == 0.4 and faulty["aspect_fault"] is True


def test_ambient_light_draws_a_faint_umbra_where_the_shadow_is(ctx, contact):
    scene, frame = contact
    plain = render(ctx, scene, resolution=MAP_RESOLUTION)
    faint = render(ctx, scene, resolution=MAP_RESOLUTION, ambient=0.4)
    scored = _scored(frame, plain)
    umbra, core_lit = _core(frame, scored)
    median = float(np.median(faint.visibility[umbra]))
    print(f"ambient 0.4: umbra median {median:.4f} over {np.count_nonzero(umbra)} pixels")
    assert np.count_nonzero(umbra) > 200
    assert median == pytest.approx(0.4, abs=0.01)  # measured 0.4000
    assert np.median(plain.visibility[umbra]) == 0.0
    assert np.all(faint.visibility[core_lit] == 1.0)
    drawn = plain.primitive_id >= 0
    np.testing.assert_allclose(
        faint.visibility[drawn], 0.4 + 0.6 * plain.visibility[drawn], rtol=0, atol=1e-6
    )
    assert np.array_equal(faint.visibility[~drawn], plain.visibility[~drawn])
    assert faint.diagnostics["injected_faults"] == {"ambient": 0.4}


def test_the_aspect_fault_squeezes_shadows_along_the_maps_x_axis(ctx, contact):
    """A receiver at light-view x reads the occluders at x * width / height: the shadow is
    the reference's squeezed towards the map's centre line, a large false-lit region with
    the cube's straight edges."""
    scene, frame = contact
    aspect = WIDTH / HEIGHT
    plain = render(ctx, scene, resolution=MAP_RESOLUTION)
    faulty = render(ctx, scene, resolution=MAP_RESOLUTION, aspect_fault=True)
    assert faulty.diagnostics["injected_faults"] == {"aspect_fault": aspect}
    scored = _scored(frame, plain)
    ground = _ground(frame, scored)
    reference = frame.lights[0].visibility
    right, shift = _map_frame(scene, plain)
    rel = frame.position - np.asarray(scene.camera.position, np.float64)
    x = rel @ right + shift  # light-view x, scene units
    ref_shadow = ground & (reference == 0.0)
    tech_shadow = ground & (faulty.visibility < 0.5)
    ratio = np.ptp(x[tech_shadow]) / np.ptp(x[ref_shadow])
    false_lit = np.count_nonzero(ref_shadow & (faulty.visibility >= 0.5))
    # The squeezed shadow is the reference's at the stretched point.
    points = rel[ground] + ((aspect - 1.0) * x[ground])[:, None] * right
    stretched = _oracle_at(scene, frame, ground, points)
    agrees = float(np.mean((faulty.visibility[ground] >= 0.5) == (stretched == 1.0)))
    print(
        f"aspect fault: shadow width ratio {ratio:.4f} (height / width {1 / aspect:.4f}), "
        f"false-lit {false_lit} of {np.count_nonzero(ref_shadow)} reference-shadow ground "
        f"pixels, agreement with the reference at x * w / h {agrees:.5f}"
    )
    assert ratio == pytest.approx(1.0 / aspect, abs=0.03)  # measured 0.7470
    assert false_lit > 0.2 * np.count_nonzero(ref_shadow)  # measured 181 of 640
    assert agrees > 0.995  # measured 0.99927


@pytest.mark.parametrize("offset", [0.3, -0.3])
def test_a_misplaced_light_displaces_the_shadow(ctx, contact, offset):
    """The map drawn from the light moved by ``offset`` along its x axis: the ground's
    shadow is the reference's moved by ``-offset`` along that axis."""
    scene, frame = contact
    plain = render(ctx, scene, resolution=MAP_RESOLUTION)
    moved = render(ctx, scene, resolution=MAP_RESOLUTION, light_offset=offset)
    right, _ = _map_frame(scene, plain)
    np.testing.assert_allclose(moved.diagnostics["injected_faults"]["light_offset"], offset * right)
    scored = _scored(frame, plain)
    ground = _ground(frame, scored)
    reference = frame.lights[0].visibility
    rel = frame.position - np.asarray(scene.camera.position, np.float64)
    x = rel @ right
    ref_shadow = ground & (reference == 0.0)
    tech_shadow = ground & (moved.visibility < 0.5)
    edges = [x[tech_shadow].min() - x[ref_shadow].min(), x[tech_shadow].max() - x[ref_shadow].max()]
    wrong = np.count_nonzero((moved.visibility[ground] >= 0.5) != (reference[ground] == 1.0))
    displaced = _oracle_at(scene, frame, ground, rel[ground] + offset * right)
    agrees = float(np.mean((moved.visibility[ground] >= 0.5) == (displaced == 1.0)))
    print(
        f"light_offset {offset}: shadow edges moved {edges[0]:+.4f}, {edges[1]:+.4f} along "
        f"the map's x axis; {wrong} wrong ground pixels against the reference; agreement with "
        f"the reference at p + offset * x axis {agrees:.5f}"
    )
    texel = plain.diagnostics["texel_world"]
    for edge in edges:  # measured within 0.011 of -offset (0.026 a texel)
        assert edge == pytest.approx(-offset, abs=2 * texel)
    assert wrong > 100  # measured 342 (0.3) and 513 (-0.3)
    assert agrees > 0.995  # measured 0.99888 (0.3) and 0.99802 (-0.3)
