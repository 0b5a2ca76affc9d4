"""examples/pyrender_score.py end to end: export, pyrender on EGL, ``shadowproof score``.

Pinned on llvmpipe (LLVM 15, pyrender-maintained 1.0.1): contact_box, light 0, agreement
0.994429 and no geometry mismatch. pyrender's directional shadow map spans twice the scene's
diagonal at 2048 texels with PCF, so its errors are at the shadow's outline (light leak and
false lit), not misregistration: a camera off by a pixel would show geometry mismatches
along every silhouette.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from shadowproof.harness import cli

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pyrender_score.py"

#: pyrender's shadow map misses the reference at under 1% of the pixels (0.56% measured).
PYRENDER_AGREEMENT = 0.99


@pytest.mark.slow
def test_pyrender_example_scores(tmp_path, capsys):
    assert cli.main(["export", "--scene", "contact_box", "-o", str(tmp_path / "exp")]) == 0
    env = dict(os.environ, PYOPENGL_PLATFORM="egl")
    subprocess.run([sys.executable, str(EXAMPLE), str(tmp_path / "exp"), "--light", "0",
                    "-o", str(tmp_path / "r")], check=True, capture_output=True, env=env)
    assert {p.name for p in (tmp_path / "r").iterdir()} == {
        "on.png", "off.png", "on.exr", "off.exr", "visibility.exr"}
    assert cli.main(["score", "--scene", "contact_box", "--visibility",
                     str(tmp_path / "r" / "visibility.exr"), "--light", "0",
                     "-o", str(tmp_path / "scored")]) == 0
    capsys.readouterr()
    (case,) = json.loads((tmp_path / "scored" / "results.json").read_text())["cases"]
    assert case["metrics"]["geometry_mismatch"] == 0
    assert case["metrics"]["agreement"] >= PYRENDER_AGREEMENT
    assert case["metrics"]["reference_shadow_pixels"] > 0
