"""Issue 3's proof on the built-in scenes: z-fail is exact where casters are closed, z-pass
fails where the eye (or the near plane) is inside a volume, open meshes stay correct."""

from __future__ import annotations

import pytest
from helpers import agreement, assert_agreement, builtin, reference_frame, render

from shadowproof import scenes
from shadowproof.harness.scoring.scorers import score_hard as score

#: Agreement z-fail must reach on scenes whose casters are all closed (issue 3).
ZFAIL_CLOSED_AGREEMENT = 0.998
#: Error share on scenes with open or non-manifold casters (issue 3: within 1 %).
OPEN_MESH_MAX_ERROR = 0.01


@pytest.mark.parametrize("name", scenes.builtin_scene_names())
def test_zfail_matches_the_reference_on_every_builtin_scene(ctx, name, tmp_path):
    scene = builtin(name, 200, 150)
    frame = reference_frame(scene)
    for light in range(len(scene.lights)):
        if scene.lights[light].is_area:
            continue
        result = render(ctx, scene, "shadow_volume", light=light, method="zfail")
        share = agreement(frame, result, light)
        d = result.diagnostics
        print(
            f"{name} light{light}: zfail agreement {share:.5f} closed={d['closed']} "
            f"strategy={d['strategy']}"
        )
        if not d["closed"]:
            assert d["open_edges"] + d["non_manifold_edges"] > 0
        minimum = ZFAIL_CLOSED_AGREEMENT if d["closed"] else 1.0 - OPEN_MESH_MAX_ERROR
        assert_agreement(frame, result, minimum, tmp_path, f"{name}-light{light}", light)


def test_eye_inside_a_volume_breaks_zpass_and_not_zfail(ctx):
    scene = builtin("sv_eye_in_volume", 200, 150)
    frame = reference_frame(scene)
    zpass = render(ctx, scene, "shadow_volume", method="zpass")
    zfail = render(ctx, scene, "shadow_volume", method="zfail")
    wrong = 1.0 - agreement(frame, zpass)
    print(f"zpass wrong on {wrong:.3%}, zfail agreement {agreement(frame, zfail):.5f}")
    assert wrong >= 0.20
    assert agreement(frame, zfail) >= ZFAIL_CLOSED_AGREEMENT
    metrics, _ = score(scene, frame, 0, zpass)
    assert metrics["acne_rate"] + metrics["light_leak_rate"] > 0.2  # labelled, not just counted


def test_near_plane_crossing_breaks_zpass_on_part_of_the_image(ctx):
    scene = builtin("sv_near_plane", 200, 150)
    frame = reference_frame(scene)
    share = agreement(frame, render(ctx, scene, "shadow_volume", method="zpass"))
    assert 0.05 < share < 0.95  # only the rays that start inside the clipped volume
    assert agreement(frame, render(ctx, scene, "shadow_volume")) >= ZFAIL_CLOSED_AGREEMENT


def test_finite_volumes_fail_past_the_far_plane_and_infinity_fixes_it(ctx):
    scene = builtin("sv_far_plane", 200, 150)
    frame = reference_frame(scene)
    shares = {
        far: agreement(frame, render(ctx, scene, "shadow_volume", method="zfail", far=far))
        for far in ("finite", "clamp", "infinite")
    }
    print(shares)
    assert shares["finite"] < 0.9
    assert shares["clamp"] >= ZFAIL_CLOSED_AGREEMENT
    assert shares["infinite"] >= ZFAIL_CLOSED_AGREEMENT


def test_open_teapot_reports_its_strategy(ctx):
    scene = builtin("sv_open_mesh", 200, 150)
    result = render(ctx, scene, "shadow_volume")
    teapot = next(o for o in result.diagnostics["objects"] if o["name"] == "teapot")
    assert not teapot["closed"] and teapot["open_edges"] > 0
    assert teapot["strategy"].startswith("two_sided_")
