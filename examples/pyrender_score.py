"""Render a shadowproof export in pyrender and write what ``shadowproof score`` reads.

    shadowproof export --scene contact_box -o exported/
    PYOPENGL_PLATFORM=egl python examples/pyrender_score.py exported/ --light 0 -o rendered/
    shadowproof score --export-dir exported/ --visibility rendered/visibility.exr --light 0
    shadowproof score --export-dir exported/ --shadowed rendered/on.png \
        --unshadowed rendered/off.png --transfer gamma:2.2 --coverage alpha --light 0 --name png

Needs ``pip install pyrender-maintained`` (the original ``pyrender`` fails on numpy 2).

pyrender's glTF path (through trimesh) imports meshes only: no camera and no lights. So the
camera and light ``K`` are built here from camera.json. The glTF is +Y up (the root node
turns the scene's +Z up into it); trimesh composes the node transforms, so meshes arrive in
glTF world space, and camera.json's poses, which are in the scene's frame, are mapped into
it with camera.json's ``gltf_from_scene``.

Two renders with only light ``K`` and no ambient light: shadowed (``RenderFlags.SHADOWS_*``)
and unshadowed. pyrender's colour is gamma-encoded (``pow(c, 1 / 2.2)``, see
``PYRENDER_GAMMA``); decoded, its shading is identical in both, so ``shadowed /
unshadowed`` is the light's visibility: 1 lit, 0 in shadow, 0 where the unshadowed picture
is black too (facing away, outside the cone), NaN where nothing is drawn. Written:
``on.png`` and ``off.png`` (8-bit RGBA, gamma 2.2 as pyrender shows them, alpha 0 where
nothing is drawn: score them with ``--shadowed on.png --unshadowed off.png --transfer
gamma:2.2 --coverage alpha``), ``on.exr`` and ``off.exr``
(linear float32) and ``visibility.exr`` (their ratio), all row 0 on top at camera.json's
resolution.

pyrender has no point-light shadows: a point light (and an area light, which the export
gives as a point at its centre) is rendered as six shadowed spot lights at its position,
one per cube face, each cone wide enough to cover its face, in six passes whose shadowed and
unshadowed pictures are summed (each pass's shadows are right wherever its cone reaches).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # headless; must precede pyrender

import numpy as np  # noqa: E402
import OpenImageIO as oiio  # noqa: E402
import pyrender  # noqa: E402
import trimesh  # noqa: E402

from shadowproof.harness.interop.external import read_export  # noqa: E402
from shadowproof.scenes.errors import UserError  # noqa: E402
from shadowproof.scenes.gltf_files import GltfError, read_layout  # noqa: E402

#: Half-angle of a spot cone that covers a whole cube face from its centre: the face's
#: corner is atan(sqrt(2)) = 54.74 degrees off its axis; one degree more, so that cones of
#: neighbouring faces overlap instead of leaving a seam.
CUBE_FACE_HALF_ANGLE = math.atan(math.sqrt(2.0)) + math.radians(1.0)

#: Below this unshadowed radiance a pixel counts as unlit (facing away, outside the cone):
#: its visibility is 0 rather than a ratio of rounding noise.
UNLIT_RADIANCE = 1e-6

#: pyrender's fragment shader ends in ``pow(color, 1 / 2.2)`` (shaders/mesh.frag): its 8-bit
#: pictures are gamma-encoded, and dividing them without undoing that moves every fractional
#: (PCF) value, and so the shadow's outline (contact_box's light leak read 8.5 % instead of
#: the linear ratio's figure). ``shadowproof score --transfer gamma:2.2`` undoes the same.
PYRENDER_GAMMA = 2.2

#: Directions of the six cube faces, in the scene's frame.
CUBE_FACES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64
)


def pose_towards(position, direction) -> np.ndarray:
    """A node pose (4, 4) at ``position`` whose -Z axis is ``direction`` (scene frame)."""
    z = -np.asarray(direction, np.float64) / np.linalg.norm(direction)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, np.cross(z, x), z, position
    return m


def load_meshes(gltf: Path) -> pyrender.Scene:
    """The glTF's meshes, with flat normals and their materials, in glTF world space. The
    file is checked first as shadowproof checks a scene's mesh files (its buffers inside
    the export folder, their sizes, the triangles after instancing), so that a damaged or
    hostile export is one line, not whatever trimesh does with it."""
    read_layout(gltf, folder=gltf.parent)
    loaded = trimesh.load(gltf, force="scene", process=False)
    scene = pyrender.Scene(ambient_light=np.zeros(3), bg_color=np.zeros(4))
    for node in loaded.graph.nodes_geometry:
        pose, geometry = loaded.graph[node]
        mesh = pyrender.Mesh.from_trimesh(loaded.geometry[geometry], smooth=False)
        scene.add(mesh, pose=pose)
    return scene


def light_passes(light: dict, gltf_from_scene: np.ndarray):
    """The shadow flag, and (pyrender light, its pose in glTF world space) per render pass,
    for one camera.json light. Only the flag of the light's own type: with SHADOWS_ALL,
    pyrender's shader declares point-light cube samplers that, left unbound, share texture
    unit 0 with a 2D sampler, and Mesa refuses the draw (GL_INVALID_OPERATION)."""
    intensity = light["gltf_intensity"]  # lux for directional, candela otherwise
    if light["type"] == "directional":
        pose = pose_towards(light["node_position"], light["direction"])
        return pyrender.RenderFlags.SHADOWS_DIRECTIONAL, [
            (
                pyrender.DirectionalLight(color=np.ones(3), intensity=intensity),
                gltf_from_scene @ pose,
            )
        ]
    if light["type"] == "spot":
        outer = math.radians(light["cone_half_angle"])
        spot = pyrender.SpotLight(
            color=np.ones(3), intensity=intensity, innerConeAngle=outer - 1e-4, outerConeAngle=outer
        )
        return pyrender.RenderFlags.SHADOWS_SPOT, [
            (spot, gltf_from_scene @ pose_towards(light["position"], light["direction"]))
        ]
    # point (or area, exported as a point): six spot lights, one pass each
    return pyrender.RenderFlags.SHADOWS_SPOT, [
        (
            pyrender.SpotLight(
                color=np.ones(3),
                intensity=intensity,
                innerConeAngle=CUBE_FACE_HALF_ANGLE - 1e-4,
                outerConeAngle=CUBE_FACE_HALF_ANGLE,
            ),
            gltf_from_scene @ pose_towards(light["position"], face),
        )
        for face in CUBE_FACES
    ]


def render(export_dir: Path, light_index: int, out: Path) -> dict[str, Path]:
    camera = read_export(export_dir)  # bounded, parsed strictly, one line if not an export
    name = camera.get("gltf")
    if not isinstance(name, str) or Path(name).name != name or not name.endswith(".gltf"):
        raise GltfError(export_dir / "camera.json", "gltf", f"{name!r} is not a .gltf file name")
    gltf_from_scene = np.array(camera["gltf_from_scene"])
    scene = load_meshes(export_dir / name)
    w, h = camera["resolution"]
    view_to_scene = np.linalg.inv(np.array(camera["view_matrix"]))
    scene.add(
        pyrender.PerspectiveCamera(
            yfov=math.radians(camera["fov_y"]),
            aspectRatio=w / h,
            znear=camera["near"],
            zfar=camera["far"],
        ),
        pose=gltf_from_scene @ view_to_scene,
    )  # pyrender cameras look down -Z too

    renderer = pyrender.OffscreenRenderer(w, h)
    shadowed = np.zeros((h, w, 3), np.float64)
    unshadowed = np.zeros((h, w, 3), np.float64)
    drawn = np.zeros((h, w), bool)
    flags = pyrender.RenderFlags.RGBA
    shadow_flag, passes = light_passes(camera["lights"][light_index], gltf_from_scene)
    try:
        for light, pose in passes:
            node = scene.add(light, pose=pose)
            for picture, shadows in (
                (shadowed, shadow_flag),
                (unshadowed, pyrender.RenderFlags.NONE),
            ):
                color, depth = renderer.render(scene, flags=flags | shadows)
                picture += (color[:, :, :3] / 255.0) ** PYRENDER_GAMMA  # linear light
                drawn |= depth > 0
            scene.remove_node(node)
    finally:
        renderer.delete()

    on, off = shadowed.mean(axis=2), unshadowed.mean(axis=2)  # grey: one light, white
    lit = off > UNLIT_RADIANCE
    visibility = np.where(lit, np.divide(on, off, out=np.zeros_like(on), where=lit), 0.0)
    visibility = np.where(drawn, np.clip(visibility, 0.0, 1.0), np.nan).astype(np.float32)

    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "on_png": out / "on.png",
        "off_png": out / "off.png",
        "on_exr": out / "on.exr",
        "off_exr": out / "off.exr",
        "visibility": out / "visibility.exr",
    }
    # pyrender's images are row 0 on top already (it flips OpenGL's rows on read-back).
    for key, picture in (("on", shadowed), ("off", unshadowed)):
        linear = np.clip(picture, 0.0, 1.0).astype(np.float32)
        oiio.ImageBuf(linear).write(str(paths[f"{key}_exr"]), oiio.FLOAT)
        encoded = np.round(255 * linear ** (1.0 / PYRENDER_GAMMA))  # as pyrender shows it
        alpha = np.where(drawn, 255, 0)[:, :, None]  # 0: no surface (score --coverage alpha)
        rgba = np.concatenate([encoded, alpha], axis=2).astype(np.uint8)
        oiio.ImageBuf(rgba).write(str(paths[f"{key}_png"]))
    oiio.ImageBuf(visibility).write(str(paths["visibility"]), oiio.FLOAT)
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("export_dir", type=Path, help="folder written by `shadowproof export`")
    parser.add_argument("--light", type=int, default=0, metavar="K", help="light index")
    parser.add_argument("-o", "--out", type=Path, required=True, metavar="DIR")
    args = parser.parse_args(argv)
    try:
        paths = render(args.export_dir, args.light, args.out)
    except UserError as exc:  # the file, the key and what is wrong, as shadowproof says it
        print(f"pyrender_score: error: {exc}", file=sys.stderr)
        return 2
    for path in paths.values():
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
