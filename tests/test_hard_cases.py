"""Hard cases stay numerically stable: moving or scaling a scene changes nothing, the
reference is deterministic, and what degrades is reported as numbers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import builtin, reference_frame, render
from scipy import ndimage

from shadowproof.harness.run.suite import SUITE_DIR, load_suite
from shadowproof.harness.scoring.scorers import score_hard as score
from shadowproof.reference import Reference, make_pool
from shadowproof.scenes.transform import transformed

HARD_SCENES, _ = load_suite(SUITE_DIR / "hard.toml")
#: Share of pixels whose reference visibility must be bit-identical after a move or a
#: uniform scale (issue 7); every other pixel must lie within 1 px of an edge.
MIN_IDENTICAL = 0.999
SIZE = (160, 120)
MOVES = {
    "offset_1e4": dict(offset=(1e4, -1e4, 1e4)),
    "offset_1e6": dict(offset=(1e6, -1e6, 5e5)),
    "scale_1e-3": dict(scale=1e-3),
    "scale_1e3": dict(scale=1e3),
}


def _edges(frame, light=0):
    """Pixels within 1 px of a shadow edge or an object outline (8-neighbourhood)."""
    vis = np.nan_to_num(frame.lights[light].visibility, nan=-1.0)
    prim = frame.primitive_id
    edge = np.zeros(prim.shape, bool)
    for axis in (0, 1):
        for a in (vis, prim):
            step = np.diff(a, axis=axis) != 0
            pad = [(0, 0), (0, 0)]
            pad[axis] = (0, 1)
            edge |= np.pad(step, pad)
            pad[axis] = (1, 0)
            edge |= np.pad(step, pad)
    return ndimage.binary_dilation(edge, structure=np.ones((3, 3), bool))


def test_the_hard_suite_covers_at_least_twelve_scenes():
    assert len(HARD_SCENES) >= 12


@pytest.mark.parametrize("move", list(MOVES))
@pytest.mark.parametrize("name", HARD_SCENES)
def test_reference_is_invariant_under_moves_and_scales(name, move):
    scene = builtin(name, *SIZE)
    base = reference_frame(scene)
    moved = reference_frame(transformed(scene, **MOVES[move]))
    for k in range(len(scene.lights)):
        a = np.nan_to_num(base.lights[k].visibility, nan=-1.0)
        b = np.nan_to_num(moved.lights[k].visibility, nan=-1.0)
        same = a == b
        share = same.mean()
        print(f"{name} {move} light{k}: identical {share:.5f}")
        assert share >= MIN_IDENTICAL
        assert np.all(_edges(base, k)[~same]), "a pixel away from every edge changed"


@pytest.mark.parametrize("name", ["hard_offset_1e6", "mesh_on_plane", "point_room"])
def test_reference_is_deterministic_and_independent_of_process_count(name):
    scene = builtin(name, 320, 240)  # large enough to be split into row bands
    one = reference_frame(scene)
    again = reference_frame(scene)
    pool = make_pool(2)
    try:
        split = Reference(cache=None, pool=pool).frame(scene)
    finally:
        pool.shutdown()
    for frame in (again, split):
        assert np.array_equal(one.primitive_id, frame.primitive_id)
        assert np.array_equal(one.position, frame.position, equal_nan=True)
        for a, b in zip(one.lights, frame.lights):
            assert np.array_equal(a.visibility, b.visibility, equal_nan=True)
            assert np.array_equal(a.occluder_distance, b.occluder_distance, equal_nan=True)


@pytest.mark.parametrize("technique, params", [("shadow_map", {}), ("shadow_volume", {})])
@pytest.mark.parametrize(
    "name",
    [
        "hard_offset_1e4",
        "hard_scale_milli",
        "hard_sunk_cube",
        "hard_single_sided_back",
        "hard_grazing_shadow",
    ],
)
def test_techniques_score_the_same_far_from_the_origin(ctx, name, technique, params):
    """Camera-relative rendering: a million units away, the same errors (to 0.1 %)."""
    scene = builtin(name, *SIZE)
    far = transformed(scene, offset=(1e6, -1e6, 5e5))
    near_metrics, _ = score(
        scene, reference_frame(scene), 0, render(ctx, scene, technique, **params)
    )
    far_metrics, _ = score(far, reference_frame(far), 0, render(ctx, far, technique, **params))
    print(
        f"{name} {technique}: agreement {near_metrics['agreement']:.5f} at 0, "
        f"{far_metrics['agreement']:.5f} at 1e6"
    )
    assert abs(near_metrics["agreement"] - far_metrics["agreement"]) <= 1e-3


def test_reversed_z_removes_depth_fighting_in_a_huge_depth_range(ctx):
    scene = builtin("hard_depth_range", *SIZE)
    frame = reference_frame(scene)
    plain, _ = score(scene, frame, 0, render(ctx, scene, camera_depth="depth24"))
    reversed_z, _ = score(scene, frame, 0, render(ctx, scene, camera_depth="reversed_z"))
    print(
        "geometry_mismatch depth24",
        plain["geometry_mismatch"],
        "reversed_z",
        reversed_z["geometry_mismatch"],
    )
    assert plain["geometry_mismatch"] > 0.05 * plain["scored_pixels"]
    assert reversed_z["geometry_mismatch"] <= 0.001 * reversed_z["scored_pixels"]


@pytest.mark.parametrize("name", HARD_SCENES)
def test_no_nan_or_infinity_reaches_a_metric(ctx, name):
    scene = builtin(name, *SIZE)
    frame = reference_frame(scene)
    for technique in ("shadow_map", "shadow_volume"):
        metrics, _ = score(scene, frame, 0, render(ctx, scene, technique))
        json.dumps(metrics, allow_nan=False)  # raises on NaN or infinity


def test_single_sided_quads_cast_with_either_winding(ctx):
    front = builtin("hard_single_sided_front", *SIZE)
    back = builtin("hard_single_sided_back", *SIZE)
    a, b = reference_frame(front), reference_frame(back)
    ground = (a.primitive_id >= 0) & (a.primitive_id < 12)  # the ground box: first object
    np.testing.assert_array_equal(a.lights[0].visibility[ground], b.lights[0].visibility[ground])
    assert (a.lights[0].visibility[ground] == 0).sum() > 200
