"""``shadowproof score`` v1.1: what engines produce, and the diagnostics of wrong input.

All images are built from the reference of a small cube scene (128x96) so that the right
answer is known: a shadowed/unshadowed pair is ``S * V`` and ``S`` for a shading ``S``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import LIGHT_DIRECTIONAL, LIGHT_SPOT, OUTSIDE_SCENE, cube_scene_toml
from scipy import ndimage

from shadowproof import scenes
from shadowproof.harness import cli
from shadowproof.harness.interop.external import Transfer
from shadowproof.harness.records.images import write_exr, write_png
from shadowproof.harness.records.results import read_results
from shadowproof.reference import Reference

#: Metrics of the two routes agree to this ("within 1e-6" of the issue).
SAME = 1e-6


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("score_inputs")
    path = root / "outside_box.toml"
    path.write_text(OUTSIDE_SCENE)
    scene = scenes.resolve_scene(str(path))
    frame = Reference(cache=None, pool=None).frame(scene)
    assert cli.main(["export", "--scene", str(path), "-o", str(root / "exported")]) == 0
    return root, path, scene, frame


def _shading(frame):
    """A Lambert-like shading in [0.2, 0.9] that varies across the image."""
    h, w = frame.hit.shape
    rows, cols = np.indices((h, w))
    return 0.2 + 0.7 * (0.5 + 0.5 * np.sin(cols / 9.0) * np.cos(rows / 7.0))


def _soft_visibility(frame, light=0):
    """The reference blurred by 1.2 px: fractional values along edges, as PCF gives."""
    vis = np.nan_to_num(frame.lights[light].visibility)
    return np.clip(ndimage.gaussian_filter(vis, 1.2), 0.0, 1.0)


def _srgb_png(path, linear, alpha=None):
    code = np.round(
        np.where(
            linear <= 0.0031308,
            12.92 * linear,
            1.055 * np.power(np.maximum(linear, 0.0), 1 / 2.4) - 0.055,
        )
        * 255
    )
    channels = [code] * 3 + ([np.round(alpha * 255)] if alpha is not None else [])
    rgb = np.stack(channels, axis=-1).astype(np.uint8)
    write_png(path, rgb)


def _score(capsys, *argv):
    code = cli.main(["score", *map(str, argv)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _case(out, light=0, name=None):
    cases = read_results(out)["cases"]
    if name is None:
        (case,) = [c for c in cases if c["light"] == light]
        return case
    (case,) = [c for c in cases if c["id"].endswith(f"light{light}/external-{name}")]
    return case


def test_srgb_pair_gives_the_metrics_of_the_hand_linearised_ratio(capsys, setup, tmp_path):
    """The issue's "done when": on.png / off.png in sRGB, --transfer srgb --export-dir,
    against the ratio linearised by hand and scored as a visibility."""
    root, path, _, frame = setup
    shade, vis = _shading(frame), _soft_visibility(frame)
    on, off = tmp_path / "on.png", tmp_path / "off.png"
    _srgb_png(on, shade * vis)
    _srgb_png(off, shade)
    by_hand = tmp_path / "ratio.exr"
    decode = Transfer("srgb").decode
    from shadowproof.harness.records.images import read_image

    ratio = decode(read_image(on)[:, :, 0]) / decode(read_image(off)[:, :, 0])
    write_exr(by_hand, np.where(frame.hit, np.clip(ratio, 0, 1), np.nan).astype(np.float32))
    # PNGs without alpha say nothing of coverage; the hand ratio's NaN sky does: give the
    # pair the same coverage through a mask image.
    mask = tmp_path / "mask.png"
    write_png(mask, (frame.hit * 255).astype(np.uint8))
    code, out, _ = _score(
        capsys,
        "--scene",
        path,
        "--export-dir",
        root / "exported",
        "--shadowed",
        on,
        "--unshadowed",
        off,
        "--transfer",
        "srgb",
        "--coverage",
        mask,
        "--name",
        "pair",
        "-o",
        tmp_path / "o",
    )
    assert code == 0 and "shadow recall" in out
    code, _, _ = _score(
        capsys, "--scene", path, "--visibility", by_hand, "--name", "hand", "-o", tmp_path / "o"
    )
    assert code == 0
    pair, hand = _case(tmp_path / "o", name="pair"), _case(tmp_path / "o", name="hand")
    assert pair["id"] == "outside_box/light0/external-pair"
    assert set(pair["metrics"]) == set(hand["metrics"])
    for name, value in hand["metrics"].items():
        assert pair["metrics"][name] == pytest.approx(value, abs=SAME, nan_ok=False), name
    assert hand["metrics"]["error_pixels"] > 0  # the blur's edges: something to agree on
    # The trap of the issue: the same pair read without linearising lights more shadow.
    code, _, _ = _score(
        capsys,
        "--scene",
        path,
        "--shadowed",
        on,
        "--unshadowed",
        off,
        "--transfer",
        "linear",
        "--coverage",
        mask,
        "--name",
        "raw",
        "-o",
        tmp_path / "o",
    )
    raw = _case(tmp_path / "o", name="raw")
    assert raw["metrics"]["false_lit_rate"] > hand["metrics"]["false_lit_rate"]


def test_png_pair_defaults_to_srgb(capsys, setup, tmp_path):
    _, path, _, frame = setup
    shade, vis = _shading(frame), _soft_visibility(frame)
    on, off = tmp_path / "on.png", tmp_path / "off.png"
    _srgb_png(on, shade * vis)
    _srgb_png(off, shade)
    for transfer, name in ((None, "default"), ("srgb", "srgb")):
        extra = ["--transfer", transfer] if transfer else []
        assert (
            _score(
                capsys,
                "--scene",
                path,
                "--shadowed",
                on,
                "--unshadowed",
                off,
                *extra,
                "--name",
                name,
                "-o",
                tmp_path / "o",
            )[0]
            == 0
        )
    assert (
        _case(tmp_path / "o", name="default")["metrics"]
        == _case(tmp_path / "o", name="srgb")["metrics"]
    )


def test_alpha_coverage_is_counted_both_ways(capsys, setup, tmp_path):
    """Alpha 0 on 40 hit pixels (missing) and 1 on 30 sky pixels (extra)."""
    _, path, _, frame = setup
    shade, vis = _shading(frame), np.nan_to_num(frame.lights[0].visibility)
    alpha = frame.hit.astype(float)
    hit_rows, hit_cols = np.nonzero(frame.hit)
    sky_rows, sky_cols = np.nonzero(~frame.hit)
    alpha[hit_rows[:40], hit_cols[:40]] = 0.0
    alpha[sky_rows[:30], sky_cols[:30]] = 1.0
    on, off = tmp_path / "on.png", tmp_path / "off.png"
    _srgb_png(on, shade * vis, alpha)
    _srgb_png(off, shade, alpha)
    code, out, _ = _score(
        capsys,
        "--scene",
        path,
        "--shadowed",
        on,
        "--unshadowed",
        off,
        "--coverage",
        "alpha",
        "-o",
        tmp_path / "o",
    )
    assert code == 0
    m = _case(tmp_path / "o")["metrics"]
    assert m["coverage_missing_pixels"] == 40 and m["coverage_extra_pixels"] == 30
    assert m["coverage_mismatch"] == 70
    assert m["geometry_mismatch"] <= 40  # of those 40, the ones that would be scored


def test_flipped_image_is_diagnosed(capsys, setup, tmp_path):
    _, path, _, frame = setup
    for axis, how in ((0, "vertically"), (1, "horizontally")):
        image = tmp_path / f"flipped{axis}.exr"
        write_exr(image, np.flip(frame.lights[0].visibility, axis).copy())
        code, out, _ = _score(
            capsys, "--scene", path, "--visibility", image, "-o", tmp_path / f"o{axis}"
        )
        assert code == 0
        (warning,) = [
            w for w in _case(tmp_path / f"o{axis}")["diagnostics"]["warnings"] if "flipped" in w
        ]
        assert f"looks flipped {how}" in warning and f"warning: {warning}" in out
    # The right image gets no such warning.
    image = tmp_path / "right.exr"
    write_exr(image, frame.lights[0].visibility)
    assert _score(capsys, "--scene", path, "--visibility", image, "-o", tmp_path / "ok")[0] == 0
    assert _case(tmp_path / "ok")["diagnostics"]["warnings"] == []


def test_wrong_scene_image_is_refused(capsys, setup, tmp_path):
    """An image of another scene (the same cube on a slab 20 units wide, not 6): exit 2."""
    _, path, _, _ = setup
    other = tmp_path / "other.toml"
    other.write_text(
        cube_scene_toml(
            "outside_box",
            resolution=(128, 96),
            lights=(LIGHT_DIRECTIONAL, LIGHT_SPOT),
            ground_size=20.0,
        )
    )
    other_scene = scenes.resolve_scene(str(other))
    other_frame = Reference(cache=None, pool=None).frame(other_scene)
    image = tmp_path / "other.exr"
    write_exr(image, other_frame.lights[0].visibility)
    code, _, err = _score(capsys, "--scene", path, "--visibility", image, "-o", tmp_path / "o")
    (line,) = err.strip().splitlines()
    assert code == 2 and f"{image}: coverage:" in line and "not an image of scene" in line
    assert not (tmp_path / "o" / "results.json").exists()


def test_shaded_colour_is_diagnosed(capsys, setup, tmp_path):
    _, path, _, frame = setup
    image = tmp_path / "shaded.exr"
    shaded = _shading(frame) * np.nan_to_num(frame.lights[0].visibility)
    write_exr(image, np.where(frame.hit, shaded, np.nan).astype(np.float32))
    code, out, _ = _score(capsys, "--scene", path, "--visibility", image, "-o", tmp_path / "o")
    assert code == 0
    (warning,) = [
        w for w in _case(tmp_path / "o")["diagnostics"]["warnings"] if "shaded colour" in w
    ]
    assert "looks like a shaded colour, not a visibility" in warning


def test_brighter_shadowed_picture_is_clipped_with_a_warning(capsys, setup, tmp_path):
    _, path, _, frame = setup
    shade = _shading(frame)
    on, off = tmp_path / "on.exr", tmp_path / "off.exr"
    write_exr(on, np.where(frame.hit, 1.5 * shade, np.nan).astype(np.float32))
    write_exr(off, np.where(frame.hit, shade, np.nan).astype(np.float32))
    assert (
        _score(
            capsys, "--scene", path, "--shadowed", on, "--unshadowed", off, "-o", tmp_path / "o"
        )[0]
        == 0
    )
    warnings = _case(tmp_path / "o")["diagnostics"]["warnings"]
    assert any("brighter than in" in w and "clipped to 1" in w for w in warnings)


def test_missing_shadow_warns_and_fails_the_default_gate(capsys, setup, tmp_path):
    """No shadow drawn at all: agreement stays high, recall is 0, the gate fails on it."""
    _, path, _, frame = setup
    right, none = tmp_path / "right.exr", tmp_path / "none.exr"
    write_exr(right, frame.lights[0].visibility)
    lit = np.where(frame.hit, np.where(frame.lights[0].receives, 1.0, 0.0), np.nan)
    write_exr(none, lit.astype(np.float32))
    assert (
        _score(
            capsys, "--scene", path, "--visibility", right, "--name", "r", "-o", tmp_path / "base"
        )[0]
        == 0
    )
    code, out, _ = _score(
        capsys, "--scene", path, "--visibility", none, "--name", "r", "-o", tmp_path / "run"
    )
    assert code == 0
    m = _case(tmp_path / "run")["metrics"]
    assert m["shadow_recall"] == 0.0 and m["iou"] == 0.0 and m["agreement"] > 0.8
    assert "shadow missing: the picture draws 0.0 % of the reference's shadow" in out
    code = cli.main(["gate", str(tmp_path / "run"), "--baseline", str(tmp_path / "base")])
    gate_out = capsys.readouterr().out
    assert code == 1
    assert any("WORSE" in line and "shadow_recall" in line for line in gate_out.splitlines())
    assert any("WORSE" in line and " iou " in f" {line} " for line in gate_out.splitlines())


def test_names_add_cases_and_replace_is_explicit(capsys, setup, tmp_path):
    _, path, _, frame = setup
    image = tmp_path / "v.exr"
    write_exr(image, frame.lights[0].visibility)
    out = tmp_path / "o"
    assert _score(capsys, "--scene", path, "--visibility", image, "--name", "a", "-o", out)[0] == 0
    assert _score(capsys, "--scene", path, "--visibility", image, "--name", "b", "-o", out)[0] == 0
    ids = sorted(c["id"] for c in read_results(out)["cases"])
    assert ids == ["outside_box/light0/external-a", "outside_box/light0/external-b"]
    before = (out / "results.json").read_text()
    code, _, err = _score(capsys, "--scene", path, "--visibility", image, "--name", "a", "-o", out)
    assert code == 2 and "'outside_box/light0/external-a' exists" in err and "--replace" in err
    assert (out / "results.json").read_text() == before  # nothing lost
    assert (
        _score(
            capsys, "--scene", path, "--visibility", image, "--name", "a", "--replace", "-o", out
        )[0]
        == 0
    )
    assert len(read_results(out)["cases"]) == 2
    code, _, err = _score(
        capsys, "--scene", path, "--visibility", image, "--name", "a b", "-o", out
    )
    assert code == 2 and "--name: 'a b'" in err


def test_several_lights_in_one_call(capsys, setup, tmp_path):
    _, path, _, frame = setup
    images = []
    for light in (0, 1):
        images.append(tmp_path / f"v{light}.exr")
        write_exr(images[-1], frame.lights[light].visibility)
    code, out, _ = _score(
        capsys,
        "--scene",
        path,
        "--visibility",
        images[0],
        "--light",
        0,
        "--visibility",
        images[1],
        "--light",
        1,
        "--name",
        "both",
        "-o",
        tmp_path / "o",
    )
    assert code == 0
    cases = read_results(tmp_path / "o")["cases"]
    assert [c["id"] for c in cases] == [
        "outside_box/light0/external-both",
        "outside_box/light1/external-both",
    ]
    assert all(c["metrics"]["error_pixels"] == 0 for c in cases)
    code, _, err = _score(
        capsys,
        "--scene",
        path,
        "--visibility",
        images[0],
        "--light",
        0,
        "--light",
        1,
        "-o",
        tmp_path / "o2",
    )
    assert code == 2 and "2 --light but 1 image(s)" in err


def test_export_dir_refuses_another_version_of_the_scene(capsys, setup, tmp_path):
    root, path, _, frame = setup
    image = tmp_path / "v.exr"
    write_exr(image, frame.lights[0].visibility)
    changed = tmp_path / "outside_box.toml"
    changed.write_text(OUTSIDE_SCENE.replace("[0.9, 0.35, -0.7]", "[0.8, 0.35, -0.7]"))
    code, _, err = _score(
        capsys,
        "--scene",
        changed,
        "--export-dir",
        root / "exported",
        "--visibility",
        image,
        "-o",
        tmp_path / "o",
    )
    (line,) = err.strip().splitlines()
    assert code == 2 and "camera.json: content_hash:" in line and "re-export" in line
    code, _, err = _score(
        capsys, "--export-dir", root / "exported", "--visibility", image, "-o", tmp_path / "o"
    )
    assert code == 2 and "not a built-in scene; pass its file with --scene" in err
    camera = json.loads((root / "exported" / "camera.json").read_text())
    assert camera["scene"] == "outside_box"


def test_edge_tolerance_and_texel_footprint(capsys, setup, tmp_path):
    """A one-pixel shift: aliasing within 1.5 px, none with --edge-tolerance-px 0; a 4 px
    footprint widens the tolerance to 4 px; --shadow-map gives texel coordinates."""
    _, path, _, frame = setup
    shifted = np.full_like(frame.lights[0].visibility, np.nan)
    shifted[:, 1:] = frame.lights[0].visibility[:, :-1]
    image = tmp_path / "shifted.exr"
    write_exr(image, shifted)
    runs = {
        "default": [],
        "zero": ["--edge-tolerance-px", 0],
        "wide": ["--edge-tolerance-px", 0, "--texel-footprint-px", 4],
        "map": ["--shadow-map", "resolution=512"],
    }
    for name, extra in runs.items():
        assert (
            _score(
                capsys,
                "--scene",
                path,
                "--visibility",
                image,
                *extra,
                "--name",
                name,
                "-o",
                tmp_path / "o",
            )[0]
            == 0
        )
    m = {name: _case(tmp_path / "o", name=name)["metrics"] for name in runs}
    # Errors at the cube's outline (sky shifted onto it) are no shadow edge's: not aliasing.
    assert 0 < m["default"]["aliasing_pixels"] < m["default"]["error_pixels"]
    assert m["zero"]["aliasing_pixels"] == 0
    assert m["zero"]["error_pixels"] == m["wide"]["error_pixels"] == m["default"]["error_pixels"]
    assert m["wide"]["aliasing_pixels"] > m["default"]["aliasing_pixels"]
    assert m["map"]["shadow_offset_du_texels"] is not None
    assert m["default"]["shadow_offset_du_texels"] is None
    code, _, err = _score(
        capsys,
        "--scene",
        path,
        "--visibility",
        image,
        "--shadow-map",
        "size=5",
        "-o",
        tmp_path / "o",
    )
    assert code == 2 and "--shadow-map: 'size=5'" in err


def test_export_dir_of_another_scene_names_the_scene_to_pass(capsys, setup, tmp_path):
    """An export of outside_box scored with --scene spot_light: not "another version,
    re-export", but the scene the export is of."""
    root, _, _, frame = setup
    image = tmp_path / "v.exr"
    write_exr(image, frame.lights[0].visibility)
    code, _, err = _score(
        capsys,
        "--scene",
        "spot_light",
        "--export-dir",
        root / "exported",
        "--visibility",
        image,
        "-o",
        tmp_path / "o",
    )
    (line,) = err.strip().splitlines()
    assert code == 2 and "camera.json: scene: the export is of scene 'outside_box'" in line
    assert "pass --scene outside_box" in line and "re-export" not in line
