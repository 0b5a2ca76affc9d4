"""``shadowproof gate``: a run against a baseline; exit 1 on a regression."""

from __future__ import annotations

import dataclasses
import os
import shlex
from pathlib import Path

from shadowproof.harness.command import (
    EXIT_OK,
    EXIT_REGRESSION,
    Command,
    UsageError,
)


class Gate(Command):
    name = "gate"
    help = "compare a run with a baseline metric by metric; exit 1 on a regression"

    @staticmethod
    def add_arguments(parser):
        from shadowproof.harness.compare.gate import MATCH_MODES

        parser.add_argument(
            "run_dir",
            type=Path,
            metavar="RUN_DIR",
            help="the run to gate (a directory or its results.json)",
        )
        parser.add_argument(
            "--baseline",
            type=Path,
            required=True,
            metavar="RUN_DIR_OR_BASELINE",
            help="a baseline run directory, results.json or baseline file",
        )
        parser.add_argument(
            "--tolerances",
            type=Path,
            default=None,
            metavar="FILE",
            help="tolerances TOML (default: the built-in tolerances of docs/gating.md)",
        )
        parser.add_argument(
            "--junit",
            type=Path,
            default=None,
            metavar="FILE",
            help="also write JUnit XML: one testcase per case and timing check",
        )
        parser.add_argument(
            "--match",
            choices=MATCH_MODES,
            default="id",
            help="pair cases by case id (parameters included), or by scene, "
            "light and technique ignoring parameters",
        )
        parser.add_argument(
            "--no-timing",
            action="store_true",
            help="gate metrics only: no timing check (as the tolerances' "
            "[timing] enabled = false), for runs timed on a busy or shared machine",
        )
        parser.add_argument(
            "--update-baseline",
            action="store_true",
            help="write RUN_DIR as the baseline file named by --baseline "
            "(after printing how it differs from the old one) and exit 0",
        )
        parser.add_argument(
            "--all",
            action="store_true",
            dest="show_same",
            help="list unchanged metrics and timings too",
        )

    def run(self, args) -> int:
        from shadowproof.harness.cli.progress import count
        from shadowproof.harness.compare import gate
        from shadowproof.harness.records import results

        tolerances = gate.load_tolerances(args.tolerances) if args.tolerances else gate.Tolerances()
        if args.no_timing:
            tolerances = dataclasses.replace(
                tolerances, timing=dataclasses.replace(tolerances.timing, enabled=False)
            )
        run = results.load_run_or_baseline(args.run_dir)
        if args.update_baseline:
            if args.baseline.is_dir():
                raise UsageError(
                    f"--baseline: {args.baseline} is a run directory; "
                    "--update-baseline writes a baseline file (e.g. baseline.json)"
                )
            if args.baseline.exists():
                old = results.load_run_or_baseline(args.baseline)
                if old.get("kind") != results.BASELINE_KIND:
                    raise UsageError(
                        f"--baseline: {args.baseline} is a run's results, not a "
                        "baseline file; --update-baseline will not overwrite it"
                    )
                print(
                    gate.format_table(
                        gate.compare(
                            old,
                            run,
                            tolerances,
                            match=args.match,
                            baseline_source=str(args.baseline),
                            run_source=str(args.run_dir),
                        )
                    )
                )
            results.write_baseline(args.baseline, results.baseline_record(run, str(args.run_dir)))
            print(f"\nwrote baseline {args.baseline} ({count(len(run['cases']), 'case')})")
            return EXIT_OK
        if not os.path.lexists(args.baseline):
            raise UsageError(
                f"{args.baseline}: no such results file; write this run as the baseline "
                f"with `shadowproof gate {shlex.quote(str(args.run_dir))} --baseline "
                f"{shlex.quote(str(args.baseline))} --update-baseline` (or give an earlier "
                "run's folder as --baseline)"
            )
        baseline = results.load_run_or_baseline(args.baseline)
        report = gate.compare(
            baseline,
            run,
            tolerances,
            match=args.match,
            baseline_source=str(args.baseline),
            run_source=str(args.run_dir),
        )
        print(gate.format_table(report, show_same=args.show_same))
        if args.junit:
            gate.write_junit(args.junit, report)
            print(f"wrote {args.junit}")
        return EXIT_REGRESSION if report.regression else EXIT_OK
