"""Every built-in scene's export passes the Khronos glTF validator (npm ``gltf-validator``).

The validator is a JavaScript library; ``tests/gltf_validate.js`` runs its ``validateBytes``
on each file (external buffers included) and prints the reports as JSON. It is found through
``SHADOWPROOF_GLTF_VALIDATOR`` (the package folder, ``.../node_modules/gltf-validator``) or
at ``.ci/npm/node_modules/gltf-validator``, where ``.ci/run`` installs it with
``npm install --prefix .ci/npm gltf-validator@2.0.0-dev.3.10``. Missing, the test fails in CI
(``CI=true``) and is skipped elsewhere.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from shadowproof import scenes
from shadowproof.harness.interop.export import export_scene

REPO = Path(__file__).resolve().parents[1]
SCRIPT = Path(__file__).with_name("gltf_validate.js")
DEFAULT_VALIDATOR = REPO / ".ci" / "npm" / "node_modules" / "gltf-validator"


@pytest.fixture(scope="module")
def validate():
    """A function: glTF paths -> {path: the validator's report}."""
    validator = Path(os.environ.get("SHADOWPROOF_GLTF_VALIDATOR", DEFAULT_VALIDATOR))
    node = shutil.which("node")
    missing = [
        what
        for what, ok in (
            ("node on PATH", node is not None),
            (f"gltf-validator at {validator}", (validator / "package.json").is_file()),
        )
        if not ok
    ]
    if missing:
        message = (
            f"missing {' and '.join(missing)}: `npm install --prefix .ci/npm "
            "gltf-validator` or set SHADOWPROOF_GLTF_VALIDATOR to its package folder"
        )
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)

    def run(paths):
        done = subprocess.run(
            [node, str(SCRIPT), str(validator), *map(str, paths)],
            capture_output=True,
            text=True,
            check=True,
        )
        return {Path(k): v for k, v in json.loads(done.stdout)["reports"].items()}

    return run


def _issues(report) -> list[str]:
    return [
        f"{m['code']} at {m.get('pointer', '?')}: {m['message']}"
        for m in report["issues"]["messages"]
    ]


def test_every_builtin_scene_validates(tmp_path, validate):
    paths = []
    for name in scenes.builtin_scene_names():
        scene = scenes.load_builtin(name)
        paths.append(export_scene(scene, tmp_path / name)["gltf"])
        if name == "hard_offset_1e6":
            paths.append(export_scene(scene, tmp_path / "relative", camera_relative=True)["gltf"])
    reports = validate(paths)
    assert len(reports) == len(scenes.builtin_scene_names()) + 1
    for path, report in reports.items():
        issues = report["issues"]
        assert (
            issues["numErrors"],
            issues["numWarnings"],
            issues["numInfos"],
            issues["numHints"],
        ) == (0, 0, 0, 0), (path, _issues(report))
        # The buffer was read and checked, not only the JSON.
        (resource,) = report["info"]["resources"]
        assert resource["uri"] == path.with_suffix(".bin").name
        assert resource["byteLength"] == path.with_suffix(".bin").stat().st_size


def test_the_validator_sees_a_broken_export(tmp_path, validate):
    """The control: the same check fails on an export whose buffer lost a byte."""
    paths = export_scene(scenes.load_builtin("contact_box"), tmp_path)
    paths["bin"].write_bytes(paths["bin"].read_bytes()[:-1])
    (report,) = validate([paths["gltf"]]).values()
    assert report["issues"]["numErrors"] == 1
    assert [m["code"] for m in report["issues"]["messages"]] == ["BUFFER_BYTE_LENGTH_MISMATCH"]
