"""``shadowproof scale``: how the reference's and the techniques' cost grows."""

from __future__ import annotations

import sys

from shadowproof.harness.cli.arguments import (
    run_report_verb,
)
from shadowproof.harness.command import (
    EXIT_OK,
    Command,
    UsageError,
)
from shadowproof.harness.command import add_out_argument as _add_out_argument
from shadowproof.harness.command import check_writable_dir as _check_writable_dir
from shadowproof.harness.command import default_out as _default_out


#: The verbs defined here; :func:`commands` adds those of the entry-point group.
class Scale(Command):
    name = "scale"
    help = (
        "how cost grows with the work: time and work counters of the reference and the "
        "techniques over families of scenes that vary one thing, with fitted exponents"
    )

    #: The families of harness.analysis.scaling (named here so that building the parser imports
    #: nothing heavy; tests/test_scaling.py checks they agree).
    FAMILIES = ("area", "field", "lights", "map", "screen", "sphere")
    DEFAULT_REPETITIONS = 3

    @classmethod
    def add_arguments(cls, parser):
        parser.add_argument(
            "--family",
            action="append",
            choices=cls.FAMILIES,
            help="a family to measure (repeatable; default: all)",
        )
        parser.add_argument(
            "--large",
            action="store_true",
            help="add the largest sizes (about 1M triangles, 3840x2160, 8192 texels): minutes more",
        )
        parser.add_argument(
            "--repetitions",
            type=int,
            default=cls.DEFAULT_REPETITIONS,
            help="timed samples per point; the exponent's interval comes from them",
        )
        _add_out_argument(parser)

    def run(self, args) -> int:

        from shadowproof.harness.analysis import scaling
        from shadowproof.harness.records.results import environment as results_environment
        from shadowproof.harness.records.results import is_software_renderer, write_results
        from shadowproof.raster.context import describe, get_context

        if not 2 <= args.repetitions <= 100:
            raise UsageError(
                f"--repetitions: {args.repetitions}: expected 2 to 100 (an "
                "interval needs at least two samples a point)"
            )
        out = _default_out(args.out)
        _check_writable_dir("-o", out)
        ctx = get_context()
        environment = results_environment(describe(ctx))
        environment["software_rasteriser"] = is_software_renderer(environment["gl_renderer"])
        names = args.family or list(scaling.FAMILIES)
        measured = {}
        for name in names:
            measured[name] = scaling.measure_family(
                scaling.FAMILIES[name],
                large=args.large,
                repetitions=args.repetitions,
                ctx=ctx,
                progress=lambda what: print(f"scale: {what}", file=sys.stderr, flush=True),
            )
        document = scaling.document(
            measured, repetitions=args.repetitions, large=args.large, environment=environment
        )
        out.mkdir(parents=True, exist_ok=True)
        write_results(out / "scaling.json", document)
        print(
            f"{'family':8s} {'measured':28s} {'cost':16s} {'exponent':>8s}  "
            f"{'95 % interval':16s} {'largest 3':>9s}  95 % interval"
        )
        for row in document["exponents"]:
            g, tail = row["growth"], row["tail"]
            print(
                f"{row['family']:8s} {row['measured']:28s} {row['cost']:16s} "
                f"{g['exponent']:8.3f}  {g['interval']:16s} {tail['exponent']:9.3f}  "
                f"{tail['interval']}"
            )
        print("\nclaims:")
        for v in document["verdicts"]:
            print(
                f"  {v['claim']}: exponent {v['growth']['exponent']:.3f} "
                f"({v['growth']['interval']}), expected {v['expected']}: "
                f"{'holds' if v['holds'] else 'does not hold'}"
            )
        if environment["software_rasteriser"]:
            print(
                f"\nnote: GPU times come from a software rasteriser "
                f"({environment['gl_renderer']}); they rank growth on this CPU, not on "
                "graphics hardware. Work counters do not depend on the machine."
            )
        print(f"wrote {out / 'scaling.json'}")
        run_report_verb(out)
        return EXIT_OK
