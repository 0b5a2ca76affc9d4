"""Worked examples of docs/ run as written, in a fresh folder, with the exit codes and
output the pages print: docs/gating.md's zero-bias regression (its ``small_box.toml``,
three commands, the gate's table line for line but what depends on this machine), and
docs/hard_cases.md's translation test (the ``hard`` suite a million units away gates
clean against itself at the origin), and docs/bias.md's two ``bias`` commands."""

from __future__ import annotations

import re

import pytest
from helpers import docs_block, run_docs_commands

pytestmark = pytest.mark.slow  # whole runs through the console script


def _machine_free(lines: list[str]) -> list[str]:
    """The gate's lines less what depends on this machine and its load: the environment
    line, the columns' widths (the spaces between cells and the rule under the header,
    which a timing row widens), and GPU times judged slower (two runs beside other work
    can be, by the timing rule) with their count."""
    kept = [line for line in lines if not line.startswith("timing gated:")]
    kept = [line for line in kept if not re.match(r"\S+\s+\S+\s+timing ", line)]
    kept = [re.sub(r"\d+ timings? slower", "N timings slower", line) for line in kept]
    kept = [re.sub(r"^-+$", "-", line.strip()) for line in kept]
    return [" ".join(line.split()) for line in kept]


def test_the_gating_example_runs_and_prints_its_table(tmp_path):
    page, marker = "docs/gating.md", "<!-- example: small_box -->"
    (tmp_path / "small_box.toml").write_text(docs_block(page, marker, "toml"))
    runs = run_docs_commands(docs_block(page, marker, "sh"), tmp_path)
    assert len(runs) == 3 and runs[-1].returncode == 1
    table = docs_block(page, "<!-- output: small_box -->", "").splitlines()
    assert _machine_free(runs[-1].stdout.splitlines()) == _machine_free(table)
    assert (tmp_path / "gate.xml").is_file()


def test_the_hard_suite_a_million_units_away_gates_clean(tmp_path):
    runs = run_docs_commands(docs_block("docs/hard_cases.md", "# Hard cases", "sh"), tmp_path)
    assert len(runs) == 3
    assert "0 metrics worse" in runs[-1].stdout and "result: no regression" in runs[-1].stdout


def test_the_bias_page_commands_run_and_write_the_window(tmp_path):
    runs = run_docs_commands(docs_block("docs/bias.md", "# The bias window", "sh"), tmp_path)
    assert len(runs) == 2
    assert "grazing_plane light 0" in runs[0].stdout and "contact_box light 0" in runs[0].stdout
    assert "within one step" in runs[1].stdout or "not within" in runs[1].stdout
    assert (tmp_path / "out" / "bias" / "bias.html").is_file()
