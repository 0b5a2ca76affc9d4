"""Render a shadowproof export in Blender (Cycles or EEVEE, headless) for ``shadowproof score``.

    shadowproof export --scene contact_box -o exported/
    blender -b --factory-startup --python examples/blender_score.py -- \\
        exported/ --light 0 --engine CYCLES -o rendered/
    shadowproof score --export-dir exported/ --shadowed rendered/on.exr \\
        --unshadowed rendered/off.exr --coverage alpha --light 0 --name cycles

(``--engine BLENDER_EEVEE_NEXT`` on Blender 4.2 and later, ``BLENDER_EEVEE`` before.)

Not run in shadowproof's CI: bpy is too large for it. Written against Blender 4.x's Python
API; every setting below is one the docs (docs/external_renderers.md, "Blender") ask for.

The glTF importer converts +Y up to +Z up, so Blender's world is the scene's own frame and
camera.json's positions hold as they are. Two renders of light ``K`` alone, with and without
its shadows, world black (no ambient), direct light only (no bounce: indirect light would
differ between the two and break ``shadowed / unshadowed = visibility``), film transparent
(alpha 0 where nothing is drawn: ``--coverage alpha``), written as linear float EXR.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import bpy  # noqa: E402  (Blender's own Python)

#: Cycles samples per pixel: a hard light's direct lighting needs few; more only cut the
#: noise of the pixel filter's sub-pixel positions.
CYCLES_SAMPLES = 64
#: Pixel filter width (pixels): near 0 samples the pixel centre, as the reference does
#: (scene-format.md's pixel convention); Blender's default 1.5 px blurs every edge.
FILTER_WIDTH_PX = 0.01


def arguments() -> argparse.Namespace:
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("export_dir", type=Path)
    parser.add_argument("--light", type=int, default=0, metavar="K")
    parser.add_argument(
        "--engine", default="CYCLES", choices=("CYCLES", "BLENDER_EEVEE", "BLENDER_EEVEE_NEXT")
    )
    parser.add_argument("-o", "--out", type=Path, required=True)
    return parser.parse_args(argv)


def import_export(export_dir: Path) -> dict:
    camera = json.loads((export_dir / "camera.json").read_text())
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(
        filepath=str(export_dir / camera["gltf"]), export_import_convert_lighting_mode="COMPAT"
    )
    return camera


def set_up(camera: dict, light_index: int, engine: str) -> list:
    """Scene settings; returns the Blender light objects of light ``light_index``."""
    scene = bpy.context.scene
    scene.render.engine = engine
    w, h = camera["resolution"]
    scene.render.resolution_x, scene.render.resolution_y = w, h
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = True
    scene.render.filter_size = FILTER_WIDTH_PX
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.image_settings.color_mode = "RGBA"
    scene.view_settings.view_transform = "Standard"
    if scene.world is None:
        scene.world = bpy.data.worlds.new("black")
    scene.world.use_nodes = False
    scene.world.color = (0.0, 0.0, 0.0)
    if engine == "CYCLES":
        scene.cycles.samples = CYCLES_SAMPLES
        scene.cycles.use_denoising = False
        scene.cycles.max_bounces = 0  # direct light only
        scene.cycles.filter_width = FILTER_WIDTH_PX
    cams = [o for o in scene.objects if o.type == "CAMERA"]
    scene.camera = next(o for o in cams if o.name.startswith(camera["gltf_camera_node"]))
    scene.camera.data.sensor_fit = "VERTICAL"  # its angle is fov_y
    scene.camera.data.angle = math.radians(camera["fov_y"])
    node = camera["lights"][light_index]["gltf_node"]
    chosen = []
    for obj in scene.objects:
        if obj.type != "LIGHT":
            continue
        if obj.name.startswith(node) or (obj.parent and obj.parent.name.startswith(node)):
            chosen.append(obj)
            data = obj.data
            if data.type == "SUN":
                data.angle = 0.0  # Blender's default 0.526 degrees is a soft penumbra
            else:
                data.shadow_soft_size = 0.0  # point and spot radius 0: hard
        else:
            obj.hide_render = True
    if not chosen:
        raise SystemExit(f"no Blender light imported from glTF node {node!r}")
    return chosen


def set_shadows(lights: list, on: bool) -> None:
    for obj in lights:
        data = obj.data
        if hasattr(data, "use_shadow"):
            data.use_shadow = on
        if hasattr(data, "cycles") and hasattr(data.cycles, "cast_shadow"):
            data.cycles.cast_shadow = on


def main() -> int:
    args = arguments()
    camera = import_export(args.export_dir)
    lights = set_up(camera, args.light, args.engine)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, shadows in (("on", True), ("off", False)):
        set_shadows(lights, shadows)
        bpy.context.scene.render.filepath = str(args.out / f"{name}.exr")
        bpy.ops.render.render(write_still=True)
        print(f"wrote {args.out / (name + '.exr')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
