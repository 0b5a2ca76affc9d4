"""The ``shadowproof`` command: one module per verb (asv's ``commands/``), each a
:class:`~shadowproof.harness.command.Command` that parses its arguments and calls library
code with real parameters; :mod:`.main` builds the parser and turns every failure into one
line and its exit code.

- :mod:`.run`: ``run``; :mod:`.listing`: ``scenes``, ``techniques``;
- :mod:`.gate`, :mod:`.pareto`: ``gate``, ``pareto``;
- :mod:`.score`, :mod:`.export`: ``score``, ``export`` (other renderers);
- :mod:`.bias`, :mod:`.scale`: ``bias``, ``scale`` (analyses);
- :mod:`.arguments`: what several verbs share; :mod:`.progress`: progress and summaries.
"""

from shadowproof.harness.cli.main import CommandConflictError, build_parser, commands, main
from shadowproof.harness.command import (
    EXIT_ENVIRONMENT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REGRESSION,
    EXIT_TERMINATED,
    EXIT_USAGE,
)

__all__ = [
    "EXIT_ENVIRONMENT",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_REGRESSION",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
    "CommandConflictError",
    "build_parser",
    "commands",
    "main",
]
