"""Every malformed input, end to end through the command line: exit code 2, one line that
names the file, the key and the value, no traceback, and nothing written (issue 7)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from helpers import SMALL_SCENE
from scene_texts import MALFORMED, MESH_FILES, TRIANGLE_OBJ, write

from shadowproof.harness import cli
from shadowproof.harness.records.images import write_exr


def _one_line_error(capsys, argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("shadowproof: error: "), err
    assert "Traceback" not in err and "Traceback" not in out
    return lines[0]


@pytest.mark.parametrize("text, key, fragment", MALFORMED)
def test_malformed_scene_through_run(capsys, tmp_path, text, key, fragment):
    folder = tmp_path / "scenes"
    for name, content in MESH_FILES.items():
        write(folder / name, content)
    write(tmp_path / "outside.obj", TRIANGLE_OBJ)
    path = write(folder / "broken.toml", text)
    out = tmp_path / "out"
    line = _one_line_error(capsys, ["run", path, "-o", out])
    assert re.search(re.escape(f"{path}: {key}: ") + ".*" + re.escape(fragment), line), line
    assert not out.exists()


@pytest.fixture
def small_scene(tmp_path):
    path = tmp_path / "small_box.toml"
    path.write_text(SMALL_SCENE)
    return path


def test_resolution_too_large_for_memory(capsys, tmp_path, small_scene):
    small_scene.write_text(
        SMALL_SCENE.replace("resolution = [96, 72]", "resolution = [20000, 20000]")
    )
    line = _one_line_error(capsys, ["run", small_scene, "-o", tmp_path / "o"])
    assert "camera.resolution" in line and "20000" in line


def test_external_image_of_the_wrong_size(capsys, tmp_path, small_scene):
    image = tmp_path / "mine.exr"
    write_exr(image, np.ones((10, 12), np.float32))
    line = _one_line_error(
        capsys, ["score", "--scene", small_scene, "--visibility", image, "-o", tmp_path / "o"]
    )
    assert str(image) in line and "12x10" in line and "96x72" in line


@pytest.mark.parametrize("verb", ["report", "gate"])
@pytest.mark.parametrize(
    "content, message",
    [
        ("{broken", "corrupted results"),
        ('{"schema_version": 0, "cases": []}', "schema_version: 0 is not supported"),
    ],
)
def test_corrupted_or_old_results_given_to_report_and_gate(
    capsys, tmp_path, verb, content, message
):
    run = tmp_path / "run"
    run.mkdir()
    (run / "results.json").write_text(content)
    argv = [verb, run] + (["--baseline", run] if verb == "gate" else [])
    line = _one_line_error(capsys, argv)
    assert str(run / "results.json") in line and message in line
