"""docs/gating.md's worked example runs as written: its ``small_box.toml``, its three
commands in a fresh folder, and the gate's table as the page prints it, line for line
(the line naming this machine's GL renderer and CPU aside)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "gating.md"
SCRIPT = Path(sys.executable).with_name("shadowproof")


def _block(marker: str, fence: str) -> str:
    rest = PAGE.read_text().split(marker, 1)[1]
    return re.search(rf"```{fence}\n(.*?)```", rest, re.S).group(1)


def _machine_free(lines: list[str]) -> list[str]:
    return [line for line in lines if not line.startswith("timing gated:")]


@pytest.mark.slow
def test_the_gating_example_runs_and_prints_its_table(tmp_path):
    (tmp_path / "small_box.toml").write_text(_block("<!-- example: small_box -->", "toml"))
    commands = _block("<!-- example: small_box -->", "sh")
    commands = [line for line in commands.splitlines() if line.startswith("shadowproof")]
    assert len(commands) == 3
    for line in commands:
        command, _, comment = line.partition("#")
        done = subprocess.run(
            [str(SCRIPT), *shlex.split(command)[1:]],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
        )
        expected = 1 if "exit 1" in comment else 0
        assert done.returncode == expected, (line, done.stdout[-2000:], done.stderr[-2000:])
    printed = done.stdout.splitlines()
    table = _block("<!-- output: small_box -->", "").splitlines()
    assert _machine_free(printed) == _machine_free(table)
    assert (tmp_path / "gate.xml").is_file()
