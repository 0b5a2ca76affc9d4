"""Diagnoses a real engine cannot fool: each fault of an outside render raises its own
finding and no other, and right pictures raise none.

The pictures are made here from the reference (and from the project's own shadow
volumes), with the faults real engines were seen to have: a faint umbra (ambient light in
the shadowed picture, an exponential map's low constant), clipped 8-bit pixels, an sRGB
picture decoded as linear, a whole picture moved (camera or viewport), a shadowed picture
of another view than the unshadowed one, a shadowed picture dark everywhere, lit surfaces
dimmed (PCF self-shadowing), and pictures without coverage.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from helpers import builtin, reference_frame, render
from scipy import ndimage

from shadowproof.harness.interop import external, findings
from shadowproof.harness.records.images import write_exr, write_png
from shadowproof.scenes import BUILTIN_DIR, builtin_scene_names

#: The matrix's scene and size: a box on a plane under a spot light, with an umbra of
#: some thousands of pixels and lit ground around it.
SCENE, WIDTH, HEIGHT = "contact_box", 240, 180
#: The unshadowed picture's linear value on a lit surface (below 1: nothing clips).
LIT_VALUE = 0.6


def _srgb(linear: np.ndarray) -> np.ndarray:
    """The sRGB encoding (IEC 61966-2-1) of linear values in [0, 1]."""
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _png(path, linear: np.ndarray, alpha: np.ndarray | None, encode=_srgb):
    """An 8-bit grey (+ alpha) PNG of a linear picture, encoded by ``encode``."""
    grey = np.round(255.0 * encode(np.nan_to_num(linear))).astype(np.uint8)
    channels = [grey, grey, grey] + (
        [np.where(alpha, 255, 0).astype(np.uint8)] if alpha is not None else []
    )
    write_png(path, np.stack(channels, axis=-1))
    return path


@pytest.fixture(scope="module")
def case():
    scene = builtin(SCENE, WIDTH, HEIGHT)
    frame = reference_frame(scene)
    lv = frame.lights[0]
    unshadowed = np.where(frame.hit & lv.receives, LIT_VALUE, 0.0)
    return scene, frame, np.nan_to_num(lv.visibility), unshadowed


def _codes(scene, frame, inputs) -> set:
    _, _, result = external.score_image(scene, frame, 0, inputs=inputs)
    return {f.code for f in result.findings}, result


def _pair(
    tmp_path,
    case,
    visibility,
    *,
    shadowed=None,
    unshadowed=None,
    alpha=True,
    transfer=None,
    encode=_srgb,
):
    scene, frame, _, off = case
    unshadowed = off if unshadowed is None else unshadowed
    shadowed = unshadowed * visibility if shadowed is None else shadowed
    mask = frame.hit if alpha else None
    inputs = external.ScoreInputs(
        shadowed=_png(tmp_path / "on.png", shadowed, mask, encode),
        unshadowed=_png(tmp_path / "off.png", unshadowed, mask, encode),
        transfer=None if transfer is None else external.parse_transfer(transfer),
        coverage="alpha" if alpha else None,
    )
    return _codes(scene, frame, inputs)


def _shift(image: np.ndarray, dx: int, dy: int, fill=0.0) -> np.ndarray:
    out = np.full_like(image, fill)
    h, w = image.shape[:2]
    out[max(0, dy) : h + min(0, dy), max(0, dx) : w + min(0, dx)] = image[
        max(0, -dy) : h + min(0, -dy), max(0, -dx) : w + min(0, -dx)
    ]
    return out


def test_right_pictures_raise_no_finding(case, tmp_path):
    scene, frame, visibility, _ = case
    codes, _ = _pair(tmp_path, case, visibility)
    assert codes == set()
    write_exr(tmp_path / "v.exr", np.where(frame.hit, visibility, np.nan).astype(np.float32))
    codes, _ = _codes(scene, frame, external.ScoreInputs(visibility=tmp_path / "v.exr"))
    assert codes == set()


def test_a_faint_umbra_is_a_faint_shadow_not_peter_panning(case, tmp_path):
    """Ambient 0.45 in the shadowed picture: the umbra reads 0.45 (binarised: lit)."""
    _, _, visibility, _ = case
    codes, result = _pair(tmp_path, case, 0.45 + 0.55 * visibility)
    assert codes == {"faint_shadow"}
    (finding,) = result.findings
    assert finding.evidence["umbra_visibility_median"] == pytest.approx(0.45, abs=0.01)
    assert finding.evidence["umbra_pixels"] >= findings.MIN_UMBRA_PIXELS
    assert "ESM exponent" in finding.knob


def test_dimmed_lit_surfaces_are_named(case, tmp_path):
    """PCF self-shadowing: lit surfaces read 0.93."""
    _, _, visibility, _ = case
    codes, result = _pair(tmp_path, case, 0.93 * visibility)
    assert codes == {"dimmed_lit"}
    assert result.findings[0].evidence["lit_visibility_median"] == pytest.approx(0.93, abs=0.01)


def test_clipped_8_bit_pictures_are_saturated_input(case, tmp_path):
    _, frame, visibility, off = case
    bright = np.where(frame.hit, 1.0, 0.0)  # every lit pixel at 255
    codes, result = _pair(tmp_path, case, visibility, unshadowed=bright)
    assert codes == {"saturated_input"}
    assert result.findings[0].evidence["saturated_share"] > findings.SATURATED_SHARE


def test_an_srgb_picture_read_as_linear_names_the_transfer_that_fits(case, tmp_path):
    """Shadowed with ambient 0.2, encoded sRGB, decoded as linear: the umbra reads 0.48 ->
    above the threshold once noise is added; the srgb curve agrees far better."""
    _, _, visibility, off = case
    codes, result = _pair(tmp_path, case, 0.25 + 0.75 * visibility, transfer="linear")
    assert "transfer_mismatch" in codes
    (finding,) = [f for f in result.findings if f.code == "transfer_mismatch"]
    assert finding.evidence["best_transfer"] in ("srgb", "gamma:2.2")
    assert codes - {"transfer_mismatch"} <= {"faint_shadow"}  # decoded right it is faint


def test_a_moved_picture_is_the_camera_not_the_shadow_lookup(case, tmp_path):
    scene, frame, visibility, off = case
    moved_off = _shift(off, 4, 0)
    moved_vis = _shift(visibility, 4, 0, fill=1.0)
    inputs = external.ScoreInputs(
        shadowed=_png(tmp_path / "on.png", moved_off * moved_vis, _shift(frame.hit, 4, 0)),
        unshadowed=_png(tmp_path / "off.png", moved_off, _shift(frame.hit, 4, 0)),
        coverage="alpha",
    )
    codes, result = _codes(scene, frame, inputs)
    assert "picture_moved" in codes and "misregistration" not in codes
    (finding,) = [f for f in result.findings if f.code == "picture_moved"]
    assert (finding.evidence["dx_px"], finding.evidence["dy_px"]) == (4, 0)


def test_a_shadowed_picture_of_another_view_is_named(case, tmp_path):
    _, _, visibility, off = case
    shadowed = _shift(off * visibility, 0, 5)
    codes, result = _pair(tmp_path, case, visibility, shadowed=shadowed)
    assert "not_the_same_view" in codes
    (finding,) = [f for f in result.findings if f.code == "not_the_same_view"]
    assert (finding.evidence["dx_px"], finding.evidence["dy_px"]) == (0, 5)


def test_a_picture_dark_everywhere_is_all_dark(case, tmp_path):
    _, _, visibility, off = case
    codes, _ = _pair(tmp_path, case, visibility, shadowed=np.zeros_like(off))
    assert codes == {"all_dark"}


def test_pictures_without_coverage_say_the_scene_check_could_not_run(case, tmp_path):
    _, _, visibility, _ = case
    codes, _ = _pair(tmp_path, case, visibility, alpha=False)
    assert codes == {"coverage_unknown"}


#: The findings shadow volumes raise on a built-in scene, each with the known behaviour that
#: explains it: on ``hard_small_in_huge`` (a unit cube on a plane 1e5 wide) the volumes'
#: float32 vertices misplace the cube's shadow by about 4.7 px at 160x120 (docs/hard_cases.md:
#: 0.59 % error at 640x480): a real displacement, which misregistration names.
EXPECTED_FINDINGS = {("hard_small_in_huge", 0): {"misregistration"}}


def _still_hard_scenes() -> list[str]:
    """The built-in scenes with a still hard-shadow case (read from their files)."""
    names = []
    for name in builtin_scene_names():
        scene = tomllib.loads((BUILTIN_DIR / f"{name}.toml").read_text())
        hard = "hard_shadows" in scene.get("effects", ["hard_shadows"])
        if (
            hard
            and "animation" not in scene
            and any(light.get("type") != "area" for light in scene.get("lights", []))
        ):
            names.append(name)
    return names


@pytest.mark.slow
@pytest.mark.parametrize("name", _still_hard_scenes())
def test_shadow_volume_renders_of_every_built_in_scene_raise_no_finding(ctx, name, tmp_path):
    """No false alarms: the shadow volumes, scored as an EXR and as an sRGB PNG pair with
    alpha, raise no finding on any built-in scene with a hard light, but those their known
    behaviour explains (:data:`EXPECTED_FINDINGS`)."""
    scene = builtin(name, 160, 120)
    assert "hard_shadows" in scene.effects and scene.animation is None
    frame = reference_frame(scene)
    for k, light in enumerate(scene.lights):
        if light.is_area or frame.lights[k] is None:
            continue
        result = render(ctx, scene, "shadow_volume", light=k)
        seen = frame.hit & (result.primitive_id >= 0)
        vis = np.where(seen, result.visibility, np.nan).astype(np.float32)
        write_exr(tmp_path / f"v{k}.exr", vis)
        expected = EXPECTED_FINDINGS.get((name, k), set())
        codes, _ = _codes(scene, frame, external.ScoreInputs(visibility=tmp_path / f"v{k}.exr"))
        assert codes == expected, (name, k, "exr")
        off = np.where(seen & frame.lights[k].receives, LIT_VALUE, 0.0)
        inputs = external.ScoreInputs(
            shadowed=_png(tmp_path / f"on{k}.png", off * np.nan_to_num(vis), seen),
            unshadowed=_png(tmp_path / f"off{k}.png", off, seen),
            coverage="alpha",
        )
        _, _, scored = external.score_image(scene, frame, k, inputs=inputs)
        assert {f.code for f in scored.findings} == expected, (name, k, "png")


def test_a_finding_reaches_score_output_results_json_and_the_report(case, tmp_path, capsys):
    """`score` prints the finding's line; results.json keeps its evidence, causes and
    knob; the report's case page shows it."""
    import json
    import re

    from shadowproof.harness import cli

    scene, frame, visibility, off = case
    text = (BUILTIN_DIR / f"{SCENE}.toml").read_text()
    scene_file = tmp_path / f"{SCENE}.toml"
    scene_file.write_text(
        re.sub(r"(?m)^resolution = \[\d+, \d+\]", f"resolution = [{WIDTH}, {HEIGHT}]", text)
    )
    on = _png(tmp_path / "on.png", off * (0.45 + 0.55 * visibility), frame.hit)
    off_png = _png(tmp_path / "off.png", off, frame.hit)
    run = tmp_path / "run"
    argv = [
        "score",
        "--scene",
        str(scene_file),
        "--shadowed",
        str(on),
        "--unshadowed",
        str(off_png),
        "--coverage",
        "alpha",
        "--allow-outside-paths",
        "-o",
        str(run),
    ]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "warning: faint shadow: inside the reference's umbra" in out
    (record,) = json.loads((run / "results.json").read_text())["cases"]
    (finding,) = record["diagnostics"]["findings"]
    assert finding["code"] == "faint_shadow" and finding["knob"] and finding["causes"]
    assert finding["evidence"]["umbra_visibility_median"] == pytest.approx(0.45, abs=0.01)
    assert record["metrics"]["umbra_visibility_median"] == pytest.approx(0.45, abs=0.01)
    assert cli.main(["report", str(run)]) == 0
    page = (run / "report" / "cases" / "0.html").read_text()
    assert 'data-finding="faint_shadow"' in page and "ESM exponent" in page
    assert "umbra_visibility_median" in page


@pytest.mark.parametrize(
    "technique, params",
    [("esm", {"exponent": 5.0}), ("shadow_map", {"ambient": 0.4})],
    ids=["esm-low-exponent", "shadow_map-ambient"],
)
def test_the_projects_own_faint_shadows_are_named(ctx, case, tmp_path, technique, params):
    """The faults of two outside engines, reproduced with the project's techniques: an
    exponential shadow map with a low constant and a shadowed picture with ambient light,
    scored as an sRGB PNG pair, are a faint shadow (not peter-panning)."""
    scene, frame, _, off = case
    result = render(ctx, scene, technique, **params)
    seen = frame.hit & (result.primitive_id >= 0)
    codes, scored = _pair(tmp_path, case, np.where(seen, result.visibility, 1.0))
    assert "faint_shadow" in codes and "misregistration" not in codes
    (finding,) = [f for f in scored.findings if f.code == "faint_shadow"]
    assert finding.evidence["umbra_visibility_median"] > 0.3


def test_a_straight_edged_false_shadow_away_from_every_caster_is_a_projection_fault(case, tmp_path):
    """An engine that reads its map with another projection than it drew it with shades a
    straight-edged part of the ground: that is named, not left to the acne rate (which
    would send the user to the bias)."""
    scene, frame, visibility, _ = case
    faulty = visibility.copy()
    h, w = faulty.shape
    faulty[: h // 2, : w // 4] = 0.0  # the far left of the ground, away from the box
    codes, result = _pair(tmp_path, case, faulty)
    assert codes == {"projection_fault"}
    (finding,) = result.findings
    assert finding.evidence["largest"]["corners"] <= findings.PROJECTION_MAX_CORNERS
    assert finding.evidence["pixels"] >= findings.PROJECTION_MIN_PIXELS
    assert "view-projection" in finding.knob


def test_the_projects_own_aspect_fault_is_a_projection_fault(ctx, tmp_path):
    """``shadow_map:aspect_fault`` (the map drawn at the window's aspect, read at 1) on
    point_room: straight-edged false shadows on the walls, named a projection fault."""
    scene = builtin("point_room", WIDTH, HEIGHT)
    frame = reference_frame(scene)
    result = render(ctx, scene, "shadow_map", aspect_fault=True)
    seen = frame.hit & (result.primitive_id >= 0)
    write_exr(tmp_path / "v.exr", np.where(seen, result.visibility, np.nan).astype(np.float32))
    codes, scored = _codes(scene, frame, external.ScoreInputs(visibility=tmp_path / "v.exr"))
    assert codes == {"projection_fault"}
    (finding,) = scored.findings
    assert finding.evidence["pixels"] > 1000


@pytest.mark.parametrize(
    "name, resolution", [("contact_box", 128), ("grazing_plane", 128), ("grazing_plane", 256)]
)
def test_a_zero_bias_acne_is_no_projection_fault(ctx, tmp_path, name, resolution):
    """A low-resolution map with no bias at all draws acne in wide, straight-edged stripes:
    many alike bands side by side, which is acne (the bias), not a projection fault."""
    scene = builtin(name, WIDTH, HEIGHT)
    frame = reference_frame(scene)
    params = {"depth_bias": 0.0, "slope_bias": 0.0, "normal_offset": 0.0}
    result = render(ctx, scene, "shadow_map", resolution=resolution, **params)
    seen = frame.hit & (result.primitive_id >= 0)
    write_exr(tmp_path / "v.exr", np.where(seen, result.visibility, np.nan).astype(np.float32))
    values, _, scored = external.score_image(
        scene, frame, 0, inputs=external.ScoreInputs(visibility=tmp_path / "v.exr")
    )
    assert values["acne_rate"] > 0.3  # the stripes are there
    assert "projection_fault" not in {f.code for f in scored.findings}


def test_a_shadow_cut_off_at_a_straight_line_away_from_its_contact_is_a_frustum_cut_off(
    case, tmp_path
):
    """The far half of the box's shadow is lit, ending at a straight line: the shadow
    map's frustum, named as such (no bias fixes it) and not also "shadow missing"."""
    scene, frame, visibility, _ = case
    shadow = frame.hit & frame.lights[0].receives & (visibility < 0.5)
    cols = np.nonzero(shadow)[1]
    cut = visibility.copy()
    right = np.arange(cut.shape[1]) > (cols.min() + cols.max()) // 2
    cut[:, right] = np.where(shadow[:, right], 1.0, cut[:, right])
    write_exr(tmp_path / "v.exr", np.where(frame.hit, cut, np.nan).astype(np.float32))
    codes, result = _codes(scene, frame, external.ScoreInputs(visibility=tmp_path / "v.exr"))
    assert codes == {"frustum_cut_off"}
    (finding,) = result.findings
    assert finding.evidence["cut_off_pixels"] >= findings.MIN_CUT_OFF_PIXELS
    assert "shadow_bounds" in finding.knob


def test_pictures_of_a_room_scored_as_an_open_scene_are_refused(tmp_path):
    """point_room's pictures (a surface everywhere, alpha 255 everywhere) scored as
    spot_light (sky above the ground): the surface the image has where the reference sees
    sky counts, so it is refused as another scene (exit 2 in the CLI)."""
    room = builtin("point_room", WIDTH, HEIGHT)
    room_frame = reference_frame(room)
    scene = builtin("spot_light", WIDTH, HEIGHT)
    frame = reference_frame(scene)
    assert room_frame.hit.all() and not frame.hit.all()
    lit = np.where(room_frame.lights[0].receives, LIT_VALUE, 0.0)
    vis = np.nan_to_num(room_frame.lights[0].visibility)
    inputs = external.ScoreInputs(
        shadowed=_png(tmp_path / "on.png", lit * vis, room_frame.hit),
        unshadowed=_png(tmp_path / "off.png", lit, room_frame.hit),
        coverage="alpha",
    )
    with pytest.raises(external.ExternalImageError) as error:
        external.score_image(scene, frame, 0, inputs=inputs)
    sky = int(np.count_nonzero(~frame.hit))
    assert "not an image of scene 'spot_light'" in str(error.value)
    extra = int(str(error.value).split(" where the image has a surface")[0].split("(")[-1])
    near = int(np.count_nonzero(~frame.hit & (ndimage.distance_transform_edt(~frame.hit) <= 4)))
    assert sky - near <= extra <= sky  # the sky, less its band along the outline (3 px)
    # Without coverage, the check cannot run, and the finding says so.
    write_exr(tmp_path / "room.exr", vis.astype(np.float32))
    codes, _ = _codes(scene, frame, external.ScoreInputs(visibility=tmp_path / "room.exr"))
    assert "coverage_unknown" in codes


#: The findings the other built-in techniques raise at their defaults on a built-in scene
#: (160x120, scored as an EXR), each with the known behaviour that explains it; every
#: other (scene, technique) raises none. ``None``: the technique refuses the scene.
#:
#: - ``hard_small_in_huge``: a unit cube on a ground 1e5 wide; a map fitted to the scene
#:   has texels about 100 units wide, so the cube's shadow is lost (cascades resolve it).
#: - ``hard_thin_wire``: a wire thinner than a texel; a filtered map (vsm, esm) averages it
#:   away and a light map's texels are wider than its shadow.
#: - ``hard_grazing_shadow`` with esm: the caster lies just above its receiver, so
#:   ``exp(c * (d_occluder - d_receiver))`` stays near 1 and the shadow reads lit.
#: - ``hard_depth_range`` with lightmap: near 0.001 and far 1e5 in a 24-bit camera depth
#:   buffer: the ground under the 1 mm mat wins the depth test in places, and its baked
#:   texels are in the mat's shadow (docs/hard_cases.md: 98,754 z-test-critical pixels).
#: - ``hard_scale_milli`` with lightmap: 16 texels per unit on a millimetre scene, texels
#:   wider than the caster.
#: - lightmap refuses ``hard_scale_huge`` and ``hard_small_in_huge``: at 16 texels per
#:   unit their ground needs about 1e13 bake points (a one-line TechniqueError).
EXPECTED_TECHNIQUE_FINDINGS = {
    ("hard_small_in_huge", "shadow_map"): {"shadow_missing"},
    ("hard_small_in_huge", "vsm"): {"shadow_missing"},
    ("hard_small_in_huge", "esm"): {"shadow_missing"},
    ("hard_thin_wire", "vsm"): {"shadow_missing"},
    ("hard_thin_wire", "esm"): {"shadow_missing"},
    ("hard_thin_wire", "lightmap"): {"shadow_missing"},
    ("hard_grazing_shadow", "esm"): {"shadow_missing"},
    ("hard_depth_range", "lightmap"): {"acne"},
    ("hard_scale_milli", "lightmap"): {"shadow_missing"},
    ("hard_scale_huge", "lightmap"): None,
    ("hard_small_in_huge", "lightmap"): None,
}


@pytest.mark.slow
@pytest.mark.parametrize("name", _still_hard_scenes())
def test_the_other_techniques_raise_only_the_findings_their_behaviour_explains(ctx, name, tmp_path):
    """No false alarms from shadow_map, vsm, esm, csm (directional lights) and lightmap at
    their defaults: each (scene, technique) raises exactly the findings of
    :data:`EXPECTED_TECHNIQUE_FINDINGS`, and most none."""
    from shadowproof.raster.technique import TechniqueError

    scene = builtin(name, 160, 120)
    frame = reference_frame(scene)
    for k, light in enumerate(scene.lights):
        if light.is_area or frame.lights[k] is None:
            continue
        for technique in ("shadow_map", "vsm", "esm", "csm", "lightmap"):
            if technique == "csm" and light.type != "directional":
                continue
            expected = EXPECTED_TECHNIQUE_FINDINGS.get((name, technique), set())
            if expected is None:
                with pytest.raises(TechniqueError, match="bake points"):
                    render(ctx, scene, technique, light=k)
                continue
            result = render(ctx, scene, technique, light=k)
            seen = frame.hit & (result.primitive_id >= 0)
            path = tmp_path / f"{technique}{k}.exr"
            write_exr(path, np.where(seen, result.visibility, np.nan).astype(np.float32))
            codes, _ = _codes(scene, frame, external.ScoreInputs(visibility=path))
            assert codes == expected, (name, k, technique)
