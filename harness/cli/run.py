"""``shadowproof run``: a plan's cases, traced, rendered, scored and written."""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

from shadowproof.harness.cli.arguments import (
    MAX_JOBS,
    MAX_REPETITIONS,
    add_scene_arguments,
    int_at_most,
    run_report_verb,
)
from shadowproof.harness.command import (
    DEFAULT_REPETITIONS,
    EXIT_OK,
    Command,
    UsageError,
)
from shadowproof.harness.command import add_cache_argument as _add_cache_argument
from shadowproof.harness.command import add_out_argument as _add_out_argument
from shadowproof.harness.command import check_writable_dir as _check_writable_dir
from shadowproof.harness.command import default_out as _default_out
from shadowproof.harness.records.lock import writing
from shadowproof.scenes import limits

#: The folders a run writes in its -o folder beside results.json, which ``--replace``
#: removes: nothing else there is touched.
RUN_FOLDERS = ("cases", "report")
#: Prefix of the folder under -o that holds the replaced run's folders until the new run
#: has written its results.json.
SET_ASIDE_PREFIX = ".replaced-"


def refuse_an_earlier_run(out: Path) -> None:
    """Refuse an -o folder that holds a results.json (an earlier run's), unless --replace."""
    results = out / "results.json"
    if os.path.lexists(results):
        raise UsageError(
            f"-o/--out: {out} already holds a run ({results}); give --replace to "
            "replace it (its cases/, report/ and results.json) or choose a fresh folder"
        )


@contextlib.contextmanager
def replacing_run(out: Path):
    """``--replace``: the earlier run's :data:`RUN_FOLDERS` go before the new run writes,
    set aside under ``out`` and removed once the new run has written its results.json.
    If the run stops (an error, Ctrl-C, SIGTERM) the folders it wrote go and the earlier
    run's come back: its results.json, never touched, is intact with its images. A run
    killed with ``kill -9`` leaves the set-aside folder, which the next ``--replace``
    removes."""
    for stale in out.glob(f"{SET_ASIDE_PREFIX}*"):
        if stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale)
    # Only plain folders: a symlink there is refused by the run's writes, never followed.
    found = [out / n for n in RUN_FOLDERS if (out / n).is_dir() and not (out / n).is_symlink()]
    if not found:
        yield
        return
    aside = Path(tempfile.mkdtemp(prefix=SET_ASIDE_PREFIX, dir=out))
    for path in found:
        os.rename(path, aside / path.name)
    try:
        yield
    except BaseException:
        try:
            for name in RUN_FOLDERS:
                if (out / name).is_dir() and not (out / name).is_symlink():
                    shutil.rmtree(out / name)  # the stopped run's own
            for path in found:
                os.rename(aside / path.name, path)
            aside.rmdir()
        except OSError:
            pass  # the run's own error is the one to report; the set-aside folder stays
        raise
    shutil.rmtree(aside)


def _add_output_arguments(group) -> None:
    """``run``'s output folder, its report, and replacing the run it holds."""
    _add_out_argument(group)
    group.add_argument(
        "--report",
        action="store_true",
        help="also write the HTML report, as `shadowproof report OUT` does, into OUT/report/",
    )
    group.add_argument(
        "--replace",
        action="store_true",
        help="replace the run OUT already holds: its cases/ and report/ go first, its "
        "results.json is overwritten when this run completes (without --replace, a "
        "run into a folder with a results.json is refused)",
    )


def _add_execution_arguments(group) -> None:
    """Where ``run``'s cases run (processes or a cluster) and how often each is timed."""
    group.add_argument(
        "--jobs",
        type=int_at_most(MAX_JOBS, "the CPUs of this machine"),
        default=1,
        help=f"cases run in parallel processes, at most the "
        f"{MAX_JOBS} CPUs of this machine (default: 1)",
    )
    group.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS|local:N",
        help="run on a Dask cluster: a scheduler's address "
        "(tcp://HOST:PORT), or local:N to start N local worker "
        "processes (default: $SHADOWPROOF_SCHEDULER, else this "
        "machine; needs `pip install 'shadowproof[dask]'`)",
    )
    group.add_argument(
        "--repetitions",
        default=DEFAULT_REPETITIONS,
        type=int_at_most(MAX_REPETITIONS, "the most a run times a case"),
        help=f"timed repetitions per case, at most {MAX_REPETITIONS} "
        f"(default: {DEFAULT_REPETITIONS})",
    )


def _add_reference_arguments(group) -> None:
    """``run``'s reference: its cache, and the area lights' samples and standard error."""
    group.add_argument(
        "--no-cache",
        action="store_true",
        help="trace references afresh; neither read nor write the cache",
    )
    _add_cache_argument(group)
    group.add_argument(
        "--reference-samples",
        default=None,
        metavar="N",
        type=int_at_most(limits.MAX_REFERENCE_SAMPLES, "the most samples per pixel a run traces"),
        help="area lights: cap of reference samples per pixel, at most "
        f"{limits.MAX_REFERENCE_SAMPLES} (default: the scene's "
        "reference.samples, else 4096)",
    )
    group.add_argument(
        "--reference-stderr",
        type=float,
        default=None,
        metavar="E",
        help="area lights: target standard error per pixel of the "
        "adaptive reference (default: 0.01)",
    )


class Run(Command):
    name = "run"
    help = "score techniques against the ray-traced reference; writes OUT/results.json"

    @staticmethod
    def add_arguments(parser):
        parser.add_argument(
            "targets",
            nargs="*",
            metavar="TARGET",
            help="built-in scene or suite name, scene .toml or suite .toml "
            "(default: the built-in 'default' suite)",
        )
        parser.add_argument(
            "-t",
            "--technique",
            action="append",
            default=[],
            metavar="TECHNIQUE[:key=value,...]",
            help="technique and parameters; repeatable; a value list "
            "a|b sweeps (default: the suite's, else every technique "
            "for the scene's effects with default parameters)",
        )
        add_scene_arguments(parser, transforms=True)
        _add_output_arguments(parser.add_argument_group("output"))
        _add_execution_arguments(parser.add_argument_group("running the cases"))
        _add_reference_arguments(parser.add_argument_group("reference"))

    def run(self, args) -> int:
        from shadowproof.harness.cli import progress
        from shadowproof.harness.run.suite import make_plan

        if args.jobs < 1:
            raise UsageError(f"--jobs: {args.jobs} is not a positive number of processes")
        if args.repetitions < 1:
            raise UsageError(f"--repetitions: {args.repetitions} must be at least 1")
        if not (args.scale > 0 and math.isfinite(args.scale)):
            raise UsageError(f"--scale: {args.scale} is not a finite positive number")
        if args.reference_samples is not None and args.reference_samples < 1:
            raise UsageError(
                f"--reference-samples: {args.reference_samples} is not a positive number of samples"
            )
        if args.reference_stderr is not None and not 0.0 <= args.reference_stderr < 1.0:
            raise UsageError(f"--reference-stderr: {args.reference_stderr} is not in [0, 1)")
        scheduler = args.scheduler or os.environ.get("SHADOWPROOF_SCHEDULER") or None
        if scheduler is not None:
            from shadowproof.harness.run import distributed

            distributed.parse_scheduler(scheduler)  # a bad value fails before any work
            if args.jobs != 1:
                raise UsageError(
                    f"--jobs {args.jobs} with --scheduler {scheduler}: the "
                    "cluster's workers run the cases; give one or the other"
                )
        plan = make_plan(args.targets, args.technique, allow_outside=args.allow_outside_paths)
        out = _default_out(args.out)
        _check_writable_dir("-o/--out", out)
        with writing(out, "-o/--out"):  # one writer at a time (harness.records.lock)
            results = self._run_locked(args, plan, out, scheduler)
        print(progress.summary_table(results["cases"]) + "\n")
        print("\n".join(progress.closing_lines(results, out)))
        if args.report:
            run_report_verb(out)
        print(progress.report_line(out, written=args.report, terminal=sys.stdout.isatty()))
        return EXIT_OK

    @staticmethod
    def _run_locked(args, plan, out, scheduler) -> dict:
        """The run itself, while this process holds ``out``'s lock."""
        from shadowproof.harness.cli import progress
        from shadowproof.harness.run import runner

        if not args.replace:
            refuse_an_earlier_run(out)
        reporter = progress.RunProgress(sys.stderr)
        options = dict(
            cache_dir=args.cache_dir,
            use_cache=not args.no_cache,
            allow_outside=args.allow_outside_paths,
            repetitions=args.repetitions,
            offset=args.translate,
            scale=args.scale,
            progress=reporter,
            reference_samples=args.reference_samples,
            reference_stderr=args.reference_stderr,
        )
        replaced = replacing_run(out) if args.replace and out.is_dir() else contextlib.nullcontext()
        try:
            with replaced:
                if scheduler is not None:
                    from shadowproof.harness.run import distributed

                    return distributed.run(plan, out, scheduler=scheduler, **options)
                return runner.run(plan, out, jobs=args.jobs, **options)
        finally:
            reporter.close()
