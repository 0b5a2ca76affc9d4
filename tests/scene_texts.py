"""Scene texts shared by the tests: the spec's example, builders, and the malformed scenes.

Test modules import these from here, never from one another.
"""

from __future__ import annotations

import pytest

#: The light and objects of scene-format.md's example (its contact box).
CONTACT_BOX_LIGHT_AND_OBJECTS = """
[[lights]]
type = "directional"
direction = [-0.4, 0.6, -1.0]

[[objects]]
name = "ground"
mesh = { primitive = "box", extents = [20.0, 20.0, 0.2] }
transform = { translate = [0.0, 0.0, -0.1] }

[[objects]]
name = "cube"
mesh = { primitive = "box" }
transform = { translate = [0.0, 0.0, 0.5] }
"""

#: The example of scene-format.md, copied verbatim.
SPEC_EXAMPLE = (
    """\
name = "contact_box"
description = "A unit cube resting on the ground; its shadow must touch its base."
tags = ["contact", "peter-panning"]
effects = ["hard_shadows"]

[camera]
position = [4.0, -5.0, 3.0]
target = [0.0, 0.0, 0.4]
up = [0.0, 0.0, 1.0]
fov_y = 40
resolution = [640, 480]
"""
    + CONTACT_BOX_LIGHT_AND_OBJECTS
)

CAMERA = """
[camera]
position = [0, -5, 1]
target = [0, 0, 0]
up = [0, 0, 1]
"""
LIGHT = """
[[lights]]
type = "directional"
direction = [0, 0, -1]
"""
OBJECT = """
[[objects]]
name = "ground"
mesh = { primitive = "plane", size = [10, 10] }
"""

TRIANGLE_OBJ = "v 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n"
#: Mesh files the malformed-input cases refer to, written next to the scene.
MESH_FILES = {
    "nan.obj": "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n",
    "no_faces.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    "degenerate.obj": "v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\nf 1 1 2\n",
    "garbage.obj": "this is not a mesh\n\x01\x02\x03",
    "garbage.xyz9": "not a format trimesh knows",
    "truncated.ply": (
        "ply\nformat binary_little_endian 1.0\nelement vertex 3\n"
        "property float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n\x00"
    ),
    "index_out_of_range.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
}


def scene_text(top="", camera=CAMERA, lights=LIGHT, objects=OBJECT, name="test") -> str:
    """A small valid scene, with any section replaced."""
    return f'name = "{name}"\n{top}\n{camera}\n{lights}\n{objects}'


def obj_scene(mesh: str, extra: str = "") -> str:
    return scene_text(objects=f'[[objects]]\nname = "m"\nmesh = {{ file = "{mesh}" }}\n{extra}')


def write(path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


AREA_LIGHT = '[[lights]]\ntype = "area"\nshape = "sphere"\nposition = [0, 0, 3]\nradius = 0.5\n'


# --- malformed input: every case names the file and the key path -----------------------

SPOT = (
    '[[lights]]\ntype = "spot"\nposition = [0, 0, 5]\ndirection = [0, 0, -1]\n'
    "cone_half_angle = {angle}\n"
)
RECT = '[[lights]]\ntype = "area"\nshape = "rect"\nposition = [0, 0, 4]\nu = [1, 0, 0]\nv = {v}\n'


def camera_with(line: str) -> str:
    return CAMERA + line + "\n"


def object_with(line: str) -> str:
    return OBJECT + line + "\n"


def mesh(inline: str) -> str:
    return f'[[objects]]\nname = "m"\nmesh = {{ {inline} }}\n'


def transform(inline: str) -> str:
    return OBJECT + f"transform = {{ {inline} }}\n"


MALFORMED = [
    # unknown keys, at every depth
    pytest.param(
        scene_text(top="colour = 1\n"),
        "colour",
        "unknown key; valid keys: name,",
        id="unknown-top-level",
    ),
    pytest.param(
        scene_text(camera=camera_with("fov = 45")),
        "camera.fov",
        "did you mean 'fov_y'",
        id="unknown-camera",
    ),
    pytest.param(
        scene_text(lights=LIGHT + LIGHT + "cone_half_angle = 20\n"),
        "lights[1].cone_half_angle",
        "unknown key; valid keys for a directional light",
        id="unknown-light",
    ),
    pytest.param(
        scene_text(objects=object_with("colour = [1, 0, 0]")),
        "objects[0].colour",
        "unknown key; valid keys: name, mesh",
        id="unknown-object",
    ),
    pytest.param(
        scene_text(objects=mesh('primitive = "box", extent = [1, 1, 1]')),
        "objects[0].mesh.extent",
        "valid parameters: extents",
        id="unknown-mesh",
    ),
    pytest.param(
        scene_text(objects=mesh('file = "x.obj", scale = 2')),
        "objects[0].mesh.scale",
        "valid keys for a mesh file: file",
        id="unknown-mesh-file-key",
    ),
    pytest.param(
        scene_text(objects=transform("rotation = [[0, 0, 1, 90]]")),
        "objects[0].transform.rotation",
        "did you mean 'rotate'",
        id="unknown-transform",
    ),
    pytest.param(
        scene_text(objects=object_with("material = { shininess = 3 }")),
        "objects[0].material.shininess",
        "valid keys: albedo, mirror, reflectance",
        id="unknown-material",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[scoring]\ntolerance = 1\n"),
        "scoring.tolerance",
        "unknown key",
        id="unknown-scoring",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[reference]\nspp = 4\n"),
        "reference.spp",
        "valid keys: samples, seed",
        id="unknown-reference",
    ),
    # wrong types
    pytest.param(
        scene_text(camera=camera_with('fov_y = "45"')),
        "camera.fov_y",
        "got '45'; expected a finite number in (0, 180)",
        id="fov-string",
    ),
    pytest.param(
        scene_text(camera=camera_with("fov_y = true")), "camera.fov_y", "got True", id="fov-bool"
    ),
    pytest.param(
        scene_text(camera=CAMERA.replace("[0, -5, 1]", "[0, -5]")),
        "camera.position",
        "expected an array of 3 finite numbers",
        id="vec3-short",
    ),
    pytest.param(
        scene_text(camera=CAMERA.replace("[0, -5, 1]", '[0, "a", 1]')),
        "camera.position",
        "expected an array of 3 finite numbers",
        id="vec3-string",
    ),
    pytest.param(
        scene_text(camera=CAMERA.replace("[0, -5, 1]", "[0, nan, 1]")),
        "camera.position",
        "got [0, nan, 1]",
        id="vec3-nan",
    ),
    pytest.param(
        scene_text(camera=camera_with("resolution = [640]")),
        "camera.resolution",
        "expected [width, height], two integers > 0",
        id="resolution-short",
    ),
    pytest.param(
        scene_text(camera=camera_with("resolution = [640.0, 480]")),
        "camera.resolution",
        "two integers",
        id="resolution-float",
    ),
    pytest.param(
        scene_text(camera=camera_with("resolution = [0, 480]")),
        "camera.resolution",
        "integers > 0",
        id="resolution-zero",
    ),
    pytest.param(
        scene_text(camera=camera_with("resolution = [20000, 10]")),
        "camera.resolution",
        "too large; each side must be at most 16384",
        id="resolution-too-large",
    ),
    pytest.param(
        scene_text(lights=LIGHT + "name = 3\n"),
        "lights[0].name",
        "expected a non-empty string",
        id="light-name-type",
    ),
    pytest.param(
        scene_text(objects=object_with('material = { mirror = "yes" }')),
        "objects[0].material.mirror",
        "expected true or false",
        id="mirror-string",
    ),
    pytest.param(
        scene_text(objects=object_with("casts_shadows = 1")),
        "objects[0].casts_shadows",
        "got 1; expected true or false",
        id="casts-int",
    ),
    pytest.param(
        scene_text(top='tags = "contact"\n'),
        "tags",
        "expected an array of strings",
        id="tags-string",
    ),
    pytest.param(
        scene_text(top="objects = [1]\n", objects=""),
        "objects[0]",
        "expected a table",
        id="objects-not-tables",
    ),
    pytest.param(
        scene_text(objects=mesh("file = 3")),
        "objects[0].mesh.file",
        "expected a non-empty string",
        id="mesh-file-number",
    ),
    pytest.param(
        scene_text(
            objects=object_with('mesh = "box"').replace(
                'mesh = { primitive = "plane", size = [10, 10] }\n', ""
            )
        ),
        "objects[0].mesh",
        "got 'box'; expected a table",
        id="mesh-string",
    ),
    # missing required keys
    pytest.param(scene_text(camera=""), "camera", "missing required key", id="missing-camera"),
    pytest.param(
        scene_text(camera=CAMERA.replace("target = [0, 0, 0]\n", "")),
        "camera.target",
        "missing required key",
        id="missing-target",
    ),
    pytest.param(scene_text(lights=""), "lights", "missing required key", id="missing-lights"),
    pytest.param(
        scene_text(top="lights = []\n", lights=""),
        "lights",
        "expected at least one light",
        id="no-lights",
    ),
    pytest.param(scene_text(objects=""), "objects", "missing required key", id="missing-objects"),
    pytest.param(
        scene_text(lights=LIGHT.replace('type = "directional"\n', "")),
        "lights[0].type",
        "missing required key; expected one of 'directional'",
        id="missing-light-type",
    ),
    pytest.param(
        scene_text(lights=SPOT.format(angle=30).replace("direction = [0, 0, -1]\n", "")),
        "lights[0].direction",
        "missing required key for a spot light",
        id="missing-spot-direction",
    ),
    pytest.param(
        scene_text(objects='[[objects]]\nmesh = { primitive = "box" }\n'),
        "objects[0].name",
        "missing required key",
        id="missing-object-name",
    ),
    pytest.param(
        scene_text(objects=mesh("extents = [1, 1, 1]")),
        "objects[0].mesh",
        "exactly one of 'primitive' or 'file'",
        id="mesh-neither",
    ),
    pytest.param(
        scene_text(objects=mesh('primitive = "box", file = "x.obj"')),
        "objects[0].mesh",
        "exactly one of 'primitive' or 'file'",
        id="mesh-both",
    ),
    # out-of-range values and unknown names
    pytest.param(
        scene_text(camera=camera_with("fov_y = 180")),
        "camera.fov_y",
        "got 180; expected a finite number in (0, 180)",
        id="fov-180",
    ),
    pytest.param(
        scene_text(camera=camera_with("near = 0")), "camera.near", "number > 0", id="near-zero"
    ),
    pytest.param(
        scene_text(camera=camera_with("near = 10\nfar = 5")),
        "camera.far",
        "expected 0 < near < far",
        id="near-above-far",
    ),
    pytest.param(
        scene_text(camera=CAMERA.replace("up = [0, 0, 1]", "up = [0, 2, -0.4]")),
        "camera.up",
        "parallel to target - position",
        id="up-parallel",
    ),
    pytest.param(
        scene_text(camera=CAMERA.replace("up = [0, 0, 1]", "up = [0, 0, 0]")),
        "camera.up",
        "expected a non-zero vector",
        id="up-zero",
    ),
    pytest.param(
        scene_text(camera=CAMERA.replace("[0, 0, 0]", "[0, -5, 1]")),
        "camera.target",
        "equal to camera.position",
        id="target-at-position",
    ),
    pytest.param(
        scene_text(lights=LIGHT.replace('"directional"', '"laser"')),
        "lights[0].type",
        "got 'laser'; expected one of 'directional', 'point', 'spot', 'area'",
        id="light-type",
    ),
    pytest.param(
        scene_text(lights='[[lights]]\ntype = "area"\nshape = "triangle"\n'),
        "lights[0].shape",
        "expected one of 'rect', 'disk', 'sphere'",
        id="area-shape",
    ),
    pytest.param(
        scene_text(lights=SPOT.format(angle=90)),
        "lights[0].cone_half_angle",
        "got 90; expected a finite number in (0, 90)",
        id="cone-90",
    ),
    pytest.param(
        scene_text(lights=LIGHT.replace("[0, 0, -1]", "[0, 0, 0]")),
        "lights[0].direction",
        "expected a non-zero vector",
        id="direction-zero",
    ),
    pytest.param(
        scene_text(lights=LIGHT + "intensity = -1\n"),
        "lights[0].intensity",
        "expected a finite number >= 0",
        id="intensity-negative",
    ),
    pytest.param(
        scene_text(lights=RECT.format(v="[-3, 0, 0]")),
        "lights[0].v",
        "parallel to u",
        id="rect-parallel",
    ),
    pytest.param(
        scene_text(lights=AREA_LIGHT.replace("radius = 0.5", "radius = 0")),
        "lights[0].radius",
        "expected a finite number > 0",
        id="radius-zero",
    ),
    pytest.param(scene_text(name="Bad Name"), "name", "[a-z0-9_-]+", id="name-pattern"),
    pytest.param(scene_text(name=""), "name", "expected a non-empty string", id="name-empty"),
    pytest.param(
        scene_text(objects=OBJECT + OBJECT),
        "objects[1].name",
        "already the name of objects[0]; object names must be unique",
        id="duplicate-object-names",
    ),
    pytest.param(
        scene_text(objects=mesh('primitive = "teapot"')),
        "objects[0].mesh.primitive",
        "unknown primitive 'teapot'; valid primitives: box, sphere",
        id="primitive-name",
    ),
    pytest.param(
        scene_text(objects=mesh('primitive = "sphere", radius = -1')),
        "objects[0].mesh.radius",
        "got -1; expected a finite number > 0",
        id="primitive-radius",
    ),
    pytest.param(
        scene_text(objects=mesh('primitive = "sphere", subdivisions = 2.5')),
        "objects[0].mesh.subdivisions",
        "expected an integer in [0, 7]",
        id="primitive-subdivisions",
    ),
    pytest.param(
        scene_text(objects=mesh('primitive = "torus", minor_radius = 2')),
        "objects[0].mesh.minor_radius",
        "below major_radius",
        id="torus-radii",
    ),
    pytest.param(
        scene_text(objects=object_with("material = { albedo = [1.5, 0, 0] }")),
        "objects[0].material.albedo",
        "3 finite numbers in [0, 1]",
        id="albedo-range",
    ),
    pytest.param(
        scene_text(objects=object_with("material = { reflectance = 2 }")),
        "objects[0].material.reflectance",
        "in [0, 1]",
        id="reflectance-range",
    ),
    pytest.param(
        scene_text(
            objects=transform(
                "matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "
                "translate = [1, 2, 3]"
            )
        ),
        "objects[0].transform.matrix",
        "together with translate",
        id="matrix-exclusive",
    ),
    pytest.param(
        scene_text(
            objects=transform("matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]")
        ),
        "objects[0].transform.matrix",
        "singular",
        id="matrix-singular",
    ),
    pytest.param(
        scene_text(objects=transform("matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]")),
        "objects[0].transform.matrix",
        "4 rows of 4 finite numbers",
        id="matrix-3x3",
    ),
    pytest.param(
        scene_text(
            objects=transform("matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]")
        ),
        "objects[0].transform.matrix",
        "expected [0, 0, 0, 1]",
        id="matrix-projective",
    ),
    pytest.param(
        scene_text(objects=transform("scale = [1, 0, 1]")),
        "objects[0].transform.scale",
        "must be non-zero",
        id="scale-zero",
    ),
    pytest.param(
        scene_text(objects=transform('scale = "big"')),
        "objects[0].transform.scale",
        "a number or an array of 3",
        id="scale-string",
    ),
    pytest.param(
        scene_text(objects=transform("rotate = [[0, 0, 1, 90], [0, 0, 0, 45]]")),
        "objects[0].transform.rotate[1]",
        "axis must be non-zero",
        id="rotate-axis",
    ),
    pytest.param(
        scene_text(objects=transform("rotate = [[0, 0, 90]]")),
        "objects[0].transform.rotate[0]",
        "array of 4 finite numbers",
        id="rotate-short",
    ),
    pytest.param(
        scene_text(top='effects = ["shadows"]\n'),
        "effects[0]",
        "got 'shadows'; expected one of hard_shadows, soft_shadows",
        id="effect-name",
    ),
    pytest.param(
        scene_text(top='effects = ["hard_shadows", "hard_shadows"]\n'),
        "effects[1]",
        "listed twice",
        id="effect-twice",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[scoring]\nedge_tolerance_px = 0\n"),
        "scoring.edge_tolerance_px",
        "number > 0",
        id="edge-tolerance",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[scoring]\ncontact_distance = -1\n"),
        "scoring.contact_distance",
        "number > 0",
        id="contact-distance",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[reference]\nsamples = 0\n"),
        "reference.samples",
        "expected an integer > 0",
        id="samples-zero",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[reference]\nsamples = 1.5\n"),
        "reference.samples",
        "expected an integer > 0",
        id="samples-float",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[reference]\nseed = -1\n"),
        "reference.seed",
        "expected an integer >= 0",
        id="seed-negative",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[reference]\nseed = 18446744073709551616\n"),
        "reference.seed",
        "expected an integer >= 0 and <= 2^63 - 1",
        id="seed-too-large",
    ),
    pytest.param(
        scene_text(objects=OBJECT + "[reference]\ntarget_stderr = 0\n"),
        "reference.target_stderr",
        "expected a finite number in (0, 1)",
        id="target-stderr-zero",
    ),
    # mesh files
    pytest.param(
        obj_scene("nan.obj"),
        "objects[0].mesh.file",
        "'nan.obj': vertex 2 is [nan, 1.0, 0.0]; every vertex must be finite",
        id="mesh-nan",
    ),
    pytest.param(
        obj_scene("no_faces.obj"),
        "objects[0].mesh.file",
        "'no_faces.obj' contains no triangles",
        id="mesh-no-faces",
    ),
    pytest.param(
        obj_scene("degenerate.obj"),
        "objects[0].mesh.file",
        "all 3 triangles are degenerate",
        id="mesh-all-degenerate",
    ),
    pytest.param(
        obj_scene("missing.obj"),
        "objects[0].mesh.file",
        "'missing.obj': no such file",
        id="mesh-missing",
    ),
    pytest.param(
        obj_scene("garbage.obj"),
        "objects[0].mesh.file",
        "'garbage.obj' contains no triangles",
        id="mesh-garbage-obj",
    ),
    pytest.param(
        obj_scene("garbage.xyz9"),
        "objects[0].mesh.file",
        "'garbage.xyz9': cannot read",
        id="mesh-unknown-format",
    ),
    pytest.param(
        obj_scene("truncated.ply"),
        "objects[0].mesh.file",
        "'truncated.ply': cannot read",
        id="mesh-truncated-ply",
    ),
    pytest.param(
        obj_scene("index_out_of_range.obj"),
        "objects[0].mesh.file",
        "'index_out_of_range.obj'",
        id="mesh-index-out-of-range",
    ),
    pytest.param(
        obj_scene("../outside.obj"),
        "objects[0].mesh.file",
        "outside the scene's folder",
        id="mesh-escapes-folder",
    ),
    pytest.param(
        obj_scene("/etc/hostname"),
        "objects[0].mesh.file",
        "outside the scene's folder",
        id="mesh-absolute-path",
    ),
]
