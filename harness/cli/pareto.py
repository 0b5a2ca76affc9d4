"""``shadowproof pareto``: error against time, per scene light and effect."""

from __future__ import annotations

from pathlib import Path

from shadowproof.harness.command import (
    EXIT_OK,
    Command,
)


class Pareto(Command):
    name = "pareto"
    help = (
        "print the Pareto front of error against GPU time per scene light, and the "
        "cheapest configuration meeting an error bound"
    )

    @staticmethod
    def add_arguments(parser):
        from shadowproof.harness.compare.pareto import DEFAULT_METRIC

        parser.add_argument(
            "run_dirs",
            type=Path,
            nargs="+",
            metavar="RUN_DIR",
            help="run directories (or their results.json); the cases of several are "
            "merged into one set of fronts (no case id may be in two)",
        )
        parser.add_argument(
            "--metric",
            default=None,
            metavar="NAME",
            help="error metric of metrics.md, for every case; agreement, "
            "iou and ssim count as error 1 - value (default: each "
            "effect's primary metric over its own cases, one set of "
            f"fronts an effect: {DEFAULT_METRIC} for hard shadows)",
        )
        parser.add_argument(
            "--max-error",
            default=None,
            metavar="X",
            help="error bound: also print, per scene light, the cheapest "
            "configuration whose error is at most X (for agreement, "
            "0.001 asks for at least 99.9 %%)",
        )
        parser.add_argument(
            "--time",
            default="technique_gpu_ms",
            metavar="KEY",
            help="timing key of results.json used as cost (default "
            "technique_gpu_ms, the per-frame time; bake_ms: a light "
            "map's one-off bake, cases without it are left out)",
        )

    def run(self, args) -> int:
        from shadowproof.harness.compare import pareto
        from shadowproof.harness.records.results import load_run_or_baseline

        results = pareto.merge_runs(
            [(str(run_dir), load_run_or_baseline(run_dir)) for run_dir in args.run_dirs]
        )
        bound = pareto.check_bound(args.max_error) if args.max_error is not None else None
        if args.metric is None:
            print(pareto.format_effect_fronts(pareto.effect_fronts(results, args.time), bound))
        else:
            print(
                pareto.format_fronts(
                    pareto.pareto_fronts(results, args.metric, time=args.time), bound
                )
            )
        return EXIT_OK
