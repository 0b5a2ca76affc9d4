"""The ``shadowproof`` console script: the parser of every verb, and ``main``.

``main`` turns a UserError into one line and exit code 2, an unusable GL or Embree into
exit code 3, any other failure into one line and exit code 4 (never 1, the gate's
"regression"), Ctrl-C into exit code 130 and SIGTERM into 143, each without a traceback;
library code never prints or exits.
"""

from __future__ import annotations

import contextlib
import signal
import sys

try:  # a Ctrl-C while the console script starts up, before main() runs, exits quietly
    import argparse
    from importlib import metadata

    from shadowproof.harness.cli.bias import Bias
    from shadowproof.harness.cli.export import Export
    from shadowproof.harness.cli.gate import Gate
    from shadowproof.harness.cli.listing import Scenes, Techniques
    from shadowproof.harness.cli.pareto import Pareto
    from shadowproof.harness.cli.run import Run
    from shadowproof.harness.cli.scale import Scale
    from shadowproof.harness.cli.score import Score
    from shadowproof.harness.command import (
        ENTRY_POINT_GROUP,
        EXIT_ENVIRONMENT,
        EXIT_INTERNAL,
        EXIT_INTERRUPTED,
        EXIT_TERMINATED,
        EXIT_USAGE,
        Command,
    )
    from shadowproof.scenes.errors import UserError
except KeyboardInterrupt:
    raise SystemExit(130) from None  # EXIT_INTERRUPTED, which may not be imported yet


#: The errors that mean this machine cannot run a command (exit 3), by defining module. A
#: command that never imported a module cannot raise its error, so :func:`main` looks them
#: up among the loaded modules only, and the CLI imports neither GL nor Embree itself.
ENVIRONMENT_ERRORS = (
    ("shadowproof.raster.context", "GLUnavailableError"),
    ("shadowproof.reference.embree", "EmbreeUnavailableError"),
    ("shadowproof.harness.run.distributed", "SchedulerUnavailableError"),
)


def _environment_errors() -> tuple[type[Exception], ...]:
    return tuple(
        getattr(sys.modules[module], name)
        for module, name in ENVIRONMENT_ERRORS
        if module in sys.modules
    )


COMMANDS = (Run, Scenes, Techniques, Gate, Score, Export, Pareto, Scale, Bias)


class CommandConflictError(RuntimeError):
    """Two commands claim one verb (an installation problem, not a user's input)."""


def commands() -> list[type[Command]]:
    """The built-in verbs, then those of the ``shadowproof.commands`` entry points (the
    report's, ``shadowproof.reports.command:Report``), by name order of the entry points."""
    found = {c.name: c for c in COMMANDS}
    for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        command = ep.load()
        if command.name in found and found[command.name] is not command:
            raise CommandConflictError(
                f"command {command.name!r} is defined twice: by "
                f"{found[command.name].__module__} and by {ep.value}"
            )
        found[command.name] = command
    return list(found.values())


class _HelpFormatter(argparse.HelpFormatter):
    """States each option's default in --help, unless its help text already does."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (
            "default" in text
            or any(action.default is v for v in (None, False, argparse.SUPPRESS))
            or action.option_strings == []
            and action.nargs in ("*", "?")
        ):
            return text
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors: ``shadowproof: error: <what>`` and exit 2."""

    def error(self, message):
        verb = self.prog.split()[-1] if " " in self.prog else ""
        where = f"{verb}: " if verb else ""
        self.exit(EXIT_USAGE, f"shadowproof: error: {where}{message} (see `{self.prog} --help`)\n")


def build_parser(argv=None, *, every_verb: bool = True) -> argparse.ArgumentParser:
    """The parser of every verb; with ``every_verb=False`` only the verb ``argv`` names
    (its first word, when it is one) gets its arguments: the other verbs' are not needed
    to parse it, and some import modules a listing never uses (``gate``'s match modes).
    Top-level help lists every verb either way."""
    words = sys.argv[1:] if argv is None else list(argv)
    named = words[0] if words and not words[0].startswith("-") else None
    parser = _Parser(
        prog="shadowproof",
        description="Score real-time shadow techniques per pixel against Embree ray-traced truth.",
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"shadowproof {metadata.version('shadowproof')}",
        help="print the installed version (shadowproof X.Y.Z) and exit",
    )
    sub = parser.add_subparsers(
        dest="command", metavar="COMMAND", required=True, parser_class=_Parser
    )
    for command in commands():
        p = sub.add_parser(
            command.name,
            help=command.help,
            description=command.help,
            formatter_class=_HelpFormatter,
        )
        if every_verb or command.name == named:
            command.add_arguments(p)
        p.set_defaults(command_class=command)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an exception so that a run stops as on Ctrl-C."""


def _terminate(signum, frame):
    raise Terminated


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """Handle SIGTERM like SIGINT for the duration (main thread only, as signals are)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _fail(message: str) -> None:
    print(f"shadowproof: error: {message}", file=sys.stderr)


def main(argv=None) -> int:
    try:
        with _sigterm_as_interrupt():
            return _main(argv)
    except KeyboardInterrupt as exc:
        # Also reached by a Ctrl-C in an error handler below or while SIGTERM is restored.
        terminated = isinstance(exc, Terminated)
        print(
            f"shadowproof: {'terminated' if terminated else 'interrupted'}; nothing "
            "half-written was left (results.json is written only when a run completes; "
            "traced references stay cached)",
            file=sys.stderr,
        )
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


def _main(argv) -> int:
    try:
        # Inside the handlers: a parser that fails while it is built (a plugin's verb that
        # cannot be imported, an interpreter that lacks a module) is one line too.
        args = build_parser(argv, every_verb=False).parse_args(argv)
        return args.command_class().run(args)
    except UserError as exc:
        _fail(str(exc))
        return EXIT_USAGE
    except _environment_errors() as exc:  # evaluated when an exception gets here
        _fail(str(exc))
        return EXIT_ENVIRONMENT
    except OSError as exc:
        # A path the user named cannot be written or read (never exit 1: that is the
        # gate's "regression").
        where = f"{exc.filename}: " if exc.filename else ""
        _fail(f"{where}{exc.strerror or exc}")
        return EXIT_USAGE
    except Exception as exc:
        # Not the input's fault and not the gate's verdict: an internal failure (a worker
        # that died twice, a bug). One line, never a traceback, never exit 1.
        what = str(exc).splitlines()[0] if str(exc) else ""
        _fail(
            f"internal failure ({type(exc).__name__}{': ' + what if what else ''}); "
            "please report it with the command line"
        )
        return EXIT_INTERNAL
