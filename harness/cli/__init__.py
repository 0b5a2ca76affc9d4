"""The ``shadowproof`` console script: one Command per verb.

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
    import math
    import os
    from importlib import metadata
    from pathlib import Path

    from shadowproof.harness.command import (
        ENTRY_POINT_GROUP,
        EXIT_ENVIRONMENT,
        EXIT_INTERNAL,
        EXIT_INTERRUPTED,
        EXIT_OK,
        EXIT_REGRESSION,
        EXIT_TERMINATED,
        EXIT_USAGE,
        Command,
        UsageError,
    )
    from shadowproof.harness.command import add_cache_argument as _add_cache_argument
    from shadowproof.harness.command import add_out_argument as _add_out_argument
    from shadowproof.harness.command import check_writable_dir as _check_writable_dir
    from shadowproof.harness.command import default_out as _default_out
    from shadowproof.scenes import limits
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


def _vec3(text: str) -> tuple[float, float, float]:
    """argparse type: ``X,Y,Z`` -> three finite floats."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z (three finite numbers)")
    if max(map(abs, values)) > limits.MAX_COORDINATE:
        raise argparse.ArgumentTypeError(
            f"{text!r}: each of X,Y,Z must be within "
            f"[-{limits.MAX_COORDINATE:g}, "
            f"{limits.MAX_COORDINATE:g}] scene units"
        )
    return values


#: Most processes --jobs starts: one per CPU. Each holds its own GL context and a copy of
#: the scene and reference frame, so more processes than CPUs only cost memory.
MAX_JOBS = os.cpu_count() or 1
#: Most timed repetitions per case: the median of 1000 GPU timer readings is stable far
#: below the timer's resolution, and a larger count only multiplies the run time.
MAX_REPETITIONS = 1000


def _int_at_most(most: int, why: str):
    """argparse type: an integer no larger than ``most`` (lower bounds are checked later)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value > most:
            raise argparse.ArgumentTypeError(f"{value} is more than {most}, {why}")
        return value

    return parse


def _scale_factor(text: str) -> float:
    """argparse type: --scale, a factor within [MIN_SCALE_FACTOR, MAX_SCALE_FACTOR]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if (
        math.isfinite(value)
        and value > 0
        and not (limits.MIN_SCALE_FACTOR <= value <= limits.MAX_SCALE_FACTOR)
    ):
        raise argparse.ArgumentTypeError(
            f"{text}: the scale must be within "
            f"[{limits.MIN_SCALE_FACTOR:g}, "
            f"{limits.MAX_SCALE_FACTOR:g}]"
        )
    return value


def _add_scene_arguments(parser, transforms: bool = False) -> None:
    """Flags about reading scenes; ``transforms`` adds --translate and --scale."""
    parser.add_argument(
        "--allow-outside-paths",
        action="store_true",
        help="let scene files name meshes outside their own folder",
    )
    if transforms:
        parser.add_argument(
            "--translate",
            type=_vec3,
            default=(0.0, 0.0, 0.0),
            metavar="X,Y,Z",
            help="move every scene (camera and lights too) "
            "by this offset: a stability test (default: 0,0,0)",
        )
        parser.add_argument(
            "--scale",
            type=_scale_factor,
            default=1.0,
            help="scale every scene uniformly about the origin (default: 1)",
        )


class Scenes(Command):
    name = "scenes"
    help = "list the built-in scenes and suites"

    def run(self, args) -> int:
        from shadowproof import scenes
        from shadowproof.harness.run.suite import builtin_suite_names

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
        from shadowproof.raster import registry

        for name, cls in registry.techniques().items():
            print(f"{name}  (effects: {', '.join(cls.effects)})")
            if cls.summary:
                print(f"    {cls.summary}")
            for p in cls.params:
                choices = f" one of {'|'.join(map(str, p.choices))}" if p.choices else ""
                print(
                    f"    {p.name:14s} {p.type.__name__:5s} default {p.default!s:8s} "
                    f"{p.doc}{choices}"
                )
        return EXIT_OK


class Run(Command):
    name = "run"
    help = "score techniques against the ray-traced reference; writes OUT/results.json"

    @staticmethod
    def add_arguments(parser):
        from shadowproof.harness.records.results import DEFAULT_REPETITIONS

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
        _add_out_argument(parser)
        parser.add_argument(
            "--jobs",
            type=_int_at_most(MAX_JOBS, "the CPUs of this machine"),
            default=1,
            help=f"cases run in parallel processes, at most the "
            f"{MAX_JOBS} CPUs of this machine (default: 1)",
        )
        parser.add_argument(
            "--no-cache",
            action="store_true",
            help="trace references afresh; neither read nor write the cache",
        )
        _add_cache_argument(parser)
        parser.add_argument(
            "--repetitions",
            default=DEFAULT_REPETITIONS,
            type=_int_at_most(MAX_REPETITIONS, "the most a run times a case"),
            help=f"timed repetitions per case, at most {MAX_REPETITIONS} "
            f"(default: {DEFAULT_REPETITIONS})",
        )
        _add_scene_arguments(parser, transforms=True)
        parser.add_argument(
            "--reference-samples",
            default=None,
            metavar="N",
            type=_int_at_most(
                limits.MAX_REFERENCE_SAMPLES, "the most samples per pixel a run traces"
            ),
            help="area lights: cap of reference samples per pixel, at most "
            f"{limits.MAX_REFERENCE_SAMPLES} (default: the scene's "
            "reference.samples, else 4096)",
        )
        parser.add_argument(
            "--reference-stderr",
            type=float,
            default=None,
            metavar="E",
            help="area lights: target standard error per pixel of the "
            "adaptive reference (default: 0.01)",
        )
        parser.add_argument(
            "--scheduler",
            default=None,
            metavar="ADDRESS|local:N",
            help="run on a Dask cluster: a scheduler's address "
            "(tcp://HOST:PORT), or local:N to start N local worker "
            "processes (default: $SHADOWPROOF_SCHEDULER, else this "
            "machine; needs `pip install 'shadowproof[dask]'`)",
        )
        parser.add_argument(
            "--report",
            action="store_true",
            help="also write the HTML report, as `shadowproof report OUT` does, into OUT/report/",
        )

    def run(self, args) -> int:
        from shadowproof.harness.cli import progress
        from shadowproof.harness.run import runner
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
        try:
            if scheduler is not None:
                results = distributed.run(plan, out, scheduler=scheduler, **options)
            else:
                results = runner.run(plan, out, jobs=args.jobs, **options)
        finally:
            reporter.close()
        print(progress.summary_table(results["cases"]) + "\n")
        print("\n".join(progress.closing_lines(results, out)))
        if args.report:
            _run_report_verb(out)
        print(progress.report_line(out, written=args.report, terminal=sys.stdout.isatty()))
        return EXIT_OK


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
            help="tolerances TOML; None: the built-in tolerances of docs/gating.md",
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
        from shadowproof.harness.compare import gate
        from shadowproof.harness.records import results

        tolerances = gate.load_tolerances(args.tolerances) if args.tolerances else gate.Tolerances()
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
            print(f"\nwrote baseline {args.baseline} ({len(run['cases'])} cases)")
            return EXIT_OK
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


class Score(Command):
    name = "score"
    help = "score images rendered elsewhere; adds cases to OUT/results.json"

    @staticmethod
    def add_arguments(parser):
        parser.add_argument(
            "--scene",
            metavar="SCENE",
            help="built-in scene name or scene "
            ".toml (default with --export-dir: the export's built-in scene)",
        )
        parser.add_argument(
            "--export-dir",
            type=Path,
            metavar="DIR",
            help="folder `shadowproof export` wrote: the scene is its "
            "camera.json's, and must match its content hash",
        )
        parser.add_argument(
            "--visibility",
            type=Path,
            action="append",
            metavar="IMAGE",
            help="the light's visibility at camera resolution, row 0 on top, "
            "first channel (EXR or PNG); once per --light",
        )
        parser.add_argument(
            "--shadowed",
            type=Path,
            action="append",
            metavar="IMAGE",
            help="the light alone, with shadows (no ambient); once per --light",
        )
        parser.add_argument(
            "--unshadowed",
            type=Path,
            action="append",
            metavar="IMAGE",
            help="the same without shadows: visibility = shadowed / unshadowed",
        )
        parser.add_argument(
            "--transfer",
            metavar="linear|srgb|gamma:G",
            help="encoding to undo (default: linear for float files and "
            "--visibility; srgb for 8/16-bit --shadowed/--unshadowed)",
        )
        parser.add_argument(
            "--coverage",
            metavar="alpha|IMAGE",
            help="where the renderer saw a surface: the images' alpha, or a "
            "mask image (< 0.5: none); default: NaN pixels are none",
        )
        parser.add_argument(
            "--light",
            type=int,
            action="append",
            metavar="K",
            help="index of the light each image shows (default 0); repeat "
            "with one image (pair) per light",
        )
        parser.add_argument(
            "--name",
            metavar="NAME",
            help="case name: the case id is <scene>/light<K>/external-NAME "
            "(default: the image's file stem)",
        )
        parser.add_argument(
            "--replace", action="store_true", help="replace a case of the same id already in OUT"
        )
        parser.add_argument(
            "--edge-tolerance-px",
            type=float,
            metavar="X",
            help="edge tolerance in pixels (default: the scene's)",
        )
        texels = parser.add_mutually_exclusive_group()
        texels.add_argument(
            "--texel-footprint-px",
            type=float,
            metavar="X",
            help="the renderer's shadow-map texel, in pixels",
        )
        texels.add_argument(
            "--footprint",
            type=Path,
            metavar="IMAGE",
            help="the texel footprint per pixel, in pixels (first channel)",
        )
        texels.add_argument(
            "--shadow-map",
            metavar="resolution=N[,fit=scene]",
            help="the renderer's map is fitted as the built-in shadow_map fits "
            "its own, at N texels a side: footprint and texel offsets "
            "follow from it",
        )
        _add_out_argument(parser)
        _add_cache_argument(parser)
        _add_scene_arguments(parser)

    @staticmethod
    def _lights(args, external) -> list:
        visibility, shadowed, unshadowed = (
            args.visibility or [],
            args.shadowed or [],
            args.unshadowed or [],
        )
        if visibility and (shadowed or unshadowed):
            raise UsageError("score: give --visibility, or --shadowed with --unshadowed, not both")
        if len(shadowed) != len(unshadowed):
            raise UsageError(
                f"score: {len(shadowed)} --shadowed but {len(unshadowed)} "
                "--unshadowed images; give them in pairs"
            )
        count = len(visibility) or len(shadowed)
        if not count:
            raise UsageError(
                "score: give --visibility IMAGE, or --shadowed IMAGE --unshadowed IMAGE"
            )
        lights = args.light or [0]
        if len(lights) != count:
            raise UsageError(
                f"score: {len(lights)} --light but {count} image(s); give one "
                "image (or pair) per --light, in the same order"
            )
        if len(set(lights)) != len(lights):
            raise UsageError(f"score: --light {lights}: each light once")
        transfer = external.parse_transfer(args.transfer) if args.transfer else None
        items = []
        for k, light in enumerate(lights):
            inputs = (
                external.ScoreInputs(
                    visibility=visibility[k], transfer=transfer, coverage=args.coverage
                )
                if visibility
                else external.ScoreInputs(
                    shadowed=shadowed[k],
                    unshadowed=unshadowed[k],
                    transfer=transfer,
                    coverage=args.coverage,
                )
            )
            items.append(external.LightImages(light, inputs))
        return items

    @staticmethod
    def _fitted_projections(scene, lights, resolution: int) -> dict:
        """Each light's map projection fitted as the built-in shadow_map fits its own
        (raster.light_space: NumPy and trimesh, no GL; imported only for --shadow-map)."""
        import numpy as np

        from shadowproof.harness.scoring.light_texels import projection_record
        from shadowproof.raster.light_space import fit

        soup = scene.camera_relative_soup()
        corners = soup.triangles.reshape(-1, 3).astype(float)
        bounds = np.stack([corners.min(axis=0), corners.max(axis=0)])
        return {
            item.light: projection_record(
                fit(
                    scene.lights[item.light], soup.caster_triangles, bounds, soup.origin, resolution
                ),
                resolution,
            )
            for item in lights
        }

    @staticmethod
    def _footprint(args, external):
        for flag, value in (
            ("--edge-tolerance-px", args.edge_tolerance_px),
            ("--texel-footprint-px", args.texel_footprint_px),
        ):
            if value is not None and not (
                math.isfinite(value) and 0 <= value <= limits.MAX_COORDINATE
            ):
                raise UsageError(f"{flag}: {value:g} is not a size in pixels (finite, >= 0)")
        if args.shadow_map is None:
            return external.Footprint(pixels=args.texel_footprint_px, image=args.footprint)
        fields = dict(item.partition("=")[::2] for item in args.shadow_map.split(","))
        unknown = set(fields) - {"resolution", "fit"}
        if unknown or fields.get("fit", "scene") != "scene":
            raise UsageError(
                f"--shadow-map: {args.shadow_map!r}: expected resolution=N"
                "[,fit=scene] (fit=scene: fitted as the built-in shadow_map)"
            )
        try:
            resolution = int(fields.get("resolution", ""))
        except ValueError:
            resolution = 0
        if not 1 <= resolution <= 65536:
            raise UsageError(
                f"--shadow-map: resolution: {fields.get('resolution')!r} is not "
                "a number of texels in [1, 65536]"
            )
        return resolution

    def run(self, args) -> int:
        from shadowproof import scenes
        from shadowproof.harness.interop import external
        from shadowproof.reference import Reference, ReferenceCache

        lights = self._lights(args, external)
        footprint = self._footprint(args, external)  # a Footprint, or --shadow-map's N
        if args.scene is None and args.export_dir is None:
            raise UsageError("score: give --scene SCENE or --export-dir DIR")
        camera = external.read_export(args.export_dir) if args.export_dir else None
        if args.scene is None and camera["scene"] not in scenes.builtin_scene_names():
            raise UsageError(
                f"{args.export_dir / 'camera.json'}: scene: {camera['scene']!r} is "
                "not a built-in scene; pass its file with --scene"
            )
        scene = scenes.resolve_scene(
            args.scene or camera["scene"], allow_outside=args.allow_outside_paths
        )
        if camera is not None:
            external.check_export(args.export_dir, camera, scene)
        out = _default_out(args.out)
        name = args.name or external.default_name(lights[0].inputs)
        for item in lights:  # every cheap check before the reference is traced
            external.check_light(scene, item.light)
            external.load_inputs(item.inputs, scene.camera.width, scene.camera.height)
        external.check_cases(out, scene, lights, name, args.replace)
        if isinstance(footprint, int):
            footprint = external.Footprint(
                projections=self._fitted_projections(scene, lights, footprint)
            )
        frame = Reference(
            ReferenceCache(args.cache_dir) if args.cache_dir else ReferenceCache()
        ).frame(scene)
        _, cases = external.score_external(
            scene,
            frame,
            lights,
            out,
            name=name,
            replace=args.replace,
            edge_tolerance_px=args.edge_tolerance_px,
            footprint=footprint,
        )
        for item, case in zip(lights, cases):
            m = case["metrics"]
            print(f"{case['id']}  ({item.inputs.label})")
            print(
                "    headline: agreement {}  iou {}  shadow recall {}".format(
                    *(
                        ("null" if m[k] is None else f"{m[k]:.4f}")
                        for k in ("agreement", "iou", "shadow_recall")
                    )
                )
            )
            for warning in case["diagnostics"]["warnings"]:
                print(f"    warning: {warning}")
            for metric, value in m.items():
                print(f"    {metric:24s} {'null' if value is None else format(value, '.6g')}")
        print(f"\nwrote {out / 'results.json'}")
        return EXIT_OK


class Export(Command):
    name = "export"
    help = "write a scene as glTF 2.0 (KHR_lights_punctual) plus camera.json"

    @staticmethod
    def add_arguments(parser):
        parser.add_argument(
            "--scene", required=True, metavar="SCENE", help="built-in scene name or scene .toml"
        )
        parser.add_argument(
            "-o", "--out", type=Path, required=True, metavar="DIR", help="output directory"
        )
        parser.add_argument(
            "--camera-relative",
            action="store_true",
            help="subtract the camera position from every coordinate (for "
            "float32 engines far from the origin); camera.json's "
            "origin records it",
        )
        _add_scene_arguments(parser)

    def run(self, args) -> int:
        from shadowproof import scenes
        from shadowproof.harness.interop.export import export_scene

        scene = scenes.resolve_scene(args.scene, allow_outside=args.allow_outside_paths)
        paths = export_scene(scene, args.out, camera_relative=args.camera_relative)
        for path in paths.values():
            print(f"wrote {path}")
        return EXIT_OK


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
            "run_dir", type=Path, metavar="RUN_DIR", help="a run directory (or its results.json)"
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

        results = load_run_or_baseline(args.run_dir)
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
        import platform

        from shadowproof.harness.analysis import scaling
        from shadowproof.harness.records.results import write_results
        from shadowproof.raster.context import describe, get_context

        if not 2 <= args.repetitions <= 100:
            raise UsageError(
                f"--repetitions: {args.repetitions}: expected 2 to 100 (an "
                "interval needs at least two samples a point)"
            )
        out = _default_out(args.out)
        _check_writable_dir("-o", out)
        ctx = get_context()
        environment = {**describe(ctx), "cpu": platform.processor() or platform.machine()}
        environment["software_rasteriser"] = "llvmpipe" in environment["gl_renderer"].lower()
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
        _run_report_verb(out)
        return EXIT_OK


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
        from shadowproof.raster import registry
        from shadowproof.reference import Reference, ReferenceCache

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
        params = registry.get("shadow_map").resolve_params(given)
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
            if not hard or "hard_shadows" not in scene.effects:
                continue
            frame = reference.frame(scene)
            gpu_scene = None
            for k in hard:
                record = bias.analyse(
                    scene, frame, k, params, max_rate=args.max_rate, steps=args.steps
                )
                if args.verify:
                    from shadowproof.harness.scoring.scorers import score_hard as score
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
        _run_report_verb(out)
        return EXIT_OK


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


COMMANDS = (Run, Scenes, Techniques, Gate, Score, Export, Pareto, Scale, Bias)


def _run_report_verb(folder: Path) -> None:
    """Write the report of a run folder (or the page of a ``scale`` or ``bias`` folder)
    with the ``report`` verb, found through its entry point as the CLI finds it (the
    harness never imports reports); it prints what it wrote."""
    verbs = {command.name: command for command in commands()}
    if "report" in verbs:
        verbs["report"]().run(argparse.Namespace(run_dir=folder, out=None, baseline=None))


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


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="shadowproof",
        description="Score real-time shadow techniques per pixel against Embree ray-traced truth.",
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
        args = build_parser().parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
