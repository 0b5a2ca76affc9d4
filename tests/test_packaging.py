"""The wheel installs one import name, and the tests run against the installed package."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

import pytest

from shadowproof import raster

REPO_NAMES = ("harness", "raster", "reference", "scenes", "reports")


@pytest.mark.skipif(
    os.environ.get("CI") != "true",
    reason="CI installs the wheel; a developer may use an editable install",
)
def test_tests_import_the_installed_package_in_ci():
    site = Path(sysconfig.get_paths()["purelib"]).resolve()
    assert Path(raster.__file__).resolve().is_relative_to(site), raster.__file__


def test_the_distribution_owns_one_top_level_name():
    """The installed distribution (not a source tree's egg-info) names ``shadowproof`` only."""
    site = sysconfig.get_paths()["purelib"]
    (dist,) = [
        d for d in metadata.distributions(path=[site]) if d.metadata["Name"] == "shadowproof"
    ]
    assert (dist.read_text("top_level.txt") or "").split() == ["shadowproof"]
    editable = any(str(f).startswith("__editable__") for f in dist.files or ())
    for path in dist.files or ():
        first = path.parts[0]
        assert (
            first == "shadowproof"
            or first.startswith("shadowproof-")
            or (editable and first.startswith("__editable__"))
            or first == ".."
        ), path


def test_generic_names_are_not_importable_from_elsewhere(tmp_path):
    """Outside the repository, ``import harness`` (and the other folder names) fails."""
    code = (
        "import importlib.util, sys; "
        f"print([n for n in {REPO_NAMES!r} if importlib.util.find_spec(n) is not None])"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "[]"


def test_package_data_is_installed():
    from shadowproof.raster.programs import SHADER_DIR
    from shadowproof.reports.html import STATIC_DIR, TEMPLATE_DIR
    from shadowproof.scenes import BUILTIN_DIR

    assert (SHADER_DIR / "lib" / "light_space.glsl").is_file()
    assert (TEMPLATE_DIR / "index.html.j2").is_file() and (STATIC_DIR / "report.js").is_file()
    assert len(list(BUILTIN_DIR.glob("*.toml"))) >= 34
    assert importlib.util.find_spec("shadowproof.scenes.meshes") is not None
