"""Scene loading: scene-format.md, version 1, and the primitives' local frames."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scene_texts import (
    AREA_LIGHT,
    CAMERA,
    LIGHT,
    MALFORMED,
    MESH_FILES,
    OBJECT,
    SPEC_EXAMPLE,
    TRIANGLE_OBJ,
    obj_scene,
    scene_text,
    write,
)

from shadowproof import scenes
from shadowproof.scenes import SceneError, UserError, limits, load_scene, parse_scene
from shadowproof.scenes.effects import EFFECTS
from shadowproof.scenes.loader import MAX_RESOLUTION_SIDE
from shadowproof.scenes.primitives import (
    PRIMITIVES,
    ParameterError,
    build_primitive,
    primitive_triangle_count,
)
from shadowproof.scenes.transform import transformed


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Divergence-theorem volume: positive exactly when a closed mesh is wound outwards."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def face_normals(vertices, faces):
    n = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def load_text(tmp_path, text, **kwargs):
    return load_scene(write(tmp_path / "scene.toml", text), **kwargs)


# --- the spec example ------------------------------------------------------------------


def test_spec_example_loads_with_its_values(tmp_path):
    path = write(tmp_path / "contact_box.toml", SPEC_EXAMPLE)
    scene = load_scene(path)
    assert scene.name == "contact_box"
    assert scene.description.startswith("A unit cube resting")
    assert scene.tags == ("contact", "peter-panning")
    assert scene.effects == ("hard_shadows",)
    assert scene.source_path == path.resolve()
    cam = scene.camera
    np.testing.assert_array_equal(cam.position, [4.0, -5.0, 3.0])
    np.testing.assert_array_equal(cam.target, [0.0, 0.0, 0.4])
    np.testing.assert_array_equal(cam.up, [0.0, 0.0, 1.0])
    assert (cam.fov_y, cam.resolution, cam.near, cam.far) == (40.0, (640, 480), 0.05, 1000.0)
    (light,) = scene.lights
    assert light.type == "directional" and light.intensity == 1.0 and light.name is None
    np.testing.assert_allclose(light.direction, np.array([-0.4, 0.6, -1.0]) / np.sqrt(1.52))
    ground, cube = scene.objects
    assert (ground.name, cube.name) == ("ground", "cube")
    assert ground.source == "box" and ground.casts_shadows and not ground.material.mirror
    np.testing.assert_array_equal(ground.material.albedo, [0.8, 0.8, 0.8])
    np.testing.assert_allclose(
        [ground.vertices.min(0), ground.vertices.max(0)], [[-10, -10, -0.2], [10, 10, 0.0]]
    )
    np.testing.assert_allclose(
        [cube.vertices.min(0), cube.vertices.max(0)], [[-0.5, -0.5, 0.0], [0.5, 0.5, 1.0]]
    )
    assert cube.vertices.dtype == np.float64 and cube.faces.dtype == np.int64
    assert scene.scoring == scenes.model.Scoring() and scene.reference.seed == 0


def test_parse_scene_accepts_parsed_data_and_names_the_path(tmp_path):
    import tomllib

    data = tomllib.loads(SPEC_EXAMPLE)
    scene = parse_scene(data, tmp_path / "virtual.toml")
    assert scene.name == "contact_box"
    data["camera"]["fov"] = 45
    with pytest.raises(
        SceneError,
        match=r"virtual\.toml: camera\.fov: unknown key "
        r"\(did you mean 'fov_y'\?\)",
    ):
        parse_scene(data, tmp_path / "virtual.toml")


def test_scene_error_is_a_user_error():
    assert issubclass(SceneError, UserError) and issubclass(SceneError, ValueError)


# --- primitives ------------------------------------------------------------------------

CLOSED = [name for name in PRIMITIVES if name != "plane"]


@pytest.mark.parametrize(
    "name, low, high",
    [
        ("box", [-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]),
        ("sphere", [-1, -1, -1], [1, 1, 1]),
        ("uv_sphere", [-1, -1, -1], [1, 1, 1]),
        ("cylinder", [-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]),
        ("cone", [-0.5, -0.5, 0.0], [0.5, 0.5, 1.0]),
        ("capsule", [-0.5, -0.5, -1.0], [0.5, 0.5, 1.0]),  # height 1 between centres, + 2 r
        ("torus", [-1.25, -1.25, -0.25], [1.25, 1.25, 0.25]),
        ("plane", [-0.5, -0.5, 0.0], [0.5, 0.5, 0.0]),
    ],
)
def test_primitive_default_bounds(name, low, high):
    vertices, faces = build_primitive(name, {})
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    assert vertices.shape[1] == 3 and faces.shape[1] == 3
    np.testing.assert_allclose(vertices.min(axis=0), low, atol=1e-12)
    np.testing.assert_allclose(vertices.max(axis=0), high, atol=1e-12)


@pytest.mark.parametrize("name", CLOSED)
def test_closed_primitives_are_wound_outwards(name):
    vertices, faces = build_primitive(name, {})
    assert signed_volume(vertices, faces) > 0
    # every edge is shared by exactly two faces, in opposite directions: closed, consistent
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    directed = {tuple(e) for e in edges.tolist()}
    assert len(directed) == len(edges)
    assert all((b, a) in directed for a, b in directed)


def test_box_extents():
    vertices, faces = build_primitive("box", {"extents": [2.0, 4.0, 6.0]})
    np.testing.assert_allclose(vertices.max(axis=0) - vertices.min(axis=0), [2, 4, 6])
    np.testing.assert_allclose(vertices.mean(axis=0), 0, atol=1e-12)
    assert len(faces) == 12


def test_icosphere_vertices_lie_on_the_radius():
    vertices, faces = build_primitive("sphere", {"radius": 2.0, "subdivisions": 1})
    np.testing.assert_allclose(np.linalg.norm(vertices, axis=1), 2.0)
    assert len(faces) == 20 * 4


def test_uv_sphere_has_poles_on_z_and_exact_counts():
    vertices, faces = build_primitive("uv_sphere", {"radius": 3.0, "segments": 8, "rings": 4})
    assert len(vertices) == 2 + 8 * (4 - 1)
    assert len(faces) == 2 * 8 * (4 - 1)
    poles = vertices[np.abs(vertices[:, 2]) == 3.0]
    np.testing.assert_allclose(poles, [[0, 0, 3], [0, 0, -3]])
    np.testing.assert_allclose(np.linalg.norm(vertices, axis=1), 3.0)


def test_cylinder_axis_is_z_and_centred():
    vertices, _ = build_primitive("cylinder", {"radius": 2.0, "height": 3.0, "sections": 16})
    np.testing.assert_allclose(np.sort(np.unique(vertices[:, 2])), [-1.5, 1.5])
    assert np.all(np.hypot(vertices[:, 0], vertices[:, 1]) <= 2.0 + 1e-12)


def test_cone_base_at_zero_apex_on_plus_z():
    vertices, _ = build_primitive("cone", {"radius": 0.5, "height": 2.0})
    top = vertices[vertices[:, 2] == vertices[:, 2].max()]
    np.testing.assert_allclose(top, [[0.0, 0.0, 2.0]])
    base = vertices[vertices[:, 2] == 0.0]
    assert len(base) >= 32
    np.testing.assert_allclose(vertices[:, 2].min(), 0.0)


def test_capsule_height_is_between_hemisphere_centres():
    vertices, _ = build_primitive("capsule", {"radius": 1.0, "height": 4.0})
    np.testing.assert_allclose([vertices[:, 2].min(), vertices[:, 2].max()], [-3.0, 3.0])
    np.testing.assert_allclose(np.hypot(vertices[:, 0], vertices[:, 1]).max(), 1.0)


def test_torus_axis_is_z():
    vertices, _ = build_primitive("torus", {"major_radius": 2.0, "minor_radius": 0.5})
    ring = np.hypot(vertices[:, 0], vertices[:, 1])
    np.testing.assert_allclose([ring.min(), ring.max()], [1.5, 2.5], atol=1e-12)
    np.testing.assert_allclose(np.abs(vertices[:, 2]).max(), 0.5, atol=1e-12)


def test_plane_is_two_triangles_facing_plus_z():
    vertices, faces = build_primitive("plane", {"size": [4.0, 2.0]})
    assert faces.shape == (2, 3)
    np.testing.assert_allclose(face_normals(vertices, faces), [[0, 0, 1], [0, 0, 1]])
    np.testing.assert_allclose([vertices.min(0), vertices.max(0)], [[-2, -1, 0], [2, 1, 0]])


@pytest.mark.parametrize(
    "name, params, parameter, match",
    [
        ("teapot", {}, "primitive", "unknown primitive 'teapot'; valid primitives: box"),
        ("box", {"extent": [1, 1, 1]}, "extent", "valid parameters: extents"),
        ("box", {"extents": [1, 1]}, "extents", "expected an array of 3 finite numbers > 0"),
        ("sphere", {"radius": 0}, "radius", "expected a finite number > 0"),
        ("sphere", {"subdivisions": 8}, "subdivisions", r"expected an integer in \[0, 7\]"),
        ("cylinder", {"sections": 2}, "sections", r"integer in \[3, 4096\]"),
        ("cone", {"height": True}, "height", "got True"),
        ("torus", {"minor_radius": 1.0}, "minor_radius", "below major_radius"),
    ],
)
def test_build_primitive_rejects_bad_parameters(name, params, parameter, match):
    with pytest.raises(ParameterError, match=match) as info:
        build_primitive(name, params)
    assert info.value.parameter == parameter


# --- transforms ------------------------------------------------------------------------


def cube_scene(transform: str) -> str:
    return scene_text(
        objects=f'[[objects]]\nname = "cube"\nmesh = {{ primitive = "box" }}\n'
        f"transform = {transform}\n"
    )


def test_transform_scales_then_rotates_then_translates(tmp_path):
    """scale [2, 1, 1], then 90 deg about +Z, then +5 in z: worked by hand,
    local (x, y, z) -> (2x, y, z) -> (-y, 2x, z) -> (-y, 2x, z + 5)."""
    scene = load_text(
        tmp_path,
        cube_scene("{ scale = [2, 1, 1], rotate = [[0, 0, 1, 90]], translate = [0, 0, 5] }"),
    )
    local, _ = build_primitive("box", {})
    expected = np.stack([-local[:, 1], 2 * local[:, 0], local[:, 2] + 5], axis=1)
    np.testing.assert_allclose(scene.objects[0].vertices, expected, atol=1e-12)
    np.testing.assert_allclose(scene.bounds(), [[-0.5, -1, 4.5], [0.5, 1, 5.5]], atol=1e-12)


def test_matrix_form_equals_the_same_trs(tmp_path):
    trs = load_text(
        tmp_path,
        cube_scene("{ scale = [2, 1, 1], rotate = [[0, 0, 1, 90]], translate = [0, 0, 5] }"),
    )
    matrix = load_text(
        tmp_path,
        cube_scene("{ matrix = [[0, -1, 0, 0], [2, 0, 0, 0], [0, 0, 1, 5], [0, 0, 0, 1]] }"),
    )
    np.testing.assert_allclose(matrix.objects[0].vertices, trs.objects[0].vertices, atol=1e-12)
    np.testing.assert_array_equal(matrix.objects[0].faces, trs.objects[0].faces)


def test_rotate_90_about_z_maps_x_to_y(tmp_path):
    write(tmp_path / "tri.obj", TRIANGLE_OBJ)
    scene = load_text(tmp_path, obj_scene("tri.obj", "transform = { rotate = [[0, 0, 1, 90]] }"))
    np.testing.assert_allclose(scene.objects[0].vertices[0], [0, 1, 0], atol=1e-15)


def test_rotations_apply_in_listed_order(tmp_path):
    """+X about Z by 90 is +Y; +Y about X by 90 is +Z (the other order would leave +Y)."""
    write(tmp_path / "tri.obj", TRIANGLE_OBJ)
    scene = load_text(
        tmp_path, obj_scene("tri.obj", "transform = { rotate = [[0, 0, 1, 90], [1, 0, 0, 90]] }")
    )
    np.testing.assert_allclose(scene.objects[0].vertices[0], [0, 0, 1], atol=1e-15)


def test_uniform_scale_number(tmp_path):
    scene = load_text(tmp_path, cube_scene("{ scale = 3 }"))
    np.testing.assert_allclose(scene.bounds(), [[-1.5] * 3, [1.5] * 3])


@pytest.mark.parametrize(
    "transform",
    [
        "{ scale = [-1, 1, 1] }",
        "{ scale = -2 }",
        "{ matrix = [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]] }",
    ],
)
def test_mirroring_transform_keeps_normals_outward(tmp_path, transform):
    scene = load_text(tmp_path, cube_scene(transform))
    cube = scene.objects[0]
    assert signed_volume(cube.vertices, cube.faces) > 0
    # each face normal points away from the centre
    centres = cube.vertices[cube.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", face_normals(cube.vertices, cube.faces), centres) > 0)


# --- lights, materials, effects --------------------------------------------------------

ALL_LIGHTS = """
[[lights]]
type = "point"
position = [0, 0, 5]
intensity = 2.5
name = "bulb"

[[lights]]
type = "spot"
position = [0, 0, 5]
direction = [0, 0, -2]
cone_half_angle = 30

[[lights]]
type = "area"
shape = "rect"
position = [0, 0, 4]
u = [2, 0, 0]
v = [0, 3, 0]

[[lights]]
type = "area"
shape = "disk"
position = [0, 0, 4]
normal = [0, 0, -5]
radius = 0.5

[[lights]]
type = "area"
shape = "sphere"
position = [1, 1, 4]
radius = 0.25
"""


def test_every_light_type_parses(tmp_path):
    point, spot, rect, disk, sphere = load_text(tmp_path, scene_text(lights=ALL_LIGHTS)).lights
    assert (point.type, point.intensity, point.name, point.label) == ("point", 2.5, "bulb", "bulb")
    np.testing.assert_array_equal(point.position, [0, 0, 5])
    np.testing.assert_array_equal(spot.direction, [0, 0, -1])
    assert spot.cone_half_angle == 30.0 and spot.label == "spot"
    assert rect.is_area and rect.shape == "rect"
    np.testing.assert_array_equal([rect.u, rect.v], [[2, 0, 0], [0, 3, 0]])  # full edges
    np.testing.assert_array_equal(disk.normal, [0, 0, -1])
    assert disk.radius == 0.5 and sphere.radius == 0.25 and sphere.shape == "sphere"
    assert sphere.direction is None and sphere.u is None


def test_material_and_casts_shadows(tmp_path):
    scene = load_text(
        tmp_path,
        scene_text(
            objects=OBJECT
            + (
                "casts_shadows = false\n"
                "material = { albedo = [0.1, 0.2, 0.3], mirror = true, reflectance = 0.5 }\n"
            )
        ),
    )
    ground = scene.objects[0]
    assert not ground.casts_shadows
    np.testing.assert_array_equal(ground.material.albedo, [0.1, 0.2, 0.3])
    assert ground.material.mirror and ground.material.reflectance == 0.5


def test_mirror_reflectance_defaults_to_one(tmp_path):
    scene = load_text(tmp_path, scene_text(objects=OBJECT + "material = { mirror = true }\n"))
    assert scene.objects[0].material.reflectance == 1.0


@pytest.mark.parametrize(
    "lights, material, effects",
    [
        (LIGHT, "", ("hard_shadows",)),
        (AREA_LIGHT, "", ("soft_shadows",)),
        (AREA_LIGHT + LIGHT, "", ("hard_shadows", "soft_shadows")),
        (AREA_LIGHT, "material = { mirror = true }\n", ("soft_shadows", "planar_reflections")),
        (LIGHT, "material = { mirror = false }\n", ("hard_shadows",)),
    ],
)
def test_effects_are_inferred_when_omitted(tmp_path, lights, material, effects):
    scene = load_text(tmp_path, scene_text(lights=lights, objects=OBJECT + material))
    assert scene.effects == effects


@pytest.mark.parametrize(
    "listed, effects",
    [
        ('["planar_reflections", "hard_shadows"]', ("hard_shadows", "planar_reflections")),
        ("[]", ()),
    ],
)
def test_listed_effects_are_kept_in_canonical_order(tmp_path, listed, effects):
    scene = load_text(tmp_path, scene_text(top=f"effects = {listed}\n", lights=AREA_LIGHT))
    assert scene.effects == effects
    assert all(e in EFFECTS for e in scene.effects)


def test_scoring_and_reference_tables(tmp_path):
    scene = load_text(
        tmp_path,
        scene_text(
            objects=OBJECT
            + (
                "\n[scoring]\nedge_tolerance_px = 2\ncontact_distance = 0.1\n"
                "\n[reference]\nsamples = 64\nseed = 7\ntarget_stderr = 0.02\n"
            )
        ),
    )
    assert scene.scoring.edge_tolerance_px == 2.0 and scene.scoring.contact_distance == 0.1
    assert scene.contact_distance == 0.1
    assert (scene.reference.samples, scene.reference.seed) == (64, 7)
    assert scene.reference.target_stderr == 0.02


def test_resolution_at_the_limit_is_accepted(tmp_path):
    camera = CAMERA + f"resolution = [{MAX_RESOLUTION_SIDE}, 1]\n"
    assert load_text(tmp_path, scene_text(camera=camera)).camera.width == MAX_RESOLUTION_SIDE


# --- mesh files ------------------------------------------------------------------------


def test_obj_quads_are_triangulated(tmp_path):
    write(tmp_path / "quad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    obj = load_text(tmp_path, obj_scene("quad.obj")).objects[0]
    assert obj.faces.shape == (2, 3) and obj.source == "quad.obj"
    np.testing.assert_allclose(face_normals(obj.vertices, obj.faces), [[0, 0, 1]] * 2)


def test_degenerate_triangles_and_their_vertices_are_dropped(tmp_path):
    write(
        tmp_path / "mixed.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nv 6 6 6\nf 1 2 3\nf 1 4 5\nf 2 2 3\n",
    )
    obj = load_text(tmp_path, obj_scene("mixed.obj")).objects[0]
    np.testing.assert_array_equal(obj.faces, [[0, 1, 2]])
    np.testing.assert_array_equal(obj.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


def test_mesh_in_a_subfolder_resolves_against_the_scene(tmp_path, monkeypatch):
    write(tmp_path / "meshes" / "tri.obj", TRIANGLE_OBJ)
    scene_path = write(tmp_path / "scene.toml", obj_scene("meshes/tri.obj"))
    monkeypatch.chdir(tmp_path.parent)  # the working directory must not matter
    assert len(load_scene(scene_path).objects[0].faces) == 1


def test_allow_outside_accepts_a_path_outside_the_scene_folder(tmp_path):
    write(tmp_path / "tri.obj", TRIANGLE_OBJ)
    path = write(tmp_path / "scene" / "scene.toml", obj_scene("../tri.obj"))
    with pytest.raises(SceneError, match=r"objects\[0\]\.mesh\.file: .*outside the scene's folder"):
        load_scene(path)
    assert len(load_scene(path, allow_outside=True).objects[0].faces) == 1


def test_symlink_out_of_the_scene_folder_is_refused(tmp_path):
    write(tmp_path / "tri.obj", TRIANGLE_OBJ)
    (tmp_path / "scene").mkdir()
    (tmp_path / "scene" / "link.obj").symlink_to(tmp_path / "tri.obj")
    path = write(tmp_path / "scene" / "scene.toml", obj_scene("link.obj"))
    with pytest.raises(SceneError, match=r"objects\[0\]\.mesh\.file: 'link\.obj' resolves to"):
        load_scene(path)


def test_unreadable_mesh_file(tmp_path, monkeypatch):
    """A permission error while opening the mesh (simulated: root could read a chmod-0 file)."""
    write(tmp_path / "locked.obj", TRIANGLE_OBJ)
    real_open = open

    def open_refusing_meshes(file, *args, **kwargs):
        if str(file).endswith("locked.obj"):
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(scenes.mesh_files, "open", open_refusing_meshes, raising=False)
    with pytest.raises(
        SceneError,
        match=r"objects\[0\]\.mesh\.file: 'locked\.obj': cannot read "
        r".*locked\.obj: Permission denied",
    ):
        load_text(tmp_path, obj_scene("locked.obj"))


@pytest.mark.parametrize("text, key, fragment", MALFORMED)
def test_malformed_scene_names_file_and_key(tmp_path, text, key, fragment):
    folder = tmp_path / "scenes"
    for name, content in MESH_FILES.items():
        write(folder / name, content)
    write(tmp_path / "outside.obj", TRIANGLE_OBJ)
    path = write(folder / "broken.toml", text)
    pattern = re.escape(f"{key}: ") + ".*" + re.escape(fragment)
    with pytest.raises(SceneError, match=pattern) as info:
        load_scene(path)
    assert info.value.key == key
    assert str(info.value).startswith(f"{path}: {key}: ")


def test_there_are_at_least_thirty_malformed_cases():
    assert len({p.id for p in MALFORMED}) == len(MALFORMED) >= 30


def test_invalid_toml_reports_the_line(tmp_path):
    path = write(tmp_path / "bad.toml", 'name = "x"\n[camera\nposition = [0, 0, 0]\n')
    with pytest.raises(SceneError, match=r"bad\.toml: invalid TOML: .*line 2") as info:
        load_scene(path)
    assert info.value.key == ""


def test_missing_scene_file(tmp_path):
    with pytest.raises(SceneError, match=r"nope\.toml: cannot read the scene file"):
        load_scene(tmp_path / "nope.toml")


# --- built-in scenes and resolve_scene -------------------------------------------------


def test_builtin_scenes_are_listed_sorted_and_load(tmp_path, monkeypatch):
    write(tmp_path / "zeta.toml", scene_text(name="zeta"))
    write(tmp_path / "alpha.toml", scene_text(name="alpha"))
    write(tmp_path / "notes.md", "not a scene")
    monkeypatch.setattr(scenes, "BUILTIN_DIR", tmp_path)
    assert scenes.builtin_scene_names() == ["alpha", "zeta"]
    assert scenes.load_builtin("zeta").name == "zeta"
    assert scenes.resolve_scene("alpha").name == "alpha"
    with pytest.raises(
        SceneError,
        match=r"teapot: not a scene file \(\.toml\) and not a "
        r"built-in scene; built-in scenes: alpha, zeta",
    ):
        scenes.load_builtin("teapot")


def test_shipped_builtin_scenes_all_load():
    for name in scenes.builtin_scene_names():
        assert scenes.load_builtin(name).name == name


def test_resolve_scene_loads_a_toml_path(tmp_path):
    path = write(tmp_path / "mine.toml", scene_text(name="mine"))
    assert scenes.resolve_scene(str(path)).name == "mine"
    with pytest.raises(SceneError, match=r"absent\.toml: no such scene file"):
        scenes.resolve_scene(str(tmp_path / "absent.toml"))


def test_resolve_scene_passes_allow_outside(tmp_path):
    write(tmp_path / "tri.obj", TRIANGLE_OBJ)
    path = write(tmp_path / "scene" / "s.toml", obj_scene("../tri.obj"))
    with pytest.raises(SceneError, match="outside the scene's folder"):
        scenes.resolve_scene(str(path))
    assert scenes.resolve_scene(str(path), allow_outside=True).objects[0].name == "m"


# --- limits: what a run can hold (issue 12, items 6-8) ---------------------------------


@pytest.mark.parametrize(
    "name, params",
    [
        (name, params)
        for name in PRIMITIVES
        for params in ({}, {"sections": 5}, {"segments": 7, "rings": 3}, {"subdivisions": 2})
        if all(k in PRIMITIVES[name] for k in params)
    ],
)
def test_predicted_triangle_count_is_the_built_count(name, params):
    """The loader refuses oversized primitives from this count, before building them."""
    _, faces = build_primitive(name, params)
    assert primitive_triangle_count(name, params) == len(faces)


def test_triangle_budget_spans_every_object(tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "MAX_TRIANGLES", 24)  # two boxes of 12
    box = '[[objects]]\nname = "b{}"\nmesh = {{ primitive = "box" }}\n'
    scene = load_text(tmp_path, scene_text(objects=box.format(0) + box.format(1)))
    assert scene.triangle_count == 24
    three = box.format(0) + box.format(1) + box.format(2)
    with pytest.raises(
        SceneError,
        match=r"objects\[2\]\.mesh: box with its defaults has 12 "
        r"triangles; a scene may hold at most 24 triangles "
        r".* the objects before it hold 24",
    ):
        load_text(tmp_path, scene_text(objects=three))


def test_mesh_file_triangles_count_against_the_budget(tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "MAX_TRIANGLES", 3)
    write(tmp_path / "quads.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\nf 1 3 4\n")
    text = scene_text(objects=OBJECT + '[[objects]]\nname = "q"\nmesh = { file = "quads.obj" }\n')
    with pytest.raises(
        SceneError,
        match=r"objects\[1\]\.mesh\.file: 'quads\.obj' has 3 "
        r"triangles; .* the objects before it hold 2",
    ):
        load_text(tmp_path, text)


def test_mtllib_outside_is_accepted_only_when_allowed(tmp_path):
    write(tmp_path / "lib" / "grey.mtl", "newmtl grey\nKd 0.5 0.5 0.5\n")
    write(tmp_path / "scene" / "m.obj", "mtllib ../lib/grey.mtl\n" + TRIANGLE_OBJ)
    path = write(tmp_path / "scene" / "scene.toml", obj_scene("m.obj"))
    with pytest.raises(
        SceneError,
        match=r"'m\.obj': mtllib '\.\./lib/grey\.mtl' resolves to "
        r".*, outside the scene's folder",
    ):
        load_scene(path)
    assert len(load_scene(path, allow_outside=True).objects[0].faces) == 1


def test_unit_vectors_keep_their_precision_at_the_smallest_length(tmp_path):
    """A direction of length MIN_LENGTH normalises exactly; one below it is refused."""
    small = limits.MIN_LENGTH
    lights = LIGHT.replace("[0, 0, -1]", f"[0, 0, {-small!r}]")
    (light,) = load_text(tmp_path, scene_text(lights=lights)).lights
    np.testing.assert_array_equal(light.direction, [0.0, 0.0, -1.0])
    with pytest.raises(SceneError, match=r"lights\[0\]\.direction: .*length at least 1e-09"):
        load_text(tmp_path, scene_text(lights=LIGHT.replace("[0, 0, -1]", "[0, 0, -5e-10]")))


def test_transformed_refuses_a_scene_moved_beyond_float32(tmp_path):
    scene = load_text(tmp_path, scene_text())
    moved = transformed(scene, (1e6, 0.0, 0.0), 1e3)
    np.testing.assert_allclose(moved.camera.position, [1e6, -5e3, 1e3])
    with pytest.raises(
        SceneError,
        match=r"scene\.toml: objects\[0\]: with --translate "
        r"1e\+12,0,0 and --scale 1, the object's geometry "
        r"places a vertex at magnitude 1e\+12",
    ):
        transformed(scene, (1e12, 0.0, 0.0), 1.0)
    with pytest.raises(
        SceneError,
        match=r"camera\.near: with --translate 0,0,0 and --scale "
        r"1e-09, a length becomes 5e-11",
    ):
        transformed(scene, (0.0, 0.0, 0.0), 1e-9)


def test_require_scored_pixels(tmp_path):
    scene = load_text(tmp_path, scene_text())
    hit = np.zeros((3, 4), bool)
    with pytest.raises(
        SceneError,
        match=r"scene\.toml: camera: every one of the 12 primary "
        r"rays misses",
    ):
        limits.require_scored_pixels(scene, hit, [np.ones((3, 4), bool)])
    hit[1, 2] = True
    with pytest.raises(
        SceneError,
        match=r"scene\.toml: lights: no light reaches any of the "
        r"1 pixels",
    ):
        limits.require_scored_pixels(scene, hit, [~hit, None])
    limits.require_scored_pixels(scene, hit, [~hit, hit])  # one scored pixel is enough
    limits.require_scored_pixels(scene, hit, [None])  # reflections only: nothing to check
