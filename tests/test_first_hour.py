"""The README's first hour runs as written: a newcomer's scene (the one
docs/scene-format.md explains), a run, a baseline, a change, a gate that fails on it, and
the report, each command in a fresh folder with the exit code the README says."""

from __future__ import annotations

import re
import shlex

import pytest
from helpers import docs_block, run_docs_commands

FIRST_HOUR = docs_block("README.md", "<!-- first-hour: runs -->", "sh")


def test_the_first_hour_has_its_five_steps():
    steps = [line.partition("#") for line in FIRST_HOUR.strip().splitlines()]
    assert [shlex.split(command)[1] for command, _, _ in steps] == [
        "run",
        "gate",
        "run",
        "gate",
        "report",
    ]
    assert ["exit 1" in comment for _, _, comment in steps] == [False, False, False, True, False]


@pytest.mark.slow
def test_the_readme_first_hour_runs_as_written(tmp_path):
    scene = docs_block("docs/scene-format.md", "<!-- example: loads -->", "toml")
    (tmp_path / "my_first_scene.toml").write_text(scene)
    runs = run_docs_commands(FIRST_HOUR, tmp_path)
    gate = runs[3]
    assert "result: REGRESSION" in gate.stdout
    assert re.search(r"WORSE .* peter_panning_rate", gate.stdout), gate.stdout
    assert (tmp_path / "baseline.json").is_file()
    page = (tmp_path / "after" / "report" / "index.html").read_text()
    assert "my_first_scene" in page
