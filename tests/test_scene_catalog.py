"""Issue 27: the scene listing's summaries, read from TOML and OBJ text without building any
mesh, hold what the loaded scenes hold; files the quick reading cannot count are loaded."""

from __future__ import annotations

import pytest
from helpers import LIGHT_DIRECTIONAL, LIGHT_POINT

from shadowproof import scenes
from shadowproof.scenes import catalog
from shadowproof.scenes.errors import SceneError


@pytest.mark.parametrize("name", scenes.builtin_scene_names())
def test_every_builtin_summary_is_what_the_loaded_scene_holds(name):
    summary = catalog.builtin_summary(name)
    scene = scenes.load_builtin(name)
    assert summary.triangle_count == scene.triangle_count
    assert summary.light_types == tuple(light.type for light in scene.lights)
    assert summary.description == scene.description


#: An OBJ of what the quick count reads: corners with texture and normal indices, a
#: comment, an object, a group, a material, normals and texture coordinates, and two degenerate
#: triangles (a repeated corner; three collinear vertices) that the loader drops.
PLAIN_OBJ = """\
# a unit square and two degenerate triangles
o square
v 0 0 0
v 1 0 0
v 1 1 0 0.5 0.5 0.5
v 0 1 0
v 2 0 0
vt 0 0
vn 0 0 1
usemtl none
g face
f 1/1/1 2/1/1 3/1/1
# the second half
f 1//1 3//1 4//1
f 1 2 2
f 1 2 5
"""
#: OBJs whose count only trimesh's own reading can tell: a quad (trimesh splits quads one
#: way and larger polygons another), and a negative (relative) index.
QUAD_OBJ = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"
RELATIVE_OBJ = "v 0 0 0\nv 1 0 0\nv 1 1 0\nf -3 -2 -1\n"


def _obj_scene(folder, obj_text: str):
    """A scene of one OBJ mesh and one box, and what its loaded scene holds."""
    (folder / "mesh.obj").write_text(obj_text)
    path = folder / "scene.toml"
    path.write_text(
        f"""name = "obj_scene"
[camera]
position = [3, -3, 2]
target = [0, 0, 0]
up = [0, 0, 1]
[[lights]]
{LIGHT_DIRECTIONAL}
[[lights]]
{LIGHT_POINT}
[[objects]]
name = "mesh"
mesh = {{ file = "mesh.obj" }}
[[objects]]
name = "box"
mesh = {{ primitive = "box" }}
"""
    )
    return path, scenes.load_scene(path)


def test_an_obj_is_counted_as_the_loader_keeps_it(tmp_path):
    """Two of the file's four triangles are degenerate: the loader (trimesh, then the
    degenerate-triangle check) keeps two, and the quick count says two."""
    path, scene = _obj_scene(tmp_path, PLAIN_OBJ)
    assert catalog.obj_triangle_count(tmp_path / "mesh.obj") == 2 == len(scene.objects[0].faces)
    summary = catalog.read_summary(path)
    assert summary == catalog.SceneSummary(("directional", "point"), "", 2 + 12)
    assert summary.triangle_count == scene.triangle_count


@pytest.mark.parametrize("obj_text", [QUAD_OBJ, RELATIVE_OBJ], ids=["quad", "relative"])
def test_an_obj_the_quick_count_cannot_read_is_loaded_to_be_counted(tmp_path, obj_text):
    path, scene = _obj_scene(tmp_path, obj_text)
    assert catalog.obj_triangle_count(tmp_path / "mesh.obj") is None
    assert catalog.read_summary(path).triangle_count == scene.triangle_count


def test_a_malformed_scene_is_reported_by_the_loader(tmp_path):
    """What the quick reading does not expect is the loader's to report, key and all."""
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\n[[lights]]\ntype = "directional"\n')
    with pytest.raises(SceneError, match="camera"):
        catalog.read_summary(path)


def test_an_unknown_builtin_is_refused():
    with pytest.raises(SceneError, match="not a built-in scene"):
        catalog.builtin_summary("no_such_scene")
