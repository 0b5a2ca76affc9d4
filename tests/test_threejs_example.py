"""examples/threejs end to end: export, three.js r187 in Debian's headless Chromium
(WebGL through SwiftShader), ``shadowproof score``.

Needs ``npm install --prefix examples/threejs three@0.187.0`` (not in the repository) and
``/usr/bin/chromium``; skipped without them. Pinned on this machine (three.js r187,
Chromium's SwiftShader, PCFShadowMap, mapSize 2048, light 0, float render targets):

- contact_box, bias 0, the directional shadow camera set from camera.json's
  ``shadow_bounds``: agreement 0.999712, shadow recall 0.997664, no acne (the closed ground
  and cube are single-sided, so three.js draws their back faces into the map), no
  misregistration (offset 0.11 px). three.js' default shadow camera (+-5, near 0.5) holds
  all of the cube's vertices and none of the 28-unit ground's; the export's holds all.
- mesh_on_plane, bias 0: the ground quad is open, so double-sided, and both its faces go
  into the map: acne on 41 % of the scored pixels (agreement 0.6118); bias -0.0005 removes
  it (agreement 0.998473, acne 2e-5).
The camera three.js builds from the glTF matches camera.json's matrices to 2e-15.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shadowproof.harness import cli
from shadowproof.harness.testing import ShadowTolerances, assert_shadows

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "threejs"
CHROMIUM = Path("/usr/bin/chromium")

#: CI installs three.js (.ci/run: `npm ci --prefix examples/threejs`) and Chromium, so there
#: a missing one fails; elsewhere the example is skipped with the command that installs it.
_MISSING = [
    what
    for what, there in (
        (
            "three.js (npm ci --prefix examples/threejs)",
            (EXAMPLE / "node_modules" / "three").is_dir(),
        ),
        (f"Chromium at {CHROMIUM}", CHROMIUM.exists()),
    )
    if not there
]
if _MISSING and os.environ.get("CI") == "true":
    raise RuntimeError(f"the three.js example test needs {', '.join(_MISSING)}")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(bool(_MISSING), reason=f"not installed: {', '.join(_MISSING)}"),
]

#: three.js with the export's bounds at bias 0: under 0.1 % of the pixels wrong (0.029 %
#: measured), over 99 % of the reference's shadow drawn (99.77 % measured), no acne.
THREEJS = ShadowTolerances(
    min_agreement=0.999,
    min_shadow_recall=0.99,
    max_geometry_mismatch=0,
    max_coverage_mismatch=50,
    max_misregistration_rate=0.0,
    max_rates={"acne_rate": 0.0},
)
#: A small bias (-0.0005) on mesh_on_plane: 0.9985 agreement measured.
BIASED = ShadowTolerances(
    min_agreement=0.998, min_shadow_recall=0.97, max_rates={"acne_rate": 1e-4}
)
#: three.js composes the camera's world matrix in float64 from the glTF's node matrices.
SAME_MATRIX = 1e-12


def drive(export: Path, out: Path, *extra: str) -> dict:
    subprocess.run(
        [
            sys.executable,
            str(EXAMPLE / "drive.py"),
            str(export),
            "--light",
            "0",
            "-o",
            str(out),
            *extra,
        ],
        check=True,
        capture_output=True,
        timeout=600,
    )
    return json.loads((out / "render.json").read_text())


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("threejs")
    for scene in ("contact_box", "mesh_on_plane"):
        assert cli.main(["export", "--scene", scene, "-o", str(root / scene)]) == 0
    return root


def test_threejs_contact_box_scores_and_sees_the_scene(exported, tmp_path):
    render = drive(exported / "contact_box", tmp_path)
    assert render["revision"] == "187"
    metrics = assert_shadows(
        "contact_box",
        shadowed=tmp_path / "on.exr",
        unshadowed=tmp_path / "off.exr",
        coverage="alpha",
        tolerances=THREEJS,
    )
    assert metrics["reference_shadow_pixels"] > 0 and metrics["shadow_offset_px"] < 0.5
    # three.js' default shadow camera holds the cube but not the ground; the export's all.
    defaults = render["defaults"]["caster_vertices_in_shadow_camera"]
    used = render["used"]["caster_vertices_in_shadow_camera"]
    assert defaults == {"ground": {"inside": 0, "total": 36}, "cube": {"inside": 36, "total": 36}}
    assert used == {"ground": {"inside": 36, "total": 36}, "cube": {"inside": 36, "total": 36}}
    assert render["defaults"]["shadow_camera"]["near"] == 0.5
    camera = json.loads((exported / "contact_box" / "camera.json").read_text())
    radius = camera["lights"][0]["shadow_bounds"]["radius"]
    assert render["used"]["shadow_camera"]["far"] == pytest.approx(2 * radius, abs=1e-12)
    world = np.array(render["camera_matrix_world"]).reshape(4, 4).T  # three.js: column-major
    expected = np.array(camera["gltf_from_scene"]) @ np.linalg.inv(camera["view_matrix"])
    np.testing.assert_allclose(world, expected, rtol=0, atol=SAME_MATRIX)


def test_threejs_double_sided_ground_has_acne_until_biased(exported, tmp_path):
    drive(exported / "mesh_on_plane", tmp_path / "b0")
    unbiased = assert_shadows(
        "mesh_on_plane",
        shadowed=tmp_path / "b0" / "on.exr",
        unshadowed=tmp_path / "b0" / "off.exr",
        coverage="alpha",
        tolerances=ShadowTolerances(min_agreement=0.0),
    )
    assert unbiased["acne_rate"] > 0.3 and unbiased["agreement"] < 0.7
    drive(exported / "mesh_on_plane", tmp_path / "b1", "--bias=-0.0005")
    assert_shadows(
        "mesh_on_plane",
        shadowed=tmp_path / "b1" / "on.exr",
        unshadowed=tmp_path / "b1" / "off.exr",
        coverage="alpha",
        tolerances=BIASED,
    )
