"""Write the malformed and hostile scenes and flags of issues 7 and 12 into tests/data.

    python tests/make_bad_inputs.py            # rewrite tests/data/bad_inputs/
    python tests/make_bad_inputs.py --check    # exit 1 if the folder is out of date

The output is deterministic (random bytes come from a fixed seed), and
tests/test_bad_inputs.py regenerates it into a temporary folder and compares, so the
committed files and their counts cannot drift from this script. ``cases.json`` lists
every case with what it must get: ``error`` (exit 2, one line naming the file and key, or
the flag) or ``ok`` (exit 0 and a results.json).
"""

from __future__ import annotations

import filecmp
import json
import random
import sys
import tempfile
from pathlib import Path

from scene_texts import (
    AREA_LIGHT,
    CAMERA,
    LIGHT,
    MALFORMED,
    MESH_FILES,
    OBJECT,
    TRIANGLE_OBJ,
    mesh,
    obj_scene,
    scene_text,
    transform,
)

FOLDER = Path(__file__).resolve().parent / "data" / "bad_inputs"
#: Seed of the random-bytes scene: fixed, so the file is the same on every machine.
RANDOM_BYTES_SEED = 12
SMALL_CAMERA = CAMERA + "resolution = [32, 24]\n"


def _camera(**changes) -> str:
    """The test camera with some of its lines replaced or added."""
    lines = {
        "position": "[0, -5, 1]",
        "target": "[0, 0, 0]",
        "up": "[0, 0, 1]",
        "resolution": "[32, 24]",
    }
    lines.update(changes)
    return "\n[camera]\n" + "".join(f"{k} = {v}\n" for k, v in lines.items())


def _light(kind="directional", **keys) -> str:
    return f'\n[[lights]]\ntype = "{kind}"\n' + "".join(f"{k} = {v}\n" for k, v in keys.items())


def _objects(count: int, primitive: str) -> str:
    return "".join(f'[[objects]]\nname = "o{i}"\nmesh = {{ {primitive} }}\n' for i in range(count))


#: Mesh files of the hostile cases (besides scene_texts.MESH_FILES).
HOSTILE_MESHES = {
    "huge_1e308.obj": "v 0 0 0\nv 1e308 0 0\nv 0 1 0\nf 1 2 3\n",
    "huge_1e39.obj": "v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n",
    "huge_1e13.obj": "v 0 0 0\nv 1 0 0\nv 0 -1e13 0\nf 1 2 3\n",
    "mtllib_outside.obj": "mtllib ../outside.mtl\n" + TRIANGLE_OBJ,
    "mtllib_absolute.obj": "mtllib /etc/passwd\n" + TRIANGLE_OBJ,
    "mtllib_inside.obj": "mtllib inside.mtl\nusemtl grey\n" + TRIANGLE_OBJ,
    "inside.mtl": "newmtl grey\nKd 0.5 0.5 0.5\n",
}


def hostile_scenes() -> list[tuple[str, str | bytes, str, str, str]]:
    """``(id, text, expect, key, fragment)`` for each hostile scene of issue 12."""
    err = "error"
    cases = [
        # item 6: unbounded work from accepted values
        (
            "uv-sphere-4096x4096",
            scene_text(objects=mesh('primitive = "uv_sphere", segments = 4096, rings = 4096')),
            err,
            "objects[0].mesh",
            "has 33546240 triangles; a scene may hold at most 2097152",
        ),
        (
            "uv-sphere-4096x512",
            scene_text(objects=mesh('primitive = "uv_sphere", segments = 4096, rings = 512')),
            err,
            "objects[0].mesh",
            "a scene may hold at most 2097152 triangles",
        ),
        (
            "seven-subdivided-spheres",
            scene_text(objects=_objects(7, 'primitive = "sphere", subdivisions = 7')),
            err,
            "objects[6].mesh",
            "the objects before it hold 1966080",
        ),
        (
            "resolution-16384-square",
            scene_text(camera=_camera(resolution="[16384, 16384]")),
            err,
            "camera.resolution",
            "a frame may have at most 16777216",
        ),
        (
            "resolution-4097x4096",
            scene_text(camera=_camera(resolution="[4097, 4096]")),
            err,
            "camera.resolution",
            "16781312 pixels",
        ),
        (
            "resolution-int64",
            scene_text(camera=_camera(resolution="[9223372036854775807, 1]")),
            err,
            "camera.resolution",
            "too large; each side must be at most 16384",
        ),
        (
            "65-lights",
            scene_text(lights=LIGHT * 65),
            err,
            "lights",
            "got 65 lights; a scene may have at most 64",
        ),
        (
            "4097-objects",
            scene_text(objects=_objects(4097, 'primitive = "plane"')),
            err,
            "objects",
            "got 4097 objects; a scene may have at most 4096",
        ),
        (
            "samples-int64",
            scene_text(objects=OBJECT + "[reference]\nsamples = 9223372036854775807\n"),
            err,
            "reference.samples",
            "expected an integer > 0 and <= 65536",
        ),
        (
            "samples-65537",
            scene_text(objects=OBJECT + "[reference]\nsamples = 65537\n"),
            err,
            "reference.samples",
            "<= 65536",
        ),
        (
            "mirror-bounces-1e6",
            scene_text(objects=OBJECT + "[reference]\nmirror_bounces = 1000000\n"),
            err,
            "reference.mirror_bounces",
            "<= 64",
        ),
        (
            "name-200-chars",
            scene_text(name="a" * 200),
            err,
            "name",
            "(200 characters); expected at most 100",
        ),
        # item 7: tracebacks
        (
            "obj-vertex-1e308",
            obj_scene("huge_1e308.obj"),
            err,
            "objects[0].mesh.file",
            "'huge_1e308.obj': vertex 1 is [1e+308, 0.0, 0.0]; every coordinate must be in",
        ),
        (
            "obj-vertex-1e39",
            obj_scene("huge_1e39.obj"),
            err,
            "objects[0].mesh.file",
            "vertex 1 is [1e+39, 0.0, 0.0]",
        ),
        (
            "obj-vertex-1e13",
            obj_scene("huge_1e13.obj"),
            err,
            "objects[0].mesh.file",
            "every coordinate must be in [-1e+12, 1e+12]",
        ),
        (
            "mesh-file-nul-byte",
            obj_scene("a\\u0000b.obj"),
            err,
            "objects[0].mesh.file",
            "contains a NUL byte",
        ),
        (
            "mesh-file-5000-chars",
            obj_scene("m" * 5000 + ".obj"),
            err,
            "objects[0].mesh.file",
            "cannot read",
        ),
        (
            "box-extents-1e308",
            scene_text(objects=mesh('primitive = "box", extents = [1e308, 1, 1]')),
            err,
            "objects[0].mesh.extents",
            "expected 3 length(s) in [1e-09, 1e+12]",
        ),
        (
            "box-extents-1e-308",
            scene_text(objects=mesh('primitive = "box", extents = [1, 1e-308, 1]')),
            err,
            "objects[0].mesh.extents",
            "length(s) in [1e-09, 1e+12]",
        ),
        (
            "sphere-radius-1e308",
            scene_text(objects=mesh('primitive = "sphere", radius = 1e308')),
            err,
            "objects[0].mesh.radius",
            "expected 1 length(s) in",
        ),
        (
            "plane-size-1e308",
            scene_text(objects=mesh('primitive = "plane", size = [1e308, 1]')),
            err,
            "objects[0].mesh.size",
            "length(s) in",
        ),
        (
            "cylinder-height-1e-308",
            scene_text(objects=mesh('primitive = "cylinder", height = 1e-308')),
            err,
            "objects[0].mesh.height",
            "length(s) in",
        ),
        (
            "torus-1e300",
            scene_text(
                objects=mesh('primitive = "torus", major_radius = 1e300, minor_radius = 1e299')
            ),
            err,
            "objects[0].mesh.major_radius",
            "length(s) in",
        ),
        (
            "radius-huge-integer",
            scene_text(objects=mesh('primitive = "sphere", radius = 99999999999999999999999')),
            err,
            "objects[0].mesh.radius",
            "got 1e+23; expected 1 length(s) in",
        ),
        (
            "matrix-1e308",
            scene_text(
                objects=transform(
                    "matrix = [[1e308, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"
                )
            ),
            err,
            "objects[0].transform.matrix",
            "every entry must be in [-1e+12, 1e+12]",
        ),
        (
            "matrix-translation-1e13",
            scene_text(
                objects=transform(
                    "matrix = [[1, 0, 0, 1e13], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"
                )
            ),
            err,
            "objects[0].transform.matrix",
            "every entry must be in",
        ),
        (
            "matrix-places-at-1e24",
            scene_text(
                objects=transform(
                    "matrix = [[1e12, 0, 0, 0], [0, 1e12, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"
                )
            ),
            err,
            "objects[0].transform",
            "places a vertex at magnitude 5e+12",
        ),
        (
            "matrix-shrinks-1e-11",
            scene_text(
                objects=transform(
                    "matrix = [[1e-11, 0, 0, 0], [0, 1e-11, 0, 0], [0, 0, 1e-11, 0], [0, 0, 0, 1]]"
                )
            ),
            err,
            "objects[0].transform",
            "must span at least 1e-09 units",
        ),
        (
            "scale-1e308",
            scene_text(objects=transform("scale = 1e308")),
            err,
            "objects[0].transform.scale",
            "magnitude must be in [1e-09, 1e+09]",
        ),
        (
            "translate-1e308",
            scene_text(objects=transform("translate = [1e308, 0, 0]")),
            err,
            "objects[0].transform.translate",
            "each component must be in [-1e+12, 1e+12]",
        ),
        (
            "translate-huge-integer",
            scene_text(objects=transform("translate = [0, 100000000000000000000000000000, 0]")),
            err,
            "objects[0].transform.translate",
            "each component must be in",
        ),
        (
            "rotate-axis-1e-320",
            scene_text(objects=transform("rotate = [[1e-320, 0, 1e-320, 90]]")),
            err,
            "objects[0].transform.rotate[0]",
            "the rotation axis must have a length in",
        ),
        (
            "rotate-axis-1e308",
            scene_text(objects=transform("rotate = [[1e308, 1e308, 0, 90]]")),
            err,
            "objects[0].transform.rotate[0]",
            "the rotation axis must have a length in",
        ),
        (
            "edge-tolerance-1e308",
            scene_text(objects=OBJECT + "[scoring]\nedge_tolerance_px = 1e308\n"),
            err,
            "scoring.edge_tolerance_px",
            "expected pixels in (0, 32768]",
        ),
        (
            "contact-distance-1e308",
            scene_text(objects=OBJECT + "[scoring]\ncontact_distance = 1e308\n"),
            err,
            "scoring.contact_distance",
            "expected a length in [1e-09, 1e+12]",
        ),
        (
            "random-bytes",
            random.Random(RANDOM_BYTES_SEED).randbytes(4096),
            err,
            "",
            "not a text file: byte",
        ),
        (
            "invalid-utf8",
            scene_text().encode() + b'description = "caf\xe9"\n',
            err,
            "",
            "is not valid UTF-8",
        ),
        (
            "arrays-nested-5000",
            scene_text(top="tags = " + "[" * 5000 + "]" * 5000 + "\n"),
            err,
            "",
            "nested too deeply to parse",
        ),
        (
            "inline-tables-nested-2000",
            scene_text(top="description = " + "{ a = " * 2000 + "1" + " }" * 2000 + "\n"),
            err,
            "",
            "nested too deeply to parse",
        ),
        (
            "arrays-nested-300",
            scene_text(top="tags = " + "[" * 300 + "]" * 300 + "\n"),
            err,
            "tags[0]",
            "expected a non-empty string",
        ),
        ("nul-byte-in-toml", scene_text() + "\x00\n", err, "", "invalid TOML"),
        ("byte-order-mark", "\ufeff" + scene_text(), err, "", "invalid TOML"),
        ("empty-file", "", err, "name", "missing required key"),
        (
            "duplicate-key",
            scene_text() + 'name = "again"\n',
            err,
            "",
            "invalid TOML: Cannot overwrite a value",
        ),
        # item 8: finite but absurd values
        (
            "far-1e308",
            scene_text(camera=_camera(far="1e308")),
            err,
            "camera.far",
            "expected a length in [1e-09, 1e+12]",
        ),
        (
            "near-1e-300",
            scene_text(camera=_camera(near="1e-300")),
            err,
            "camera.near",
            "expected a length in [1e-09, 1e+12]",
        ),
        (
            "fov-1e-308",
            scene_text(camera=_camera(fov_y="1e-308")),
            err,
            "camera.fov_y",
            "expected degrees in [0.1, 179.9]",
        ),
        (
            "fov-179.99999",
            scene_text(camera=_camera(fov_y="179.99999")),
            err,
            "camera.fov_y",
            "expected degrees in [0.1, 179.9]",
        ),
        (
            "fov-huge-integer",
            scene_text(camera=_camera(fov_y="99999999999999999999999")),
            err,
            "camera.fov_y",
            "expected a finite number in (0, 180)",
        ),
        (
            "light-direction-1e-320",
            scene_text(lights=_light(direction="[1e-320, 0, -1e-320]")),
            err,
            "lights[0].direction",
            "expected a vector of length at least 1e-09",
        ),
        (
            "light-direction-1e308",
            scene_text(lights=_light(direction="[1e308, 0, -1e308]")),
            err,
            "lights[0].direction",
            "each component must be in [-1e+12, 1e+12]",
        ),
        (
            "camera-position-1e308",
            scene_text(camera=_camera(position="[1e308, -5, 1]")),
            err,
            "camera.position",
            "each component must be in",
        ),
        (
            "camera-target-1e308",
            scene_text(camera=_camera(target="[0, 1e308, 0]")),
            err,
            "camera.target",
            "each component must be in",
        ),
        (
            "camera-up-1e-300",
            scene_text(camera=_camera(up="[0, 0, 1e-300]")),
            err,
            "camera.up",
            "expected a vector of length at least 1e-09",
        ),
        (
            "target-1e-11-from-position",
            scene_text(camera=_camera(target="[1e-11, -5, 1]")),
            err,
            "camera.target",
            "within 1e-09 of camera.position",
        ),
        (
            "scale-1e-308",
            scene_text(objects=transform("scale = 1e-308")),
            err,
            "objects[0].transform.scale",
            "magnitude must be in [1e-09, 1e+09]",
        ),
        (
            "scale-vector-1e-300",
            scene_text(objects=transform("scale = [1, 1, 1e-300]")),
            err,
            "objects[0].transform.scale",
            "magnitude must be in",
        ),
        (
            "object-lost-far-away",
            scene_text(
                objects=OBJECT + '[[objects]]\nname = "speck"\n'
                'mesh = { primitive = "box" }\ntransform = { '
                "scale = 1e-6, translate = [1e7, 0, 0] }\n"
            ),
            err,
            "objects[1].transform",
            "2^-20 of its camera distance",
        ),
        (
            "point-light-1e308",
            scene_text(lights=_light("point", position="[0, 0, 1e308]")),
            err,
            "lights[0].position",
            "each component must be in",
        ),
        (
            "sphere-light-radius-1e308",
            scene_text(lights=AREA_LIGHT.replace("radius = 0.5", "radius = 1e308")),
            err,
            "lights[0].radius",
            "expected a length in",
        ),
        (
            "rect-light-edge-1e-300",
            scene_text(
                lights=_light(
                    "area", shape='"rect"', position="[0, 0, 4]", u="[1e-300, 0, 0]", v="[0, 1, 0]"
                )
            ),
            err,
            "lights[0].u",
            "expected a vector of length at least",
        ),
        (
            "disk-light-normal-1e-320",
            scene_text(
                lights=_light(
                    "area",
                    shape='"disk"',
                    position="[0, 0, 4]",
                    normal="[0, 0, -1e-320]",
                    radius="0.5",
                )
            ),
            err,
            "lights[0].normal",
            "expected a vector of length at least",
        ),
        (
            "intensity-1e308",
            scene_text(lights=LIGHT + "intensity = 1e308\n"),
            err,
            "lights[0].intensity",
            "expected an intensity in [0, 1e+12]",
        ),
        (
            "mtllib-outside",
            obj_scene("mtllib_outside.obj"),
            err,
            "objects[0].mesh.file",
            "'mtllib_outside.obj': mtllib '../outside.mtl' resolves to",
        ),
        (
            "mtllib-absolute",
            obj_scene("mtllib_absolute.obj"),
            err,
            "objects[0].mesh.file",
            "mtllib '/etc/passwd' resolves to /etc/passwd, outside the scene's folder",
        ),
        # after the reference is traced: nothing to score
        (
            "camera-sees-nothing",
            scene_text(camera=_camera(target="[0, -10, 5]")),
            err,
            "camera",
            "primary rays misses the geometry, so no pixel can be scored",
        ),
        (
            "light-from-below",
            scene_text(camera=SMALL_CAMERA, lights=_light(direction="[0, 0.2, 1]")),
            err,
            "lights",
            "no light reaches any of the",
        ),
        # valid, if unusual: these run and give finite metrics
        (
            "ok-mtllib-inside",
            obj_scene("mtllib_inside.obj").replace(CAMERA, SMALL_CAMERA)
            + OBJECT.replace('"ground"', '"floor"'),
            "ok",
            "",
            "",
        ),
        (
            "ok-fine-sphere-far-away",
            scene_text(
                camera=_camera(position="[1000000, -999995, 1]", target="[1000000, -1000000, 0]"),
                objects='[[objects]]\nname = "ball"\nmesh = { primitive = "uv_sphere", '
                "segments = 4096, rings = 2 }\ntransform = { translate = "
                "[1000000, -1000000, 1] }\n"
                + OBJECT.replace(
                    "size = [10, 10] }",
                    "size = [10, 10] }\ntransform = { translate = [1000000, -1000000, 0] }",
                ),
            ),
            "ok",
            "",
            "",
        ),
        (
            "ok-seed-int64-max",
            scene_text(
                camera=SMALL_CAMERA,
                lights=_light(direction="[0.3, 0.2, -1]"),
                objects=OBJECT + "[reference]\nseed = 9223372036854775807\n",
            ),
            "ok",
            "",
            "",
        ),
    ]
    return cases


def flag_cases() -> list[tuple[str, list[str], str, str]]:
    """``(id, argv after "run", flag, fragment)``; every one must be refused with exit 2.

    ``{scene}`` is a valid small scene; ``{out}`` is the run's output folder.
    """
    run = ["{scene}", "-o", "{out}"]
    cases = [
        ("jobs-0", ["--jobs", "0"], "--jobs", "is not a positive number of processes"),
        ("jobs-negative", ["--jobs", "-3"], "--jobs", "is not a positive number"),
        ("jobs-100000", ["--jobs", "100000"], "--jobs", "is more than"),
        ("jobs-int64", ["--jobs", "9223372036854775807"], "--jobs", "is more than"),
        ("jobs-word", ["--jobs", "many"], "--jobs", "'many' is not an integer"),
        ("jobs-float", ["--jobs", "1.5"], "--jobs", "'1.5' is not an integer"),
        ("jobs-empty", ["--jobs", ""], "--jobs", "'' is not an integer"),
        ("repetitions-0", ["--repetitions", "0"], "--repetitions", "must be at least 1"),
        ("repetitions-negative", ["--repetitions", "-1"], "--repetitions", "at least 1"),
        (
            "repetitions-1e6",
            ["--repetitions", "1000000"],
            "--repetitions",
            "1000000 is more than 1000",
        ),
        (
            "repetitions-int64",
            ["--repetitions", "9223372036854775807"],
            "--repetitions",
            "is more than 1000",
        ),
        ("repetitions-word", ["--repetitions", "x"], "--repetitions", "'x' is not an integer"),
        ("scale-0", ["--scale", "0"], "--scale", "is not a finite positive number"),
        ("scale-negative", ["--scale", "-2"], "--scale", "is not a finite positive number"),
        ("scale-nan", ["--scale", "nan"], "--scale", "is not a finite positive number"),
        ("scale-inf", ["--scale", "inf"], "--scale", "is not a finite positive number"),
        ("scale-1e308", ["--scale", "1e308"], "--scale", "must be within [1e-09, 1e+09]"),
        ("scale-1e-308", ["--scale", "1e-308"], "--scale", "must be within [1e-09, 1e+09]"),
        ("scale-1e10", ["--scale", "1e10"], "--scale", "must be within"),
        ("scale-word", ["--scale", "big"], "--scale", "'big' is not a number"),
        (
            "scale-shrinks-near-plane",
            ["--scale", "1e-8"],
            "camera.near",
            "with --translate 0,0,0 and --scale 1e-08, a length becomes 5e-10",
        ),
        (
            "translate-1e308",
            ["--translate", "1e308,0,0"],
            "--translate",
            "each of X,Y,Z must be within [-1e+12, 1e+12]",
        ),
        ("translate-1e13", ["--translate", "0,1e13,0"], "--translate", "must be within"),
        ("translate-two", ["--translate", "1,2"], "--translate", "is not X,Y,Z"),
        ("translate-four", ["--translate", "1,2,3,4"], "--translate", "is not X,Y,Z"),
        ("translate-word", ["--translate", "1,x,3"], "--translate", "is not X,Y,Z"),
        ("translate-nan", ["--translate", "nan,0,0"], "--translate", "three finite numbers"),
        ("translate-inf", ["--translate", "0,0,-inf"], "--translate", "three finite numbers"),
        ("translate-empty", ["--translate", ""], "--translate", "is not X,Y,Z"),
        (
            "translate-moves-out",
            ["--translate", "1e12,0,0"],
            "objects[0]",
            "with --translate 1e+12,0,0 and --scale 1, the object's geometry places a vertex",
        ),
        (
            "reference-samples-0",
            ["--reference-samples", "0"],
            "--reference-samples",
            "is not a positive number of samples",
        ),
        (
            "reference-samples-negative",
            ["--reference-samples", "-7"],
            "--reference-samples",
            "positive number of samples",
        ),
        (
            "reference-samples-int64",
            ["--reference-samples", "9223372036854775807"],
            "--reference-samples",
            "is more than 65536",
        ),
        (
            "reference-samples-100000",
            ["--reference-samples", "100000"],
            "--reference-samples",
            "100000 is more than 65536",
        ),
        (
            "reference-samples-word",
            ["--reference-samples", "lots"],
            "--reference-samples",
            "'lots' is not an integer",
        ),
        (
            "reference-stderr-1",
            ["--reference-stderr", "1"],
            "--reference-stderr",
            "is not in [0, 1)",
        ),
        (
            "reference-stderr-negative",
            ["--reference-stderr", "-0.1"],
            "--reference-stderr",
            "is not in [0, 1)",
        ),
        (
            "reference-stderr-nan",
            ["--reference-stderr", "nan"],
            "--reference-stderr",
            "is not in [0, 1)",
        ),
        (
            "reference-stderr-word",
            ["--reference-stderr", "tiny"],
            "--reference-stderr",
            "invalid float value",
        ),
        ("technique-unknown", ["-t", "ray_marching"], "ray_marching", "unknown technique"),
        ("technique-bad-value", ["-t", "shadow_map:resolution=0"], "resolution", ""),
        ("technique-bad-param", ["-t", "shadow_map:bogus=1"], "bogus", ""),
        ("technique-word-value", ["-t", "shadow_map:resolution=abc"], "resolution", ""),
        ("out-under-a-file", ["-o", "{scene}/out"], "-o/--out", "is a file, not a directory"),
        ("unknown-flag", ["--fast"], "--fast", "unrecognized arguments"),
        ("jobs-missing-value", ["--jobs"], "--jobs", "expected one argument"),
    ]
    targets = [  # the target itself is bad: these replace {scene}
        (
            "missing-scene-file",
            ["missing.toml", "-o", "{out}"],
            "missing.toml",
            "no such scene file",
        ),
        (
            "unknown-target",
            ["no_such_scene", "-o", "{out}"],
            "no_such_scene",
            "not a built-in scene",
        ),
    ]
    return [(cid, run + argv, flag, fragment) for cid, argv, flag, fragment in cases] + targets


def write_all(folder: Path) -> dict:
    """Write every case into ``folder`` (which must be empty or absent); return the index."""
    scene_dir = folder / "scenes"
    scene_dir.mkdir(parents=True, exist_ok=True)
    for name, content in {**MESH_FILES, **HOSTILE_MESHES}.items():
        (scene_dir / name).write_bytes(content.encode("latin-1"))
    (folder / "outside.obj").write_text(TRIANGLE_OBJ)
    (folder / "outside.mtl").write_text("newmtl grey\nKd 0.5 0.5 0.5\n")
    (folder / "valid_small.toml").write_text(scene_text(camera=SMALL_CAMERA, name="valid_small"))
    scenes = []
    for param in MALFORMED:
        text, key, fragment = param.values
        scenes.append((f"malformed-{param.id}", text, "error", key, fragment))
    scenes += [(f"hostile-{cid}", *rest) for cid, *rest in hostile_scenes()]
    index = {"scenes": [], "flags": []}
    for cid, text, expect, key, fragment in scenes:
        path = scene_dir / f"{cid}.toml"
        path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
        index["scenes"].append(
            {
                "id": cid,
                "file": f"scenes/{cid}.toml",
                "expect": expect,
                "key": key,
                "fragment": fragment,
            }
        )
    for cid, argv, flag, fragment in flag_cases():
        index["flags"].append(
            {"id": cid, "argv": argv, "expect": "error", "flag": flag, "fragment": fragment}
        )
    (folder / "cases.json").write_text(json.dumps(index, indent=1) + "\n")
    return index


def differences(expected: Path, actual: Path) -> list[str]:
    """Files that differ, or exist on one side only, between two folders (recursively)."""
    cmp = filecmp.dircmp(expected, actual)
    out = []

    def walk(c, prefix=""):
        out.extend(prefix + n for n in c.left_only + c.right_only + c.diff_files + c.funny_files)
        for name, sub in c.subdirs.items():
            walk(sub, f"{prefix}{name}/")

    walk(cmp)
    return sorted(out)


def generator_main(argv: list[str], folder: Path, write_all, script: str, describe) -> int:
    """A data generator's command line: ``--check`` exits 1 when ``folder`` is not what
    ``write_all`` writes (naming the first differences), else rewrite it and print
    ``describe(index)``."""
    if argv == ["--check"]:
        with tempfile.TemporaryDirectory() as tmp:
            write_all(Path(tmp))
            stale = differences(folder, Path(tmp))
        if stale:
            print(f"{folder} is out of date ({', '.join(stale[:5])}); run python {script}")
            return 1
        return 0
    if folder.exists():
        import shutil

        shutil.rmtree(folder)
    print(f"wrote {describe(write_all(folder))} to {folder}")
    return 0


def main(argv: list[str]) -> int:
    return generator_main(
        argv,
        FOLDER,
        write_all,
        "tests/make_bad_inputs.py",
        lambda index: f"{len(index['scenes'])} scenes and {len(index['flags'])} flag cases",
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
