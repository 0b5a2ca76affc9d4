"""Every ``shadowproof`` command in the README and ``docs/`` is one a user can type as
written: bash would not split it at a ``|`` (a technique sweep is quoted), and the CLI's
own parser accepts its verb, flags and values.

What the commands do is tested elsewhere (each verb's tests; the README's first hour and
its tour run as written in tests/test_first_hour.py and tests/test_tour.py); this catches
the commands the docs drifted away from: a renamed flag, a verb that moved, a sweep that
bash pipes.
"""

from __future__ import annotations

import re
import shlex

import pytest
from helpers import REPOSITORY, page_shell_lines

from shadowproof.harness.cli.main import build_parser

PAGES = ["README.md", *sorted(f"docs/{page.name}" for page in (REPOSITORY / "docs").glob("*.md"))]
#: Lines of a shell block that are commands of this tool.
COMMAND = re.compile(r"^\s*(?:\.venv/bin/)?shadowproof\s")


def _commands() -> list[tuple[str, int, str]]:
    return [
        (page, number, line)
        for page in PAGES
        for number, line in page_shell_lines(page, ("sh", "bash", "console"))
        if COMMAND.match(line)
    ]


def _unquoted(line: str) -> str:
    """``line`` with its quoted parts and its trailing comment removed."""
    out, quote = [], None
    for ch in line:
        if quote:
            if ch == quote:
                quote = None
            continue
        if ch in "'\"":
            quote = ch
            continue
        if ch == "#":
            break
        out.append(ch)
    return "".join(out)


COMMANDS = _commands()


def test_the_docs_have_commands_to_check():
    assert len(COMMANDS) >= 30
    assert {page for page, _, _ in COMMANDS} >= {"README.md", "docs/gating.md"}


@pytest.mark.parametrize("page, number, line", COMMANDS, ids=[f"{p}:{n}" for p, n, _ in COMMANDS])
def test_a_docs_command_parses_as_written(page, number, line):
    bare = _unquoted(line)
    assert "|" not in bare, f"{page}:{number}: bash pipes at the unquoted '|': {line}"
    assert not re.search(r"\s[<>]\s", bare), f"{page}:{number}: a redirection: {line}"
    words = shlex.split(line, comments=True)
    argv = words[1:]
    try:
        build_parser().parse_args(argv)
    except SystemExit as exc:  # --help or --version (0), or argparse refused it (2)
        if exc.code != 0:
            pytest.fail(f"{page}:{number}: `{line}` is refused by the parser (exit {exc.code})")
