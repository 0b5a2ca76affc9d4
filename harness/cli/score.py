"""``shadowproof score``: an outside renderer's images against the reference."""

from __future__ import annotations

import math
from pathlib import Path

from shadowproof.harness.cli.arguments import (
    add_scene_arguments,
)
from shadowproof.harness.command import (
    EXIT_OK,
    Command,
    UsageError,
)
from shadowproof.harness.command import add_cache_argument as _add_cache_argument
from shadowproof.harness.command import add_out_argument as _add_out_argument
from shadowproof.harness.command import default_out as _default_out
from shadowproof.harness.records.lock import writing
from shadowproof.scenes import limits


def _add_image_arguments(group) -> None:
    """``score``'s images: a visibility, or a shadowed/unshadowed pair, per light."""
    group.add_argument(
        "--visibility",
        type=Path,
        action="append",
        metavar="IMAGE",
        help="the light's visibility at camera resolution, row 0 on top, "
        "first channel (EXR or PNG); once per --light",
    )
    group.add_argument(
        "--shadowed",
        type=Path,
        action="append",
        metavar="IMAGE",
        help="the light alone, with shadows (no ambient); once per --light",
    )
    group.add_argument(
        "--unshadowed",
        type=Path,
        action="append",
        metavar="IMAGE",
        help="the same without shadows: visibility = shadowed / unshadowed",
    )
    group.add_argument(
        "--transfer",
        metavar="linear|srgb|gamma:G",
        help="encoding to undo (default: linear for float files and "
        "--visibility; srgb for 8/16-bit --shadowed/--unshadowed)",
    )
    group.add_argument(
        "--coverage",
        metavar="alpha|IMAGE",
        help="where the renderer saw a surface: the images' alpha, or a "
        "mask image (< 0.5: none); default: NaN pixels are none",
    )
    group.add_argument(
        "--light",
        type=int,
        action="append",
        metavar="K",
        help="index of the light each image shows (default 0); repeat "
        "with one image (pair) per light",
    )


def _add_scoring_arguments(group) -> None:
    """``score``'s case name and how its images are scored (tolerance, texels)."""
    group.add_argument(
        "--name",
        metavar="NAME",
        help="case name: the case id is <scene>/light<K>/external-NAME "
        "(default: the image's file stem)",
    )
    group.add_argument(
        "--replace", action="store_true", help="replace a case of the same id already in OUT"
    )
    group.add_argument(
        "--edge-tolerance-px",
        type=float,
        metavar="X",
        help="edge tolerance in pixels (default: the scene's)",
    )
    texels = group.add_mutually_exclusive_group()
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
        _add_image_arguments(parser.add_argument_group("images (one or a pair per --light)"))
        _add_scoring_arguments(parser.add_argument_group("scoring"))
        _add_out_argument(parser)
        _add_cache_argument(parser)
        add_scene_arguments(parser)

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
    def _with_bias_windows(scene, frame, footprint, edge_tolerance_px):
        """``footprint`` with each light's map bias windows and rate curves
        (harness.analysis.prescription), from which the acne and peter-panning findings
        prescribe; traced once per light (one texel ray a pixel)."""
        import dataclasses

        from shadowproof.harness.analysis.prescription import map_bias

        windows = {
            light: map_bias(scene, frame, light, record, edge_tolerance_px=edge_tolerance_px)
            for light, record in footprint.projections.items()
        }
        return dataclasses.replace(footprint, bias=windows)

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
        if footprint.projections is not None:
            footprint = self._with_bias_windows(scene, frame, footprint, args.edge_tolerance_px)
        with writing(out):  # one writer at a time (harness.records.lock)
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
