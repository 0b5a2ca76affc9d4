"""``shadowproof export``: glTF 2.0 geometry, lights and camera another engine can render from."""

from __future__ import annotations

import importlib
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from helpers import OUTSIDE_SCENE, docs_block_starting

from shadowproof import scenes
from shadowproof.harness import cli
from shadowproof.harness.interop.export import SPOT_HARD_EDGE_RAD, export_scene, world_view_matrix
from shadowproof.raster import registry

SCENE = """
name = "export_box"
description = "far from the origin, every light type"
[camera]
position = [1003.2, -3.6, 2.4]
target = [1000.7, 0.2, 0.2]
up = [0.0, 0.0, 1.0]
resolution = [160, 90]
fov_y = 50
near = 0.1
far = 100
[[lights]]
type = "directional"
direction = [0.9, 0.35, -0.7]
[[lights]]
type = "point"
position = [998.8, -0.9, 2.2]
[[lights]]
type = "spot"
position = [998.5, -1.0, 3.0]
direction = [0.4, 0.3, -1.0]
cone_half_angle = 35
[[lights]]
type = "area"
shape = "rect"
position = [1000.0, 0.0, 3.0]
u = [0.5, 0.0, 0.0]
v = [0.0, 0.5, 0.0]
[[objects]]
name = "ground"
mesh = { primitive = "box", extents = [6.0, 6.0, 0.2] }
transform = { translate = [1000.0, 0.0, -0.1] }
[[objects]]
name = "cube"
mesh = { primitive = "box" }
transform = { translate = [1000.0, 0.0, 0.5] }
casts_shadows = false
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    path = root / "export_box.toml"
    path.write_text(SCENE)
    scene = scenes.resolve_scene(str(path))
    paths = export_scene(scene, root / "out")
    doc = json.loads(paths["gltf"].read_text())
    return scene, paths, doc, json.loads(paths["camera"].read_text())


def _accessor(doc, blob, index):
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    data = np.frombuffer(blob, "<f4", count=acc["count"] * 3, offset=view["byteOffset"])
    return data.reshape(-1, 3).astype(np.float64)


def _node_matrix(node):
    if "matrix" in node:
        return np.array(node["matrix"]).reshape(4, 4).T  # column-major in glTF
    m = np.eye(4)
    m[:3, 3] = node.get("translation", [0, 0, 0])
    return m


def test_geometry_round_trips_in_soup_order(exported):
    scene, paths, doc, _ = exported
    blob = paths["bin"].read_bytes()
    assert doc["asset"]["version"] == "2.0" and doc["buffers"][0]["byteLength"] == len(blob)
    soup = scene.camera_relative_soup()
    mesh_nodes = [n for n in doc["nodes"] if "mesh" in n]
    assert [n["name"] for n in mesh_nodes] == [o.name for o in scene.objects]
    for obj, node in zip(scene.objects, mesh_nodes):
        prim = doc["meshes"][node["mesh"]]["primitives"][0]
        positions = _accessor(doc, blob, prim["attributes"]["POSITION"])
        world = positions + np.array(node["translation"])
        np.testing.assert_allclose(world.reshape(-1, 3, 3), obj.vertices[obj.faces], atol=1e-5)
        first = node["extras"]["shadowproof_first_primitive"]
        span = slice(first, first + len(obj.faces))
        np.testing.assert_allclose(
            world.reshape(-1, 3, 3) - soup.origin, soup.triangles[span], atol=1e-4
        )
        normals = _accessor(doc, blob, prim["attributes"]["NORMAL"])
        np.testing.assert_allclose(normals[::3], soup.normals[span], atol=1e-6)
        assert node["extras"]["casts_shadows"] == obj.casts_shadows
    # Two boxes seen from outside: closed, so single-sided (back faces are never seen).
    assert [m["doubleSided"] for m in doc["materials"]] == [False, False]


def test_an_independent_reader_loads_it(exported):
    scene, paths, _, _ = exported
    loaded = trimesh.load(paths["gltf"], force="scene")
    faces = sum(len(g.faces) for g in loaded.dump())
    assert faces == scene.triangle_count


def test_lights_are_khr_lights_punctual(exported):
    scene, _, doc, camera = exported
    assert "KHR_lights_punctual" in doc["extensionsUsed"]
    lights = doc["extensions"]["KHR_lights_punctual"]["lights"]
    assert [light["type"] for light in lights] == ["directional", "point", "spot", "point"]
    nodes = {
        n["extensions"]["KHR_lights_punctual"]["light"]: n
        for n in doc["nodes"]
        if "extensions" in n
    }
    for k in (0, 2):  # glTF lights shine along their node's -Z (node matrices: scene axes)
        m = _node_matrix(nodes[k])
        np.testing.assert_allclose(-m[:3, 2], scene.lights[k].direction, atol=1e-12)
        np.testing.assert_allclose(m[:3, :3].T @ m[:3, :3], np.eye(3), atol=1e-12)
    # The directional light's node: the centre (1000, 0, 0.4) of the bounds (ground from
    # z = -0.2, cube up to z = 1), backed off against the light's direction by the radius,
    # half the bounds' diagonal sqrt(6**2 + 6**2 + 1.2**2) / 2.
    radius = math.sqrt(3.0**2 + 3.0**2 + 0.6**2)
    np.testing.assert_allclose(
        _node_matrix(nodes[0])[:3, 3],
        np.array([1000.0, 0.0, 0.4]) - radius * scene.lights[0].direction,
        atol=1e-9,
    )
    np.testing.assert_allclose(_node_matrix(nodes[1])[:3, 3], scene.lights[1].position)
    np.testing.assert_allclose(_node_matrix(nodes[2])[:3, 3], scene.lights[2].position)
    spot = lights[2]["spot"]
    assert spot["outerConeAngle"] == pytest.approx(math.radians(35))
    assert spot["outerConeAngle"] - spot["innerConeAngle"] == pytest.approx(SPOT_HARD_EDGE_RAD)
    assert lights[3]["extras"]["shadowproof_area_light"]["shape"] == "rect"
    assert [light["gltf_node"] for light in camera["lights"]] == [
        nodes[k]["name"] for k in range(4)
    ]
    assert [light["gltf_node"] for light in camera["lights"]] == [
        "light0",
        "light1",
        "light2",
        "light3",
    ]


def test_camera_matrices_sample_the_pixel_convention(exported):
    """Points along each pixel's primary ray (scene-format.md) project to that pixel's centre."""
    scene, _, doc, camera = exported
    cam = scene.camera
    view, proj = np.array(camera["view_matrix"]), np.array(camera["projection_matrix"])
    assert camera["resolution"] == [160, 90] and camera["fov_y"] == 50
    w, h = camera["resolution"]
    for depth in (0.5, 7.0, 60.0):
        points = cam.position + depth * cam.ray_directions()
        hom = np.concatenate([points, np.ones(points.shape[:2] + (1,))], axis=-1)
        clip = hom @ (proj @ view).T
        ndc = clip[..., :3] / clip[..., 3:]
        column = (ndc[..., 0] + 1) / 2 * w - 0.5
        row = (1 - ndc[..., 1]) / 2 * h - 0.5
        jj, ii = np.mgrid[0:h, 0:w]
        np.testing.assert_allclose(column, ii, atol=1e-6)
        np.testing.assert_allclose(row, jj, atol=1e-6)
        assert np.all(np.abs(ndc[..., 2]) < 1)  # inside near and far
    node = next(n for n in doc["nodes"] if "camera" in n)
    np.testing.assert_allclose(
        _node_matrix(node), np.linalg.inv(world_view_matrix(cam)), atol=1e-12
    )
    perspective = doc["cameras"][0]["perspective"]
    assert perspective == {
        "yfov": math.radians(50),
        "aspectRatio": 160 / 90,
        "znear": 0.1,
        "zfar": 100.0,
    }
    assert "row 0 at the top" in camera["pixel_convention"]


def test_export_command(capsys, exported, tmp_path):
    scene, _, _, _ = exported
    assert cli.main(["export", "--scene", "contact_box", "-o", str(tmp_path / "x")]) == 0
    assert "camera.json" in capsys.readouterr().out
    assert {p.name for p in (tmp_path / "x").iterdir()} == {
        "contact_box.gltf",
        "contact_box.bin",
        "camera.json",
    }
    assert cli.main(["export", "--scene", "no_such", "-o", str(tmp_path / "y")]) == 2
    assert "no_such" in capsys.readouterr().err


# ------------------------------------------------ the outside renderer of external_renderers.md

DOC = "docs/external_renderers.md"

ROUND_TRIP_SCENE = OUTSIDE_SCENE  # the same two-light cube scene

#: The documented ray caster agrees with the reference on every pixel of this scene (it
#: uses Embree too); the margin allows a pixel or two of a grazing edge elsewhere.
OUTSIDE_AGREEMENT = 0.999


def _doc_block(first_line: str) -> str:
    """The fenced code block of external_renderers.md whose first line is ``first_line``."""
    return docs_block_starting(DOC, first_line)


@pytest.fixture
def round_trip(tmp_path):
    scene_file = tmp_path / "outside_box.toml"
    scene_file.write_text(ROUND_TRIP_SCENE)
    renderer = tmp_path / "outside_render.py"
    renderer.write_text(_doc_block("# outside_render.py"))
    return scene_file, renderer


@pytest.mark.parametrize("light", [0, 1])
def test_documented_outside_renderer_scores_through_the_score_route(
    capsys, tmp_path, round_trip, light
):
    """Only the exported files reach the outside renderer; the view and shadows must match."""
    scene_file, renderer = round_trip
    assert cli.main(["export", "--scene", str(scene_file), "-o", str(tmp_path / "exp")]) == 0
    vis = tmp_path / "visibility.exr"
    subprocess.run(
        [
            sys.executable,
            str(renderer),
            str(tmp_path / "exp" / "outside_box.gltf"),
            str(tmp_path / "exp" / "camera.json"),
            str(light),
            str(vis),
        ],
        check=True,
    )
    out = tmp_path / "scored"
    assert (
        cli.main(
            [
                "score",
                "--scene",
                str(scene_file),
                "--visibility",
                str(vis),
                "--light",
                str(light),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    (case,) = json.loads((out / "results.json").read_text())["cases"]
    assert case["metrics"]["agreement"] >= OUTSIDE_AGREEMENT
    assert case["metrics"]["geometry_mismatch"] <= 0.001 * case["metrics"]["scored_pixels"]


def test_documented_plugin_runs_as_a_technique(capsys, tmp_path, round_trip, monkeypatch):
    """The plugin of the docs, registered as its entry point would register it."""
    scene_file, renderer = round_trip
    package = tmp_path / "outside_raycaster"
    package.mkdir()
    (package / "__init__.py").write_text(_doc_block("# outside_raycaster/__init__.py"))
    (package / "outside_render.py").write_text(renderer.read_text())
    assert 'outside_raycaster = "outside_raycaster:OutsideRayCaster"' in _doc_block(
        "# pyproject.toml"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    plugin = importlib.import_module("outside_raycaster")
    registry.techniques()  # built-ins and installed plugins first
    monkeypatch.setitem(registry._REGISTRY, "outside_raycaster", plugin.OutsideRayCaster)
    monkeypatch.delitem(sys.modules, "outside_raycaster")
    out = tmp_path / "run"
    assert (
        cli.main(
            [
                "run",
                str(scene_file),
                "-t",
                "outside_raycaster",
                "--repetitions",
                "2",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    cases = json.loads((out / "results.json").read_text())["cases"]
    assert len(cases) == 2
    for case in cases:
        assert case["technique"] == "outside_raycaster"
        assert case["metrics"]["agreement"] >= OUTSIDE_AGREEMENT
        assert case["metrics"]["geometry_mismatch"] <= 0.001 * case["metrics"]["scored_pixels"]
        assert case["timing"]["repetitions"] == 2
