"""The ``shadowproof`` console script: one Command per verb.

``main`` turns a UserError into one line and exit code 2, an unusable GL or Embree into
exit code 3; library code never prints or exits.
"""

from __future__ import annotations

import argparse
import sys
from datetime import datetime
from pathlib import Path

from raster.context import GLUnavailableError
from scenes.errors import UserError

EXIT_OK, EXIT_REGRESSION, EXIT_USAGE, EXIT_ENVIRONMENT = 0, 1, 2, 3


class UsageError(UserError):
    """A bad flag or flag combination."""


class Command:
    """One CLI verb: ``name``, ``help``, ``add_arguments`` and ``run`` (returns the exit code)."""

    name = ""
    help = ""

    @staticmethod
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        pass

    def run(self, args) -> int:
        raise NotImplementedError


class Scenes(Command):
    name = "scenes"
    help = "list the built-in scenes and suites"

    def run(self, args) -> int:
        import scenes
        from harness.suite import builtin_suite_names

        for name in scenes.builtin_scene_names():
            scene = scenes.load_builtin(name)
            lights = ", ".join(light.type for light in scene.lights)
            print(f"{name:24s} {scene.triangle_count:>7d} tris  [{lights}]  {scene.description}")
        print(f"\nsuites: {', '.join(builtin_suite_names())}")
        return EXIT_OK


class Techniques(Command):
    name = "techniques"
    help = "list the techniques, their effects, parameters and defaults"

    def run(self, args) -> int:
        from raster import registry

        for name, cls in registry.techniques().items():
            print(f"{name}  (effects: {', '.join(cls.effects)})")
            if cls.summary:
                print(f"    {cls.summary}")
            for p in cls.params:
                choices = f" one of {'|'.join(map(str, p.choices))}" if p.choices else ""
                print(f"    {p.name:14s} {p.type.__name__:5s} default {p.default!s:8s} "
                      f"{p.doc}{choices}")
        return EXIT_OK


class Run(Command):
    name = "run"
    help = "score techniques against the ray-traced reference; writes OUT/results.json"

    @staticmethod
    def add_arguments(parser):
        from harness.runner import DEFAULT_REPETITIONS

        parser.add_argument("targets", nargs="*", metavar="TARGET",
                            help="built-in scene or suite name, scene .toml or suite .toml "
                                 "(default: the built-in 'default' suite)")
        parser.add_argument("-t", "--technique", action="append", default=[],
                            metavar="TECHNIQUE[:key=value,...]",
                            help="technique and parameters; repeatable; a value list "
                                 "a|b sweeps (default: the suite's, else every technique "
                                 "for the scene's effects with default parameters)")
        parser.add_argument("-o", "--out", type=Path, default=None,
                            help="output directory (default: ./shadowproof-out/<timestamp>)")
        parser.add_argument("--jobs", type=int, default=1,
                            help="cases run in parallel processes (default: 1)")
        parser.add_argument("--no-cache", action="store_true",
                            help="trace references afresh; neither read nor write the cache")
        parser.add_argument("--cache-dir", type=Path, default=None,
                            help="reference cache (default: $SHADOWPROOF_CACHE or "
                                 "~/.cache/shadowproof)")
        parser.add_argument("--repetitions", type=int, default=DEFAULT_REPETITIONS,
                            help=f"timed repetitions per case (default: {DEFAULT_REPETITIONS})")
        parser.add_argument("--allow-outside-paths", action="store_true",
                            help="let scene files name meshes outside their own folder")

    def run(self, args) -> int:
        from harness import progress, runner
        from harness.suite import make_plan

        if args.jobs < 1:
            raise UsageError(f"--jobs: {args.jobs} is not a positive number of processes")
        if args.repetitions < 1:
            raise UsageError(f"--repetitions: {args.repetitions} must be at least 1")
        plan = make_plan(args.targets, args.technique)
        out = args.out or Path("shadowproof-out") / datetime.now().strftime("%Y%m%d-%H%M%S")
        reporter = progress.RunProgress(sys.stderr)
        try:
            results = runner.run(plan, out, jobs=args.jobs, cache_dir=args.cache_dir,
                                 use_cache=not args.no_cache,
                                 allow_outside=args.allow_outside_paths,
                                 repetitions=args.repetitions, progress=reporter)
        finally:
            reporter.close()
        print(progress.summary_table(results["cases"]))
        print(f"\nwrote {out / 'results.json'} ({len(results['cases'])} cases)")
        return EXIT_OK


COMMANDS = (Run, Scenes, Techniques)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shadowproof",
        description="Score real-time shadow techniques per pixel against Embree ray-traced truth.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        p = sub.add_parser(command.name, help=command.help, description=command.help,
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        command.add_arguments(p)
        p.set_defaults(command_class=command)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.command_class().run(args)
    except UserError as exc:
        print(f"shadowproof: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except GLUnavailableError as exc:
        print(f"shadowproof: error: {exc}", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except KeyboardInterrupt:
        print("shadowproof: interrupted; nothing half-written was left (results.json is "
              "written only when a run completes; traced references stay cached)",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
