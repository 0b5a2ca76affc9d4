"""``shadowproof report``: the report's CLI verb, registered through the entry-point group
``shadowproof.commands`` (``harness.command``), so that the CLI does not import reports."""

from __future__ import annotations

from pathlib import Path

from shadowproof.harness.command import EXIT_OK, Command


class Report(Command):
    name = "report"
    help = "write a self-contained HTML report of a run (opens from disk, no network)"

    @staticmethod
    def add_arguments(parser):
        parser.add_argument("run_dir", type=Path, metavar="RUN_DIR",
                            help="a run directory (or its results.json)")
        parser.add_argument("-o", "--out", type=Path, default=None, metavar="PATH",
                            help="the index .html file, or a folder for index.html "
                                 "(default: RUN_DIR/report/index.html)")
        parser.add_argument("--baseline", type=Path, default=None,
                            metavar="RUN_DIR_OR_BASELINE",
                            help="another run (directory or results.json) or a baseline "
                                 "file to show differences against, case by case")

    def run(self, args) -> int:
        from .html import build_report  # matplotlib and Jinja2 only when a report is built

        summary = build_report(args.run_dir, args.out, baseline=args.baseline)
        print(f"wrote {summary.index} ({summary.pages} pages, {summary.images} images, "
              f"{summary.bytes / 1e6:.1f} MB) in {summary.seconds:.1f} s")
        return EXIT_OK
