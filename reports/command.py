"""``shadowproof report``: the report's CLI verb, registered through the entry-point group
``shadowproof.commands`` (``harness.command``), so that the CLI does not import reports.

It writes a run's report, and the pages of the folders ``shadowproof scale`` and
``shadowproof bias`` write (those verbs call it through the same entry point)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from shadowproof.harness.command import EXIT_OK, Command
from shadowproof.harness.records.lock import refuse_if_written
from shadowproof.reports.progress import StageProgress

#: Folders written by ``shadowproof scale`` and ``shadowproof bias`` hold one of these
#: documents instead of a run's results.json; their pages are written beside them.
ANALYSIS_DOCUMENTS = {"scaling.json": "scaling", "bias.json": "bias"}


class Report(Command):
    name = "report"
    help = "write a self-contained HTML report of a run (opens from disk, no network)"

    @staticmethod
    def add_arguments(parser):
        parser.add_argument(
            "run_dir", type=Path, metavar="RUN_DIR", help="a run directory (or its results.json)"
        )
        parser.add_argument(
            "-o",
            "--out",
            type=Path,
            default=None,
            metavar="PATH",
            help="the index .html file, or a folder for index.html "
            "(default: RUN_DIR/report/index.html)",
        )
        parser.add_argument(
            "--baseline",
            type=Path,
            default=None,
            metavar="RUN_DIR_OR_BASELINE",
            help="another run (directory or results.json) or a baseline "
            "file to show differences against, case by case",
        )

    def run(self, args) -> int:
        from .html import build_report  # matplotlib and Jinja2 only when a report is built

        folder = Path(args.run_dir)
        refuse_if_written(folder if folder.is_dir() else folder.parent, "report")
        page = _analysis_page(args.run_dir)
        if page is not None:
            print(f"wrote {page}")
            return EXIT_OK
        shown = StageProgress(sys.stderr)  # a bar a stage on a terminal, else silent
        try:
            summary = build_report(args.run_dir, args.out, baseline=args.baseline, progress=shown)
        finally:
            shown.close()
        print(
            f"wrote {summary.index} ({summary.pages} pages, {summary.images} images, "
            f"{summary.bytes / 1e6:.1f} MB) in {summary.seconds:.1f} s"
        )
        return EXIT_OK


def _analysis_page(folder: Path) -> Path | None:
    """Write the page of a ``scale`` or ``bias`` folder; None for any other target.

    The document is read and checked (:mod:`shadowproof.reports.documents`) before any
    figure is drawn: a fault in it is one line naming the file and key, exit code 2.
    """
    folder = Path(folder)
    if not folder.is_dir() or os.path.lexists(folder / "results.json"):
        return None
    for name, kind in ANALYSIS_DOCUMENTS.items():
        path = folder / name
        if os.path.lexists(path):  # a FIFO or a broken link there is an error, not "no run"
            from .documents import read_json

            document = read_json(path)
            if kind == "scaling":
                from .scaling import write_scaling_report

                return write_scaling_report(document, folder, where=path)
            from .bias import write_bias_report

            return write_bias_report(document, folder, where=path)
    return None
