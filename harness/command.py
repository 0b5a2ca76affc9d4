"""The CLI's verbs: the :class:`Command` base, exit codes and :class:`UsageError`.

``harness.cli`` holds the built-in verbs. A package above the harness in the layers (the
HTML report) adds its verb through the entry-point group :data:`ENTRY_POINT_GROUP`, as a
technique registers itself, so that the CLI never imports it and ``harness`` and
``reports`` do not import each other both ways.
"""

from __future__ import annotations

import argparse
from datetime import datetime
from pathlib import Path

from shadowproof.scenes.errors import UserError

EXIT_OK, EXIT_REGRESSION, EXIT_USAGE, EXIT_ENVIRONMENT, EXIT_INTERNAL = 0, 1, 2, 3, 4
#: Exit codes of a run stopped by Ctrl-C (SIGINT) or SIGTERM: 128 + the signal's number.
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143

#: Timed repetitions per case unless a run asks for others: a case's ``timing`` holds their
#: median and range. Three, the fewest the gate judges a timing on (``min_repetitions``):
#: on llvmpipe five cost the default suite 28 % more CPU for the same metrics.
DEFAULT_REPETITIONS = 3  # here, not in records: `run --help` needs no numpy

#: Entry points naming a :class:`Command` subclass each (``pyproject.toml``).
ENTRY_POINT_GROUP = "shadowproof.commands"


class UsageError(UserError):
    """A bad flag or flag combination."""


class Command:
    """One CLI verb: ``name``, ``help``, ``add_arguments`` and ``run`` (returns the exit code).

    ``add_arguments`` runs for every verb whenever the parser is built: it imports nothing
    heavy (GL, Embree), so that ``shadowproof score`` never loads OpenGL; ``run`` imports
    what the verb needs.
    """

    name = ""
    help = ""

    @staticmethod
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        pass

    def run(self, args) -> int:
        raise NotImplementedError


# --- flags shared by verbs (here, so that verbs outside harness.cli use them too) ----


def add_out_argument(parser) -> None:
    parser.add_argument(
        "-o",
        "--out",
        type=Path,
        default=None,
        help="output directory (default: ./shadowproof-out/<timestamp>)",
    )


def default_out(out: Path | None) -> Path:
    return out or Path("shadowproof-out") / datetime.now().strftime("%Y%m%d-%H%M%S")


def check_writable_dir(flag: str, path: Path) -> None:
    """Fail before any work if ``path`` cannot become a directory (nothing is created)."""
    for parent in [path, *path.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"{flag}: {path}: {parent} is a file, not a directory")
            return


def add_cache_argument(parser) -> None:
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        help="reference cache (default: $SHADOWPROOF_CACHE or ~/.cache/shadowproof)",
    )
