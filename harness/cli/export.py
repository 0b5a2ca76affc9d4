"""``shadowproof export``: a scene as glTF with its camera, for another engine."""

from __future__ import annotations

from pathlib import Path

from shadowproof.harness.cli.arguments import (
    add_scene_arguments,
)
from shadowproof.harness.command import (
    EXIT_OK,
    Command,
)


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
        add_scene_arguments(parser)

    def run(self, args) -> int:
        from shadowproof import scenes
        from shadowproof.harness.interop.export import export_scene

        scene = scenes.resolve_scene(args.scene, allow_outside=args.allow_outside_paths)
        paths = export_scene(scene, args.out, camera_relative=args.camera_relative)
        for path in paths.values():
            print(f"wrote {path}")
        return EXIT_OK
