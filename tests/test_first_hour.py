"""The README's first hour runs as written: a newcomer's scene (the one
docs/scene-format.md explains), a run, a baseline, a change, a gate that fails on it, and
the report, each command in a fresh folder with the exit code the README says."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The console script of the interpreter running the tests (the project's venv).
SCRIPT = Path(sys.executable).with_name("shadowproof")


def _block(text: str, marker: str, fence: str) -> str:
    """The fenced block right after ``marker``."""
    rest = text.split(marker, 1)[1]
    match = re.search(rf"```{fence}\n(.*?)```", rest, re.S)
    assert match, marker
    return match.group(1)


def _steps() -> list[tuple[list[str], int]]:
    """(argv, expected exit code) of each line of the first hour: 1 where its comment
    says ``exit 1``."""
    block = _block((ROOT / "README.md").read_text(), "<!-- first-hour: runs -->", "sh")
    steps = []
    for line in block.strip().splitlines():
        command, _, comment = line.partition("#")
        steps.append((shlex.split(command), 1 if "exit 1" in comment else 0))
    return steps


def test_the_first_hour_has_its_five_steps():
    verbs = [argv[1] for argv, _ in _steps()]
    assert verbs == ["run", "gate", "run", "gate", "report"]
    assert [code for _, code in _steps()] == [0, 0, 0, 1, 0]


@pytest.mark.slow
def test_the_readme_first_hour_runs_as_written(tmp_path):
    scene = _block(
        (ROOT / "docs" / "scene-format.md").read_text(), "<!-- example: loads -->", "toml"
    )
    (tmp_path / "my_first_scene.toml").write_text(scene)
    for argv, expected in _steps():
        assert argv[0] == "shadowproof"
        proc = subprocess.run(
            [str(SCRIPT), *argv[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=900
        )
        assert proc.returncode == expected, (argv, proc.stdout[-2000:], proc.stderr[-2000:])
        if argv[1] == "gate" and expected == 1:
            assert "result: REGRESSION" in proc.stdout
            assert re.search(r"WORSE .* peter_panning_rate", proc.stdout), proc.stdout
    assert (tmp_path / "baseline.json").is_file()
    page = (tmp_path / "after" / "report" / "index.html").read_text()
    assert "my_first_scene" in page
