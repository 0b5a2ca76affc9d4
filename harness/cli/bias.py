"""``shadowproof bias``: the feasible depth-bias window of a shadow map."""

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
from shadowproof.harness.command import add_cache_argument as _add_cache_argument
from shadowproof.harness.command import add_out_argument as _add_out_argument
from shadowproof.harness.command import check_writable_dir as _check_writable_dir
from shadowproof.harness.command import default_out as _default_out


class Bias(Command):
    name = "bias"
    help = (
        "the feasible depth-bias window per scene light, predicted from the reference's "
        "geometry for the shadow map `-t shadow_map:...` would fit; --verify measures it"
    )

    #: harness.analysis.bias.DEFAULT_MAX_RATE (here so that building the parser imports nothing
    #: heavy; tests/test_bias.py checks they agree).
    DEFAULT_MAX_RATE = 1e-3

    @classmethod
    def add_arguments(cls, parser):
        parser.add_argument(
            "targets",
            nargs="*",
            metavar="TARGET",
            help="built-in scene or suite name, scene .toml or suite .toml "
            "(default: the default suite)",
        )
        parser.add_argument(
            "-t",
            "--technique",
            default="shadow_map",
            help="the shadow map analysed: its resolution and cull mode fix "
            "the projection (default: shadow_map's defaults)",
        )
        parser.add_argument(
            "--max-rate",
            type=float,
            default=cls.DEFAULT_MAX_RATE,
            help="largest acceptable acne and lost-shadow rate",
        )
        parser.add_argument(
            "--steps",
            type=int,
            default=16,
            help="values in each predicted curve (and in the --verify sweep)",
        )
        parser.add_argument(
            "--verify",
            action="store_true",
            help="run the real shadow_map at each value and overlay the "
            "measured rates on the predicted curves",
        )
        _add_out_argument(parser)
        _add_cache_argument(parser)
        parser.add_argument("--no-cache", action="store_true", help="trace references afresh")
        parser.add_argument(
            "--allow-outside-paths",
            action="store_true",
            help="let scene files name meshes outside their own folder",
        )

    def run(self, args) -> int:
        from shadowproof import scenes
        from shadowproof.harness.analysis import bias
        from shadowproof.harness.records.results import write_results
        from shadowproof.harness.run.suite import make_plan
        from shadowproof.reference import Reference, ReferenceCache
        from shadowproof.scenes.model import Effect

        params = _shadow_map_params(args)
        out = _default_out(args.out)
        _check_writable_dir("-o", out)
        plan = make_plan(args.targets, [], allow_outside=args.allow_outside_paths)
        loaded = [
            scenes.resolve_scene(t, allow_outside=args.allow_outside_paths)
            for t in plan.scene_targets
        ]
        cache = None if args.no_cache else ReferenceCache(args.cache_dir)
        reference = Reference(cache=cache)
        records = []
        ctx = None
        for scene in loaded:
            hard = [k for k, light in enumerate(scene.lights) if not light.is_area]
            if not hard or Effect.HARD_SHADOWS not in scene.effects:
                continue
            print(f"bias: {scene.name}: reference", file=sys.stderr, flush=True)
            frame = reference.frame(scene)
            gpu_scene = None
            for k in hard:
                print(
                    f"bias: {scene.name} light {k}: predicted windows", file=sys.stderr, flush=True
                )
                record = bias.analyse(
                    scene, frame, k, params, max_rate=args.max_rate, steps=args.steps
                )
                if args.verify:
                    from shadowproof.harness.analysis import bias_sweep
                    from shadowproof.raster.context import get_context
                    from shadowproof.raster.gpu_scene import GPUScene

                    ctx = ctx or get_context()
                    gpu_scene = gpu_scene or GPUScene(ctx, scene)
                    bias_sweep.verify(
                        ctx,
                        gpu_scene,
                        frame,
                        k,
                        params,
                        record,
                        progress=lambda what, name=scene.name, k=k: print(
                            f"bias: {name} light {k}: {what}", file=sys.stderr, flush=True
                        ),
                    )
                records.append(record)
                _print_bias_record(record)
            if gpu_scene is not None:
                gpu_scene.release()
        if not records:
            raise UsageError("bias: no scene light with hard shadows among the targets")
        document = {
            "schema_version": 1,
            "kind": "bias",
            "technique": args.technique,
            "params": params,
            "verified": args.verify,
            "lights": records,
        }
        out.mkdir(parents=True, exist_ok=True)
        write_results(out / "bias.json", document)
        print(f"wrote {out / 'bias.json'}")
        run_report_verb(out)
        return EXIT_OK


def _shadow_map_params(args) -> dict:
    """The one shadow_map configuration ``-t`` names, resolved; ``--max-rate`` and
    ``--steps`` checked first.

    Raises
    ------
    UsageError
    """
    from shadowproof.raster import registry

    if not (0.0 <= args.max_rate < 1.0):
        raise UsageError(f"--max-rate: {args.max_rate}: expected a share in [0, 1)")
    if not 2 <= args.steps <= 200:
        raise UsageError(f"--steps: {args.steps}: expected 2 to 200")
    name, given = registry.parse_spec(args.technique)
    if name != "shadow_map":
        raise UsageError(
            f"-t: {args.technique!r}: the bias window is computed for "
            "shadow_map (e.g. -t shadow_map:resolution=1024,cull=back)"
        )
    if any(isinstance(v, list) for v in given.values()):
        raise UsageError(f"-t: {args.technique!r}: give one configuration, not a sweep")
    return registry.get("shadow_map").resolve_params(given)


def _window_text(entry: dict) -> str:
    if entry["window"] is None:
        return (
            f"empty: no value keeps both rates down; at best {entry['unsatisfiable_pixels']} "
            f"pixels stay wrong (at {entry['best']:.4g})"
        )
    low, high = entry["window"]
    return f"{low:.4g} .. {'unbounded' if high is None else f'{high:.4g}'} {entry['unit']}"


def _print_bias_record(record: dict) -> None:
    print(
        f"{record['scene']} light {record['light']} ({record['light_type']}, map "
        f"{record['resolution']}, cull {record['cull']}): {record['analysed_pixels']} pixels "
        f"analysed, {record['edge_pixels']} at shadow edges left out as aliasing"
    )
    for kind, entry in record["kinds"].items():
        line = f"  {kind:14s} {_window_text(entry)}"
        check = entry.get("check")
        if check:
            if entry["window"] is None:
                line += (
                    "; measured: empty too"
                    if check.get("measured_window_empty")
                    else "; measured: a value works"
                )
            else:
                parts = []
                if check.get("measured_acne_low") is not None:
                    parts.append(f"acne under the rate from {check['measured_acne_low']:.4g}")
                if check.get("measured_lost_high") is not None and record["shadow_pixels"]:
                    parts.append(f"shadow kept up to {check['measured_lost_high']:.4g}")
                ok = [
                    check[k] for k in ("acne_within_one_step", "lost_within_one_step") if k in check
                ]
                verdict = "within one step" if ok and all(ok) else "NOT within one step"
                line += f"; measured: {', '.join(parts)} (step {check['step']:.3g}): {verdict}"
        print(line)
