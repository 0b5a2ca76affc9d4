"""examples/pyrender_score.py end to end: export, pyrender on EGL, ``shadowproof score``.

Pinned on llvmpipe (LLVM 15, pyrender-maintained 1.0.1), contact_box, light 0, linearised
(pyrender's fragment shader ends in ``pow(c, 1 / 2.2)``; the example undoes it): agreement
0.996503, shadow recall 0.918914, no geometry mismatch, and misregistration: pyrender's
stock directional map (2048 texels over twice the scene's diagonal, PCF) draws the shadow
displaced by (-5.41, -2.51) px, towards the caster, and 0.32 % of the scored pixels are
that displacement. A camera off by a pixel would show geometry mismatches along every
silhouette instead. Unlinearised (the first wave's figures) agreement read 0.994429.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from shadowproof.harness import cli
from shadowproof.harness.records.results import read_results
from shadowproof.harness.testing import ShadowAssertionError, ShadowTolerances, assert_shadows

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pyrender_score.py"

#: pyrender's shadow map misses the reference at under 1 % of the pixels (0.35 % measured)
#: and draws over 85 % of the reference's shadow (91.9 % measured).
PYRENDER = ShadowTolerances(
    min_agreement=0.99, min_shadow_recall=0.85, max_geometry_mismatch=0, max_coverage_mismatch=500
)
#: The two routes (linear EXR ratio, gamma-encoded PNG pair) agree to this.
SAME = 1e-6


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    root = tmp_path_factory.mktemp("pyrender")
    assert cli.main(["export", "--scene", "contact_box", "-o", str(root / "exp")]) == 0
    env = dict(os.environ, PYOPENGL_PLATFORM="egl")
    subprocess.run(
        [sys.executable, str(EXAMPLE), str(root / "exp"), "--light", "0", "-o", str(root / "r")],
        check=True,
        capture_output=True,
        env=env,
    )
    return root


@pytest.mark.slow
def test_pyrender_example_scores(rendered, capsys):
    r = rendered / "r"
    assert {p.name for p in r.iterdir()} == {
        "on.png",
        "off.png",
        "on.exr",
        "off.exr",
        "visibility.exr",
    }
    exr = assert_shadows("contact_box", visibility=r / "visibility.exr", tolerances=PYRENDER)
    png = assert_shadows(
        "contact_box",
        shadowed=r / "on.png",
        unshadowed=r / "off.png",
        transfer="gamma:2.2",
        coverage="alpha",
        tolerances=PYRENDER,
    )
    for name, value in exr.items():
        if name != "warnings" and not name.startswith("coverage"):
            assert png[name] == pytest.approx(value, abs=SAME), name
    # pyrender's stock filter: misregistration, with its offset.
    assert png["misregistration_pixels"] > 0 and png["misregistration_rate"] > 1e-3
    assert png["shadow_offset_px"] > 1.5 and png["shadow_offset_dx_px"] < 0
    assert any(w.startswith("misregistration: the shadow is displaced") for w in png["warnings"])
    assert png["reference_shadow_pixels"] > 0 and png["geometry_mismatch"] == 0
    # The same through the CLI, into a run that gates like any other.
    assert (
        cli.main(
            [
                "score",
                "--export-dir",
                str(rendered / "exp"),
                "--shadowed",
                str(r / "on.png"),
                "--unshadowed",
                str(r / "off.png"),
                "--transfer",
                "gamma:2.2",
                "--coverage",
                "alpha",
                "--name",
                "pyrender",
                "-o",
                str(rendered / "scored"),
            ]
        )
        == 0
    )
    assert "misregistration" in capsys.readouterr().out
    (case,) = read_results(rendered / "scored")["cases"]
    assert case["id"] == "contact_box/light0/external-pyrender"
    assert case["metrics"]["agreement"] == pytest.approx(png["agreement"], abs=SAME)


@pytest.mark.slow
def test_a_broken_bound_names_the_metric_and_writes_the_images(rendered, tmp_path):
    r = rendered / "r"
    strict = ShadowTolerances(min_agreement=0.9999, max_misregistration_rate=0.0)
    with pytest.raises(
        ShadowAssertionError,
        match=r"agreement = 0\.99\d+, needs >= 0\.9999; "
        r"misregistration_rate = [0-9.e-]+, needs <= 0",
    ) as caught:
        assert_shadows(
            "contact_box",
            visibility=r / "visibility.exr",
            tolerances=strict,
            out_dir=tmp_path / "failed",
        )
    for name in ("reference_visibility.exr", "technique_visibility.exr", "error_classes.png"):
        assert (tmp_path / "failed" / name).is_file()
        assert str(tmp_path / "failed" / name) in str(caught.value)
    assert caught.value.metrics["agreement"] < 0.9999


def test_the_fixture_writes_into_tmp_path(shadowproof_shadows, tmp_path):
    """The pytest11 plugin's fixture, on an image that must fail: a blank (all lit) one."""
    import numpy as np
    from helpers import OUTSIDE_SCENE

    from shadowproof.harness.records.images import write_exr

    scene = tmp_path / "outside_box.toml"
    scene.write_text(OUTSIDE_SCENE)
    blank = tmp_path / "blank.exr"
    write_exr(blank, np.ones((96, 128), np.float32))
    with pytest.raises(ShadowAssertionError, match=r"shadow_recall = 0, needs >= 0\.9"):
        shadowproof_shadows(str(scene), visibility=blank)
    assert (tmp_path / "shadowproof" / "error_classes.png").is_file()


def _example(export_dir, out):
    env = dict(os.environ, PYOPENGL_PLATFORM="egl")
    return subprocess.run(
        [sys.executable, str(EXAMPLE), str(export_dir), "-o", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (
            "truncated_buffer",
            r"contact_box\.gltf: buffers\[0\]\.uri: .contact_box\.bin. holds 100 bytes",
        ),
        ("gltf_outside", r"camera\.json: gltf: '\.\./contact_box\.gltf' is not a \.gltf file name"),
        ("camera_not_json", r"camera\.json: cannot read camera\.json"),
    ],
)
def test_a_damaged_export_is_one_line_and_exit_2(tmp_path, damage, message):
    """The example reads an export as shadowproof reads one: the glTF is checked before
    trimesh reads it and camera.json is bounded and parsed strictly, so a damaged or
    hostile export is one line naming the file and the key, exit 2, nothing rendered."""
    import json
    import re

    exp = tmp_path / "exp"
    assert cli.main(["export", "--scene", "contact_box", "-o", str(exp)]) == 0
    if damage == "truncated_buffer":
        blob = exp / "contact_box.bin"
        blob.write_bytes(blob.read_bytes()[:100])
    elif damage == "gltf_outside":
        camera = json.loads((exp / "camera.json").read_text())
        (exp / "camera.json").write_text(json.dumps(dict(camera, gltf="../contact_box.gltf")))
    else:
        (exp / "camera.json").write_text("{not json")
    done = _example(exp, tmp_path / "r")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pyrender_score: error: "), done.stderr
    assert re.search(message, lines[0]), lines[0]
    assert not (tmp_path / "r").exists()
