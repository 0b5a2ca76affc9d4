"""``shadowproof score``: a visibility image rendered elsewhere, scored against the reference."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import OUTSIDE_SCENE as SCENE
from scipy import ndimage

from shadowproof import scenes
from shadowproof.harness import cli
from shadowproof.harness.interop import external
from shadowproof.harness.records.images import write_exr, write_png
from shadowproof.harness.records.results import read_results
from shadowproof.harness.scoring.error_classes import ErrorClass
from shadowproof.reference import Reference

#: The "1.5 px of a shadow edge or an outline" of the issue: scene-format's default edge
#: tolerance, the distance a one-pixel shift may move any edge (1 px) with slack.
SHIFT_REACH_PX = 1.5


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("external")
    path = root / "outside_box.toml"
    path.write_text(SCENE)
    scene = scenes.resolve_scene(str(path))
    frame = Reference(cache=None, pool=None).frame(scene)
    return root, path, scene, frame


ERROR_CLASSES = (
    ErrorClass.ACNE,
    ErrorClass.PETER_PANNING,
    ErrorClass.LIGHT_LEAK,
    ErrorClass.ALIASING,
    ErrorClass.MISREGISTRATION,
)


@pytest.mark.parametrize("light", [0, 1])
def test_reference_own_image_scores_zero_error(setup, light):
    root, _, scene, frame = setup
    image = root / f"reference{light}.exr"
    write_exr(image, frame.lights[light].visibility)
    values, classes, _ = external.score_image(scene, frame, light, image)
    assert values["scored_pixels"] > 1000
    assert values["error_pixels"] == 0 and values["agreement"] == 1.0
    assert values["geometry_mismatch"] == 0
    assert values["misregistration_pixels"] == 0  # a correct renderer is not misregistered
    assert values["shadow_offset_px"] < 0.05
    for name in (
        "false_shadow_rate",
        "false_lit_rate",
        "acne_rate",
        "aliasing_rate",
        "light_leak_rate",
        "peter_panning_rate",
    ):
        assert values[name] in (0.0, None)
    assert not np.isin(classes, ERROR_CLASSES).any()


def _discontinuities(scene, frame, light):
    """Pixels next to a change of what is seen: object outlines and visibility edges.

    The label of a pixel is (object seen or none, reference visibility); visibility 0 on
    faces turned away from the light counts too (the edge of an attached shadow).
    """
    objects = scene.camera_relative_soup().object_index
    seen = np.where(frame.hit, objects[np.maximum(frame.primitive_id, 0)], -1)
    vis = np.nan_to_num(frame.lights[light].visibility, nan=-1.0)
    label = seen * 4 + (vis + 1).astype(int)
    edge = np.zeros(label.shape, bool)
    edge[:, 1:] |= label[:, 1:] != label[:, :-1]
    edge[:, :-1] |= label[:, 1:] != label[:, :-1]
    edge[1:, :] |= label[1:, :] != label[:-1, :]
    edge[:-1, :] |= label[1:, :] != label[:-1, :]
    return edge


@pytest.mark.parametrize("light", [0, 1])
def test_one_pixel_shift_errs_only_near_shadow_edges_and_outlines(setup, light):
    root, _, scene, frame = setup
    shifted = np.full_like(frame.lights[light].visibility, np.nan)
    shifted[:, 1:] = frame.lights[light].visibility[:, :-1]  # one pixel to the right
    image = root / f"shifted{light}.exr"
    write_exr(image, shifted)
    values, classes, _ = external.score_image(scene, frame, light, image)
    errors = np.isin(classes, ERROR_CLASSES)
    assert values["error_pixels"] == errors.sum() > 0
    assert values["geometry_mismatch"] > 0  # sky shifted onto the cube's outline: not seen
    distance = ndimage.distance_transform_edt(~_discontinuities(scene, frame, light))
    assert distance[errors].max() <= SHIFT_REACH_PX
    assert errors.sum() < 0.05 * values["scored_pixels"]


def test_png_rgb_is_read_from_the_first_channel(setup):
    root, _, scene, frame = setup
    vis = np.nan_to_num(frame.lights[0].visibility)
    rgb = np.stack([vis * 255, np.zeros_like(vis), np.full_like(vis, 255)], axis=-1)
    image = root / "reference.png"
    write_png(image, rgb.astype(np.uint8))
    values, _, _ = external.score_image(scene, frame, 0, image)
    assert values["error_pixels"] == 0


def test_score_command_writes_results_in_the_run_schema(capsys, setup, tmp_path):
    root, path, _, frame = setup
    image = root / "reference0.exr"
    write_exr(image, frame.lights[0].visibility)
    out = tmp_path / "out"
    code = cli.main(["score", "--scene", str(path), "--visibility", str(image), "-o", str(out)])
    stdout = capsys.readouterr().out
    assert code == 0 and "error_pixels" in stdout and "results.json" in stdout
    results = read_results(out)
    (case,) = results["cases"]
    assert case["technique"] == "external" and case["id"].startswith("outside_box/light0/external-")
    assert case["metrics"]["error_pixels"] == 0
    for artifact in case["artifacts"].values():
        assert (out / artifact).is_file()
    json.dumps(results, allow_nan=False)
    # A scored outside render gates like any run.
    assert cli.main(["gate", str(out), "--baseline", str(out)]) == 0


def _bad(capsys, *argv):
    code = cli.main(["score", *map(str, argv)])
    err = capsys.readouterr().err
    (line,) = err.strip().splitlines()
    return code, line


def test_wrong_size_channels_values_and_light_are_clear_errors(capsys, setup, tmp_path):
    _, path, _, frame = setup
    small = tmp_path / "small.exr"
    write_exr(small, np.zeros((72, 96), np.float32))
    code, line = _bad(capsys, "--scene", path, "--visibility", small, "-o", tmp_path / "o")
    assert code == 2 and f"{small}: size: the image is 96x72" in line and "128x96" in line
    five = tmp_path / "five.exr"
    write_exr(five, np.zeros((96, 128, 5), np.float32))
    code, line = _bad(capsys, "--scene", path, "--visibility", five, "-o", tmp_path / "o")
    assert code == 2 and f"{five}: channels: the image has 5" in line
    shaded = tmp_path / "shaded.exr"
    write_exr(shaded, np.where(frame.hit, 3.0, np.nan).astype(np.float32))
    code, line = _bad(capsys, "--scene", path, "--visibility", shaded, "-o", tmp_path / "o")
    assert code == 2 and "visibility 3 is outside [0, 1]" in line
    good = tmp_path / "good.exr"
    write_exr(good, frame.lights[0].visibility)
    code, line = _bad(
        capsys, "--scene", path, "--visibility", good, "--light", 5, "-o", tmp_path / "o"
    )
    assert code == 2 and "--light 5 does not exist" in line
    code, line = _bad(capsys, "--scene", path, "--visibility", tmp_path / "none.exr")
    assert code == 2 and "no such image file" in line
    assert not (tmp_path / "o" / "results.json").exists()


def test_a_folder_of_outside_images_gets_its_report_and_front(setup, tmp_path, capsys):
    """Cases from `score` have no GPU time: the report and pareto still show them."""
    root, path, scene, frame = setup
    image = root / "for_report.exr"
    write_exr(image, frame.lights[0].visibility)
    out = tmp_path / "scored"
    assert (
        cli.main(
            [
                "score",
                "--scene",
                str(path),
                "--visibility",
                str(image),
                "--light",
                "0",
                "--name",
                "mine",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert cli.main(["report", str(out)]) == 0
    page = (out / "report" / "cases" / "0.html").read_text()
    assert "an outside renderer" in page
    assert cli.main(["pareto", str(out)]) == 0
    capsys.readouterr()
