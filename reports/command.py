"""The verbs that write pages: ``shadowproof report``, ``scale`` and ``bias``, registered
through the entry-point group ``shadowproof.commands`` (``harness.command``), so that the CLI
does not import reports."""

from __future__ import annotations

import sys
from pathlib import Path

from shadowproof.harness.command import (EXIT_OK, Command, UsageError, add_cache_argument,
                                         add_out_argument, check_writable_dir, default_out)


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


class Scale(Command):
    name = "scale"
    help = ("how cost grows with the work: time and work counters of the reference and the "
            "techniques over families of scenes that vary one thing, with fitted exponents")

    @staticmethod
    def add_arguments(parser):
        from shadowproof.harness.scaling import DEFAULT_REPETITIONS, FAMILIES

        parser.add_argument("--family", action="append", choices=sorted(FAMILIES),
                            help="a family to measure (repeatable; default: all)")
        parser.add_argument("--large", action="store_true",
                            help="add the largest sizes (about 1M triangles, 3840x2160, 8192 "
                                 "texels): minutes more")
        parser.add_argument("--repetitions", type=int, default=DEFAULT_REPETITIONS,
                            help="timed samples per point; the exponent's interval comes from "
                                 "them")
        add_out_argument(parser)

    def run(self, args) -> int:
        import platform

        from shadowproof.harness import scaling
        from shadowproof.harness.results import write_results
        from shadowproof.raster.context import describe, get_context
        from .scaling import write_scaling_report

        if not 2 <= args.repetitions <= 100:
            raise UsageError(f"--repetitions: {args.repetitions}: expected 2 to 100 (an "
                             "interval needs at least two samples a point)")
        out = default_out(args.out)
        check_writable_dir("-o", out)
        ctx = get_context()
        environment = {**describe(ctx), "cpu": platform.processor() or platform.machine()}
        environment["software_rasteriser"] = "llvmpipe" in environment["gl_renderer"].lower()
        names = args.family or list(scaling.FAMILIES)
        measured = {}
        for name in names:
            measured[name] = scaling.measure_family(
                scaling.FAMILIES[name], large=args.large, repetitions=args.repetitions, ctx=ctx,
                progress=lambda what: print(f"scale: {what}", file=sys.stderr, flush=True))
        document = scaling.document(measured, repetitions=args.repetitions, large=args.large,
                                    environment=environment)
        out.mkdir(parents=True, exist_ok=True)
        write_results(out / "scaling.json", document)
        page = write_scaling_report(document, out)
        print(f"{'family':8s} {'measured':28s} {'cost':16s} {'exponent':>8s}  "
              f"{'95 % interval':16s} {'largest 3':>9s}  95 % interval")
        for row in document["exponents"]:
            g, tail = row["growth"], row["tail"]
            print(f"{row['family']:8s} {row['measured']:28s} {row['cost']:16s} "
                  f"{g['exponent']:8.3f}  {g['interval']:16s} {tail['exponent']:9.3f}  "
                  f"{tail['interval']}")
        print("\nclaims:")
        for v in document["verdicts"]:
            print(f"  {v['claim']}: exponent {v['growth']['exponent']:.3f} "
                  f"({v['growth']['interval']}), expected {v['expected']}: "
                  f"{'holds' if v['holds'] else 'does not hold'}")
        if environment["software_rasteriser"]:
            print(f"\nnote: GPU times come from a software rasteriser "
                  f"({environment['gl_renderer']}); they rank growth on this CPU, not on "
                  "graphics hardware. Work counters do not depend on the machine.")
        print(f"wrote {out / 'scaling.json'} and {page}")
        return EXIT_OK


class Bias(Command):
    name = "bias"
    help = ("the feasible depth-bias window per scene light, predicted from the reference's "
            "geometry for the shadow map `-t shadow_map:...` would fit; --verify measures it")

    @staticmethod
    def add_arguments(parser):
        from shadowproof.harness.bias import DEFAULT_MAX_RATE

        parser.add_argument("targets", nargs="*", metavar="TARGET",
                            help="built-in scene or suite name, scene .toml or suite .toml "
                                 "(default: the default suite)")
        parser.add_argument("-t", "--technique", default="shadow_map",
                            help="the shadow map analysed: its resolution and cull mode fix "
                                 "the projection (default: shadow_map's defaults)")
        parser.add_argument("--max-rate", type=float, default=DEFAULT_MAX_RATE,
                            help="largest acceptable acne and lost-shadow rate")
        parser.add_argument("--steps", type=int, default=16,
                            help="values in each predicted curve (and in the --verify sweep)")
        parser.add_argument("--verify", action="store_true",
                            help="run the real shadow_map at each value and overlay the "
                                 "measured rates on the predicted curves")
        add_out_argument(parser)
        add_cache_argument(parser)
        parser.add_argument("--no-cache", action="store_true", help="trace references afresh")
        parser.add_argument("--allow-outside-paths", action="store_true",
                            help="let scene files name meshes outside their own folder")

    def run(self, args) -> int:
        from shadowproof.harness import bias
        from shadowproof.harness.results import write_results
        from shadowproof.harness.suite import make_plan
        from shadowproof.raster import registry
        from shadowproof.reference import Reference, ReferenceCache
        from .bias import write_bias_report
        from shadowproof import scenes

        if not (0.0 <= args.max_rate < 1.0):
            raise UsageError(f"--max-rate: {args.max_rate}: expected a share in [0, 1)")
        if not 2 <= args.steps <= 200:
            raise UsageError(f"--steps: {args.steps}: expected 2 to 200")
        name, given = registry.parse_spec(args.technique)
        if name != "shadow_map":
            raise UsageError(f"-t: {args.technique!r}: the bias window is computed for "
                             "shadow_map (e.g. -t shadow_map:resolution=1024,cull=back)")
        if any(isinstance(v, list) for v in given.values()):
            raise UsageError(f"-t: {args.technique!r}: give one configuration, not a sweep")
        params = registry.get("shadow_map").resolve_params(given)
        out = default_out(args.out)
        check_writable_dir("-o", out)
        plan = make_plan(args.targets, [])
        loaded = [scenes.resolve_scene(t, allow_outside=args.allow_outside_paths)
                  for t in plan.scene_targets]
        cache = None if args.no_cache else ReferenceCache(args.cache_dir)
        reference = Reference(cache=cache)
        records = []
        ctx = None
        for scene in loaded:
            hard = [k for k, light in enumerate(scene.lights) if not light.is_area]
            if not hard or "hard_shadows" not in scene.effects:
                continue
            frame = reference.frame(scene)
            gpu_scene = None
            for k in hard:
                record = bias.analyse(scene, frame, k, params, max_rate=args.max_rate,
                                      steps=args.steps)
                if args.verify:
                    from shadowproof.harness.scoring import score_hard as score
                    from shadowproof.raster.context import get_context
                    from shadowproof.raster.gpu_scene import GPUScene

                    ctx = ctx or get_context()
                    gpu_scene = gpu_scene or GPUScene(ctx, scene)
                    bias.verify(ctx, gpu_scene, frame, k, params, record, score)
                records.append(record)
                _print_bias_record(record)
            if gpu_scene is not None:
                gpu_scene.release()
        if not records:
            raise UsageError("bias: no scene light with hard shadows among the targets")
        document = {"schema_version": 1, "kind": "bias", "technique": args.technique,
                    "params": params, "verified": args.verify, "lights": records}
        out.mkdir(parents=True, exist_ok=True)
        write_results(out / "bias.json", document)
        page = write_bias_report(document, out)
        print(f"wrote {out / 'bias.json'} and {page}")
        return EXIT_OK


def _window_text(entry: dict) -> str:
    if entry["window"] is None:
        return (f"empty: no value keeps both rates down; at best {entry['unsatisfiable_pixels']} "
                f"pixels stay wrong (at {entry['best']:.4g})")
    low, high = entry["window"]
    return f"{low:.4g} .. {'unbounded' if high is None else f'{high:.4g}'} {entry['unit']}"


def _print_bias_record(record: dict) -> None:
    print(f"{record['scene']} light {record['light']} ({record['light_type']}, map "
          f"{record['resolution']}, cull {record['cull']}): {record['analysed_pixels']} pixels "
          f"analysed, {record['edge_pixels']} at shadow edges left out as aliasing")
    for kind, entry in record["kinds"].items():
        line = f"  {kind:14s} {_window_text(entry)}"
        check = entry.get("check")
        if check:
            if entry["window"] is None:
                line += ("; measured: empty too" if check.get("measured_window_empty")
                         else "; measured: a value works")
            else:
                parts = []
                if check.get("measured_acne_low") is not None:
                    parts.append(f"acne under the rate from {check['measured_acne_low']:.4g}")
                if check.get("measured_lost_high") is not None and record["shadow_pixels"]:
                    parts.append(f"shadow kept up to {check['measured_lost_high']:.4g}")
                ok = [check[k] for k in ("acne_within_one_step", "lost_within_one_step") if k in check]
                verdict = "within one step" if ok and all(ok) else "NOT within one step"
                line += f"; measured: {', '.join(parts)} (step {check['step']:.3g}): {verdict}"
        print(line)
