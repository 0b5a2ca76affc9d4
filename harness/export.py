"""``shadowproof export``: a scene as glTF 2.0 plus ``camera.json``, for other renderers.

Written by hand with numpy (no exporter in between decides anything):

- ``<scene>.gltf`` (JSON) and ``<scene>.bin`` (little-endian float32 buffers). One mesh
  per scene object, **unindexed**: triangle ``t`` of an object is vertices ``3t .. 3t+2``,
  in the scene's face order, with its flat geometric normal on all three. An object's
  triangles are the scene soup's triangles ``extras.shadowproof_first_primitive`` onwards,
  so a renderer that writes ``first_primitive + gl_PrimitiveID`` reproduces shadowproof's
  primitive IDs. Positions are stored relative to the object's centre (subtracted in
  float64) and the node translates by that centre, so scenes far from the origin keep
  their precision. Coordinates are the scene's own: glTF's +Y-up convention is not
  imposed (the camera node carries the view; a viewer that re-orients the root moves the
  camera with it). Materials: ``baseColorFactor`` from ``albedo``; mirrors are metallic
  with roughness 0; every material is double-sided (the reference's triangles are).
  Objects with ``casts_shadows = false`` say so in ``extras.casts_shadows``.
- Lights as ``KHR_lights_punctual``: directional, point and spot (``outerConeAngle`` is the
  cone half-angle in radians; shadowproof's cone is hard, so ``innerConeAngle`` sits
  :data:`SPOT_HARD_EDGE_RAD` inside it). glTF lights shine along their node's -Z. An area
  light has no punctual equivalent: it is exported as a point light at its centre with
  its shape in ``extras.shadowproof_area_light``. Intensities are shadowproof's unitless
  ``intensity`` (visibility does not depend on them).
- A camera node with the exact perspective: ``yfov`` in radians, ``aspectRatio`` W/H,
  ``znear``, ``zfar``; its matrix is the inverse of the world-to-view matrix.
- ``camera.json``: position, target, up, ``fov_y`` (degrees), resolution, near, far, the
  world-to-view and the OpenGL projection matrices (row-major, float64, for column vectors:
  ``clip = projection @ view @ [x, y, z, 1]``) and the pixel convention of scene-format.md.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from shadowproof.scenes.model import Scene, unit

#: glTF spot lights fade from ``innerConeAngle`` to ``outerConeAngle``; shadowproof's cone
#: has a hard edge, so the fade spans this many radians just inside the cone (glTF requires
#: inner < outer).
SPOT_HARD_EDGE_RAD = 1e-4

_FLOAT, _ARRAY_BUFFER = 5126, 34962  # glTF componentType FLOAT, bufferView target

PIXEL_CONVENTION = (
    "f = normalize(target - position), r = normalize(cross(f, up)), u = cross(r, f). "
    "Pixel (column i, row j), row 0 at the top of the image, W x H pixels: "
    "x = 2 (i + 0.5) / W - 1, y = 1 - 2 (j + 0.5) / H, t = tan(fov_y / 2), a = W / H; "
    "the primary ray starts at position with direction normalize(f + x t a r + y t u). "
    "Equivalently: the OpenGL projection and view matrices below with a W x H viewport "
    "sample exactly these pixel centres (note that OpenGL's window row 0 is the bottom: "
    "flip rows when saving). Every image shadowproof reads or writes stores row 0 first "
    "(the top row)."
)


def world_view_matrix(camera) -> np.ndarray:
    """World-to-view matrix of ``camera`` (eye at the origin looking down -Z), (4, 4) float64."""
    f, r, u = camera.basis()
    p = np.asarray(camera.position, np.float64)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ p
    return m


def _frame_towards(direction) -> np.ndarray:
    """A rotation (3, 3) whose -Z axis is ``direction``: a glTF light's orientation."""
    z = -unit(direction)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = unit(np.cross(helper, z))
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _node_matrix(rotation: np.ndarray, translation) -> list[float]:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return [float(v) for v in m.flatten(order="F")]  # glTF matrices are column-major


def _light_entry(k: int, light) -> tuple[dict, dict]:
    """The KHR_lights_punctual light and the node that places it."""
    name = f"light{k}" + (f" {light.name}" if light.name else "")
    entry = {"name": name, "color": [1.0, 1.0, 1.0], "intensity": float(light.intensity)}
    node = {"name": name, "extensions": {"KHR_lights_punctual": {"light": k}}}
    if light.type == "directional":
        entry["type"] = "directional"
        node["matrix"] = _node_matrix(_frame_towards(light.direction), np.zeros(3))
    elif light.type == "point":
        entry["type"] = "point"
        node["translation"] = [float(v) for v in light.position]
    elif light.type == "spot":
        outer = math.radians(light.cone_half_angle)
        entry["type"] = "spot"
        entry["spot"] = {"innerConeAngle": max(0.0, outer - SPOT_HARD_EDGE_RAD),
                         "outerConeAngle": outer}
        node["matrix"] = _node_matrix(_frame_towards(light.direction), light.position)
    else:  # area: a point at its centre, the true shape in extras
        entry["type"] = "point"
        shape = {"shape": light.shape, "position": [float(v) for v in light.position]}
        for key in ("u", "v", "normal"):
            if getattr(light, key) is not None:
                shape[key] = [float(v) for v in getattr(light, key)]
        if light.radius is not None:
            shape["radius"] = float(light.radius)
        entry["extras"] = {"shadowproof_area_light": shape,
                           "note": "an area light; glTF has no punctual equivalent, so it is "
                                   "a point at the centre here and its shape is given above"}
        node["translation"] = shape["position"]
    return entry, node


def scene_to_gltf(scene: Scene, bin_name: str) -> tuple[dict, bytes]:
    """The glTF JSON document and its binary buffer for ``scene``."""
    chunks, views, accessors, meshes, materials, nodes = [], [], [], [], [], []
    offset = 0

    def add_accessor(array: np.ndarray, with_bounds: bool) -> int:
        nonlocal offset
        data = np.ascontiguousarray(array, "<f4")
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": data.nbytes,
                      "target": _ARRAY_BUFFER})
        accessor = {"bufferView": len(views) - 1, "componentType": _FLOAT,
                    "count": int(len(data)), "type": "VEC3"}
        if with_bounds:  # glTF requires min and max on POSITION
            accessor["min"] = [float(v) for v in data.min(axis=0)]
            accessor["max"] = [float(v) for v in data.max(axis=0)]
        accessors.append(accessor)
        chunks.append(data.tobytes())
        offset += data.nbytes  # float32 data keeps every view 4-byte aligned
        return len(accessors) - 1

    first_primitive = 0
    for obj in scene.objects:
        tri = obj.vertices[obj.faces]  # (T, 3, 3) float64, world space
        centre = 0.5 * (obj.vertices.min(axis=0) + obj.vertices.max(axis=0))
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
        positions = (tri - centre).reshape(-1, 3)  # float64 subtraction, then float32
        normals = np.repeat(normal, 3, axis=0)
        m = obj.material
        mirror = bool(m.mirror)
        materials.append({
            "name": obj.name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [float(c) for c in m.albedo] + [1.0],
                "metallicFactor": 1.0 if mirror else 0.0,
                "roughnessFactor": 0.0 if mirror else 1.0},
            "doubleSided": True,
            "extras": {"mirror": mirror, "reflectance": float(m.reflectance)},
        })
        meshes.append({"name": obj.name, "primitives": [{
            "attributes": {"POSITION": add_accessor(positions, True),
                           "NORMAL": add_accessor(normals, False)},
            "material": len(materials) - 1, "mode": 4}]})
        nodes.append({"name": obj.name, "mesh": len(meshes) - 1,
                      "translation": [float(v) for v in centre],
                      "extras": {"casts_shadows": bool(obj.casts_shadows),
                                 "shadowproof_first_primitive": first_primitive,
                                 "triangles": int(len(tri))}})
        first_primitive += len(tri)

    lights = []
    for k, light in enumerate(scene.lights):
        entry, node = _light_entry(k, light)
        lights.append(entry)
        nodes.append(node)

    cam = scene.camera
    nodes.append({"name": "camera", "camera": 0,
                  "matrix": [float(v) for v in
                             np.linalg.inv(world_view_matrix(cam)).flatten(order="F")]})
    doc = {
        "asset": {"version": "2.0", "generator": "shadowproof export",
                  "extras": {"scene": scene.name, "description": scene.description}},
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": lights}},
        "scene": 0,
        "scenes": [{"name": scene.name, "nodes": list(range(len(nodes)))}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "cameras": [{"name": "camera", "type": "perspective", "perspective": {
            "yfov": math.radians(cam.fov_y), "aspectRatio": cam.aspect,
            "znear": float(cam.near), "zfar": float(cam.far)}}],
        "buffers": [{"uri": bin_name, "byteLength": offset}],
        "bufferViews": views,
        "accessors": accessors,
    }
    return doc, b"".join(chunks)


def camera_record(scene: Scene, gltf_name: str) -> dict:
    """The contents of ``camera.json``."""
    cam = scene.camera
    return {
        "scene": scene.name,
        "gltf": gltf_name,
        "position": [float(v) for v in cam.position],
        "target": [float(v) for v in cam.target],
        "up": [float(v) for v in cam.up],
        "fov_y": float(cam.fov_y),
        "fov_y_unit": "degrees, full vertical field of view",
        "resolution": [cam.width, cam.height],
        "near": float(cam.near),
        "far": float(cam.far),
        "view_matrix": world_view_matrix(cam).tolist(),
        "projection_matrix": cam.projection_matrix().tolist(),
        "matrix_layout": "row-major m[row][column], float64, acting on column vectors: "
                         "clip = projection_matrix @ view_matrix @ [x, y, z, 1] (world)",
        "pixel_convention": PIXEL_CONVENTION,
        "lights": [{"index": k, "type": light.type, "gltf_node": f"light{k}"
                    + (f" {light.name}" if light.name else "")}
                   for k, light in enumerate(scene.lights)],
        "visibility_image": (f"{cam.width}x{cam.height}, row 0 on top, visibility of one light "
                             "in the first channel (1 lit, 0 shadowed; NaN where nothing is "
                             "seen); score it with `shadowproof score --scene ... "
                             "--visibility IMAGE --light K`"),
    }


def export_scene(scene: Scene, out_dir) -> dict[str, Path]:
    """Write ``<scene>.gltf``, ``<scene>.bin`` and ``camera.json`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"gltf": out / f"{scene.name}.gltf", "bin": out / f"{scene.name}.bin",
             "camera": out / "camera.json"}
    doc, blob = scene_to_gltf(scene, paths["bin"].name)
    paths["bin"].write_bytes(blob)
    paths["gltf"].write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    paths["camera"].write_text(json.dumps(camera_record(scene, paths["gltf"].name), indent=1,
                                          allow_nan=False) + "\n")
    return paths
