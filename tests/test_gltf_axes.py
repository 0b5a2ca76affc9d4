"""The export as a conforming glTF importer sees it: +Y up, node transforms composed as the
glTF 2.0 spec says (section 3.5.3, ``matrix`` or ``T * R * S`` per node, parent first), then
glTF's +Y up turned into +Z up as Blender's importer does it (``(x, y, z) -> (x, -z, y)``).
Every built-in scene must come back in its own world coordinates: object centres and the
camera bit for bit, vertices to float32 rounding of their offsets from the centre."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shadowproof import scenes
from shadowproof.harness import cli
from shadowproof.harness.interop.export import export_scene

#: Blender's glTF importer: glTF (x, y, z) -> Blender (x, -z, y) (io_scene_gltf2's
#: ``convert_swizzle_location``), written here independently of the exporter's matrices.
Z_UP_FROM_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: Float32 positions relative to an object's centre are off by at most half an ULP of
#: their largest coordinate; this many float32 epsilons of the object's extent bounds it.
FLOAT32_OFFSET_EPS = 1.0


def _quaternion_matrix(q) -> np.ndarray:
    x, y, z, w = q  # glTF order: x, y, z, w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _local_matrix(node) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], np.float64).reshape(4, 4).T  # column-major
    t, r, s = np.eye(4), np.eye(4), np.eye(4)
    t[:3, 3] = node.get("translation", [0.0, 0.0, 0.0])
    r[:3, :3] = _quaternion_matrix(node.get("rotation", [0.0, 0.0, 0.0, 1.0]))
    s[:3, :3] = np.diag(node.get("scale", [1.0, 1.0, 1.0]))
    return t @ r @ s


def gltf_global_matrices(doc) -> dict[int, np.ndarray]:
    """Node index -> global (glTF world) matrix, composed down from the default scene."""
    out = {}

    def visit(index, parent):
        node = doc["nodes"][index]
        out[index] = parent @ _local_matrix(node)
        for child in node.get("children", []):
            visit(child, out[index])

    for root in doc["scenes"][doc.get("scene", 0)]["nodes"]:
        visit(root, np.eye(4))
    return out


def _z_up_point(global_matrix, local_point=(0.0, 0.0, 0.0)) -> np.ndarray:
    p = global_matrix[:3, :3] @ np.asarray(local_point, np.float64) + global_matrix[:3, 3]
    return Z_UP_FROM_Y_UP @ p


def _z_up_axis(global_matrix, local_axis) -> np.ndarray:
    return Z_UP_FROM_Y_UP @ (global_matrix[:3, :3] @ np.asarray(local_axis, np.float64))


def _positions(doc, blob, accessor_index) -> np.ndarray:
    acc = doc["accessors"][accessor_index]
    view = doc["bufferViews"][acc["bufferView"]]
    data = np.frombuffer(blob, "<f4", count=acc["count"] * 3, offset=view["byteOffset"])
    return data.reshape(-1, 3).astype(np.float64)


@pytest.mark.parametrize("name", scenes.builtin_scene_names())
def test_importer_recovers_the_scene_world(tmp_path, name):
    scene = scenes.load_builtin(name)
    paths = export_scene(scene, tmp_path)
    doc = json.loads(paths["gltf"].read_text())
    camera = json.loads(paths["camera"].read_text())
    blob = paths["bin"].read_bytes()
    world = gltf_global_matrices(doc)
    by_name = {doc["nodes"][i]["name"]: i for i in world}
    assert len(by_name) == len(doc["nodes"])  # every node reached, every name unique
    assert all(n["name"].replace("_", "a").isalnum() and n["name"].isascii() for n in doc["nodes"])

    for obj, record in zip(scene.objects, camera["objects"]):
        m = world[by_name[record["gltf_node"]]]
        centre = 0.5 * (obj.vertices.min(axis=0) + obj.vertices.max(axis=0))
        np.testing.assert_array_equal(_z_up_point(m), centre)
        local = _positions(
            doc,
            blob,
            doc["meshes"][doc["nodes"][by_name[record["gltf_node"]]]["mesh"]]["primitives"][0][
                "attributes"
            ]["POSITION"],
        )
        recovered = (Z_UP_FROM_Y_UP @ (local @ m[:3, :3].T + m[:3, 3]).T).T
        extent = float(np.abs(obj.vertices - centre).max())
        np.testing.assert_allclose(
            recovered.reshape(-1, 3, 3),
            obj.vertices[obj.faces],
            rtol=0,
            atol=FLOAT32_OFFSET_EPS * np.finfo(np.float32).eps * extent,
        )

    cam = scene.camera
    f, r, u = cam.basis()
    m = world[by_name[camera["gltf_camera_node"]]]
    np.testing.assert_array_equal(_z_up_point(m), cam.position)
    np.testing.assert_array_equal(_z_up_axis(m, [0, 0, -1]), f)  # glTF cameras look down -Z
    np.testing.assert_array_equal(_z_up_axis(m, [0, 1, 0]), u)
    np.testing.assert_array_equal(camera["position"], cam.position)
    np.testing.assert_array_equal(camera["target"], cam.target)

    centre, radius = 0.5 * scene.bounds().sum(axis=0), 0.5 * scene.diagonal
    for light, record in zip(scene.lights, camera["lights"]):
        m = world[by_name[record["gltf_node"]]]
        if light.type in ("directional", "spot"):
            np.testing.assert_allclose(
                _z_up_axis(m, [0, 0, -1]), light.direction, rtol=0, atol=1e-15
            )  # lights shine along -Z
            np.testing.assert_allclose(record["direction"], light.direction, rtol=0, atol=1e-15)
        if light.type == "directional":  # outside the scene's bounding sphere, facing it
            at = _z_up_point(m)
            np.testing.assert_allclose(
                at,
                centre - radius * light.direction,
                rtol=0,
                atol=1e-12 * (1 + radius + np.abs(centre).max()),
            )
            np.testing.assert_array_equal(at, record["node_position"])
        else:
            np.testing.assert_array_equal(_z_up_point(m), light.position)
            np.testing.assert_array_equal(record["position"], light.position)


def test_camera_relative_keeps_float32_engines_precise(tmp_path):
    """hard_offset_1e6 sits 1e6 units from the origin, where float32 steps are 1/16 unit:
    an engine that composes the world export's matrices in float32 misplaces vertices by up
    to 1/32 unit (0.0125 measured); the camera-relative export by under 1e-5 (3.8e-7)."""
    scene = scenes.load_builtin("hard_offset_1e6")
    errors = {}
    for relative in (False, True):
        out = tmp_path / str(relative)
        args = ["export", "--scene", "hard_offset_1e6", "-o", str(out)]
        assert cli.main(args + (["--camera-relative"] if relative else [])) == 0
        doc = json.loads((out / "hard_offset_1e6.gltf").read_text())
        camera = json.loads((out / "camera.json").read_text())
        blob = (out / "hard_offset_1e6.bin").read_bytes()
        origin = np.array(camera["origin"])
        assert camera["frame"] == ("camera_relative" if relative else "world")
        np.testing.assert_array_equal(origin, scene.camera.position if relative else 0.0)
        world = gltf_global_matrices(doc)
        by_name = {doc["nodes"][i]["name"]: i for i in world}
        np.testing.assert_array_equal(
            _z_up_point(world[by_name[camera["gltf_camera_node"]]]) + origin, scene.camera.position
        )
        np.testing.assert_array_equal(np.array(camera["position"]) + origin, scene.camera.position)
        worst = 0.0
        for obj, record in zip(scene.objects, camera["objects"]):
            node = doc["nodes"][by_name[record["gltf_node"]]]
            m32 = world[by_name[record["gltf_node"]]].astype(np.float32)
            local = _positions(
                doc, blob, doc["meshes"][node["mesh"]]["primitives"][0]["attributes"]["POSITION"]
            ).astype(np.float32)
            engine = local @ m32[:3, :3].T + m32[:3, 3]  # float32 all the way
            truth = (obj.vertices[obj.faces].reshape(-1, 3) - origin) @ Z_UP_FROM_Y_UP
            worst = max(worst, float(np.abs(engine - truth).max()))
        errors[relative] = worst
    assert errors[False] > 1e-3
    assert errors[True] < 1e-5
