"""``shadowproof export``: a scene as glTF 2.0 plus ``camera.json``, for other renderers.

Written by hand with numpy (no exporter in between decides anything). Format version
:data:`EXPORT_FORMAT_VERSION`; docs/external_renderers.md describes it for users.

- **Axes.** glTF is +Y up; shadowproof scenes are +Z up. Every node hangs under one root
  node, :data:`ROOT_NODE`, whose matrix :data:`GLTF_FROM_SCENE` maps the scene's axes onto
  glTF's: ``(x, y, z)`` of the scene is ``(x, z, -y)`` in glTF. An importer that converts
  glTF's +Y up to +Z up (Blender: ``(x, y, z) -> (x, -z, y)``) therefore recovers the
  scene's own world coordinates exactly: the matrix has entries 0 and +-1 only, so
  composing it changes no bit. Inside the root, coordinates are the scene's (or, with
  ``camera_relative``, the scene's less the camera position, subtracted in float64).
- ``<scene>.gltf`` (JSON) and ``<scene>.bin`` (little-endian float32 buffers). One mesh
  per scene object, **unindexed**: triangle ``t`` of an object is vertices ``3t .. 3t+2``,
  in the scene's face order, with its flat geometric normal on all three. An object's
  triangles are the scene soup's triangles ``extras.shadowproof_first_primitive`` onwards,
  so a renderer that writes ``first_primitive + gl_PrimitiveID`` reproduces shadowproof's
  primitive IDs. Positions are stored relative to the object's centre (subtracted in
  float64) and the node translates by that centre, so scenes far from the origin keep
  their precision in the file.
- **Materials.** ``baseColorFactor`` from ``albedo``; mirrors are metallic with roughness
  0. A material is ``doubleSided`` only where the geometry needs it: an open or
  non-manifold surface (see :func:`is_closed`), or a closed one with the camera inside
  it (see :func:`winding_number`). camera.json says which, per object.
- **Lights** as ``KHR_lights_punctual`` (they shine along their node's -Z), with glTF's
  units: directional in lux, point and spot in candela (see :func:`gltf_intensity`).
  A directional light's node sits at the scene's bounding-sphere centre backed off
  against its direction by the radius, so that an engine which puts its shadow camera at
  the light node sees the whole scene in front of it. A spot's hard cone ends
  :data:`SPOT_HARD_EDGE_RAD` inside glTF's fade. An area light has no punctual
  equivalent: it is exported as a point light at its centre with its shape in
  ``extras.shadowproof_area_light``.
- **Names** of nodes use ``[A-Za-z0-9_]`` only, so engines that sanitise names (three.js's
  GLTFLoader turns ``"light0 sun"`` into ``"light0_sun"``) keep them, and are unique.
- **Camera**: a glTF perspective camera on a node under the root whose matrix is the
  inverse of the world-to-view matrix, built from the camera's basis and position (so its
  translation is the camera position bit for bit).
- ``camera.json``: the scene's name and content hash, the format version, the frame
  (world or camera-relative, with its origin), the view (position, target, up, ``fov_y``
  in degrees, resolution, near, far, world-to-view and OpenGL projection matrices), the
  pixel convention of scene-format.md, every light's full parameters and every object's
  closed / double-sided state, all in the coordinates inside the root node.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from shadowproof.harness.records.results import output_path, write_output
from shadowproof.scenes.model import Scene, unit

#: Version of the exported files (glTF ``asset.extras`` and camera.json). 1: scene axes
#: as glTF's, lights at the origin, every material double-sided. 2: +Y up under a root
#: node, lights placed for shadow cameras, glTF light units, closed objects single-sided.
EXPORT_FORMAT_VERSION = 2

#: Name of the root node that turns the scene's +Z up into glTF's +Y up.
ROOT_NODE = "shadowproof_world"

#: Name of the camera's node (object names may not take it: see :func:`_unique_names`).
CAMERA_NODE = "shadowproof_camera"

#: The root node's matrix, (4, 4): scene ``(x, y, z)`` to glTF ``(x, z, -y)``, a rotation
#: by -90 degrees about +X. Its entries are 0 and +-1, so composing it is exact.
GLTF_FROM_SCENE = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

#: Its inverse: what a +Y-up to +Z-up importer (Blender's) applies to glTF world space.
SCENE_FROM_GLTF = GLTF_FROM_SCENE.T.copy()

#: glTF spot lights fade from ``innerConeAngle`` to ``outerConeAngle``; shadowproof's cone
#: has a hard edge, so the fade spans this many radians just inside the cone (glTF requires
#: inner < outer).
SPOT_HARD_EDGE_RAD = 1e-4

#: Irradiance, in lux, that a light of shadowproof intensity 1 delivers at the scene (see
#: :func:`gltf_intensity`). pi: a white Lambertian surface facing the light then has
#: radiance 1 (albedo / pi * E), so an engine that shows radiance without exposure (three.js,
#: pyrender) shows lit white as 1.0 and nothing saturates at intensity 1.
LUX_PER_UNIT_INTENSITY = math.pi

#: A generalised winding number above this (in magnitude) puts the camera inside a closed
#: mesh; exactly 0 or +-1 up to rounding otherwise.
INSIDE_WINDING = 0.5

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


def world_view_matrix(camera, origin=None) -> np.ndarray:
    """World-to-view matrix of ``camera`` (eye at the origin looking down -Z), (4, 4) float64.

    origin : (3,) float64 or None
        World position of the frame's origin (camera-relative export); None: the world's.
    """
    f, r, u = camera.basis()
    p = np.asarray(camera.position, np.float64)
    if origin is not None:
        p = p - origin
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ p
    return m


def bounding_sphere(scene: Scene) -> tuple[np.ndarray, float]:
    """Centre (3,) and radius of the sphere around the scene's axis-aligned bounds (world)."""
    lo, hi = scene.bounds()
    return 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))


def is_closed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """True when the mesh bounds a volume: every edge, with vertices merged by position,
    is shared by exactly two faces that traverse it in opposite directions.

    vertices : (N, 3) float64
    faces : (M, 3) int64
    """
    _, canonical = np.unique(vertices, axis=0, return_inverse=True)
    f = canonical.reshape(-1)[faces]
    if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
        return False  # a degenerate face: not a manifold surface
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges, counts = np.unique(directed, axis=0, return_counts=True)
    if np.any(counts != 1):
        return False  # an edge traversed twice the same way: inconsistent winding or fins
    reverse = np.unique(directed[:, ::-1], axis=0)
    return len(edges) == len(reverse) and bool(np.all(edges == reverse))


def winding_number(vertices: np.ndarray, faces: np.ndarray, point) -> float:
    """Generalised winding number of the mesh at ``point``: the signed solid angle of its
    triangles over 4 pi (Van Oosterom and Strackee). For a closed mesh it is +-1 inside
    (the sign is the orientation) and 0 outside.

    vertices : (N, 3) float64
    faces : (M, 3) int64
    point : (3,) float64
    """
    a, b, c = (vertices[faces[:, k]] - np.asarray(point, np.float64) for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    numerator = np.einsum("ij,ij->i", a, np.cross(b, c))
    denominator = (
        la * lb * lc
        + np.einsum("ij,ij->i", a, b) * lc
        + np.einsum("ij,ij->i", b, c) * la
        + np.einsum("ij,ij->i", c, a) * lb
    )
    return float(np.sum(2.0 * np.arctan2(numerator, denominator)) / (4.0 * math.pi))


def gltf_intensity(scene: Scene, light) -> tuple[float, str]:
    """glTF ``intensity`` of ``light`` and its unit.

    A directional light of shadowproof intensity ``I`` gives ``LUX_PER_UNIT_INTENSITY * I``
    lux. A point, spot or area light gets the candela that give the same illuminance at
    the reference distance ``d``: its distance to the scene's bounding-sphere centre, but
    at least the sphere's radius (a light inside the scene lights walls about that far
    away), ``cd = LUX_PER_UNIT_INTENSITY * I * d**2``. Visibility does not depend on
    intensity; these only keep an engine's picture exposed at any scene scale.
    """
    lux = LUX_PER_UNIT_INTENSITY * float(light.intensity)
    if light.type == "directional":
        return lux, "lux"
    centre, radius = bounding_sphere(scene)
    d = max(float(np.linalg.norm(np.asarray(light.position) - centre)), radius)
    return lux * d * d, "candela"


def _frame_towards(direction) -> np.ndarray:
    """A rotation (3, 3) whose -Z axis is ``direction``: a glTF light's orientation."""
    z = -unit(direction)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = unit(np.cross(helper, z))
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _column_major(m: np.ndarray) -> list[float]:
    return [float(v) for v in m.flatten(order="F")]  # glTF matrices are column-major


def _node_matrix(rotation: np.ndarray, translation) -> list[float]:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return _column_major(m)


def sanitised_name(name: str) -> str:
    """``name`` with every character outside ``[A-Za-z0-9_]`` replaced by ``_``."""
    return re.sub(r"[^A-Za-z0-9_]", "_", name) or "_"


def _unique_names(wanted: list[str], taken: set[str]) -> list[str]:
    """Sanitised, unique versions of ``wanted``, none in ``taken`` (which grows)."""
    names = []
    for name in wanted:
        base = candidate = sanitised_name(name)
        n = 1
        while candidate in taken:
            candidate, n = f"{base}_{n}", n + 1
        taken.add(candidate)
        names.append(candidate)
    return names


def _vec(v) -> list[float]:
    return [float(x) for x in v]


def light_record(scene: Scene, k: int, origin: np.ndarray, node_name: str) -> dict:
    """Light ``k``'s full parameters, in the exported frame (world less ``origin``)."""
    light = scene.lights[k]
    intensity, unit_name = gltf_intensity(scene, light)
    record = {
        "index": k,
        "gltf_node": node_name,
        "name": light.name,
        "type": light.type,
        "intensity": float(light.intensity),
        "gltf_intensity": intensity,
        "gltf_intensity_unit": unit_name,
    }
    centre, radius = bounding_sphere(scene)
    if light.type == "directional":
        direction = unit(light.direction)
        record["direction"] = _vec(direction)
        record["node_position"] = _vec(centre - radius * direction - origin)
        record["shadow_bounds"] = {"centre": _vec(centre - origin), "radius": radius}
        return record
    record["position"] = _vec(np.asarray(light.position) - origin)
    record["node_position"] = record["position"]
    if light.type == "spot":
        record["direction"] = _vec(unit(light.direction))
        record["cone_half_angle"] = float(light.cone_half_angle)
        record["cone_half_angle_unit"] = "degrees"
    elif light.type == "area":
        record["shape"] = light.shape
        for key in ("u", "v", "normal"):
            if getattr(light, key) is not None:
                record[key] = _vec(getattr(light, key))
        if light.radius is not None:
            record["radius"] = float(light.radius)
    return record


def _light_entry(record: dict) -> tuple[dict, dict]:
    """The KHR_lights_punctual light and the node that places it, from its record."""
    name = record["gltf_node"]
    entry = {"name": name, "color": [1.0, 1.0, 1.0], "intensity": record["gltf_intensity"]}
    node = {"name": name, "extensions": {"KHR_lights_punctual": {"light": record["index"]}}}
    if record["type"] == "directional":
        entry["type"] = "directional"
        node["matrix"] = _node_matrix(_frame_towards(record["direction"]), record["node_position"])
    elif record["type"] == "spot":
        outer = math.radians(record["cone_half_angle"])
        entry["type"] = "spot"
        entry["spot"] = {
            "innerConeAngle": max(0.0, outer - SPOT_HARD_EDGE_RAD),
            "outerConeAngle": outer,
        }
        node["matrix"] = _node_matrix(_frame_towards(record["direction"]), record["position"])
    else:  # point, or area: a point at its centre, the true shape in extras
        entry["type"] = "point"
        node["translation"] = record["position"]
        if record["type"] == "area":
            shape = {
                key: record[key]
                for key in ("shape", "position", "u", "v", "normal", "radius")
                if key in record
            }
            entry["extras"] = {
                "shadowproof_area_light": shape,
                "note": "an area light; glTF has no punctual equivalent, so it "
                "is a point at the centre here and its shape is above",
            }
    return entry, node


def object_record(
    scene: Scene, i: int, origin: np.ndarray, node_name: str, first_primitive: int
) -> dict:
    """Object ``i``: where it is, and whether its material must be double-sided."""
    obj = scene.objects[i]
    closed = is_closed(obj.vertices, obj.faces)
    camera_inside = (
        closed
        and abs(winding_number(obj.vertices, obj.faces, scene.camera.position)) > INSIDE_WINDING
    )
    lo, hi = obj.vertices.min(axis=0), obj.vertices.max(axis=0)
    return {
        "name": obj.name,
        "gltf_node": node_name,
        "closed": closed,
        "camera_inside": camera_inside,
        "double_sided": not closed or camera_inside,
        "casts_shadows": bool(obj.casts_shadows),
        "first_primitive": first_primitive,
        "triangles": int(len(obj.faces)),
        "centre": _vec(0.5 * (lo + hi) - origin),
    }


def _frame_origin(scene: Scene, camera_relative: bool) -> np.ndarray:
    if camera_relative:
        return np.asarray(scene.camera.position, np.float64)
    return np.zeros(3)


def export_records(scene: Scene, camera_relative: bool = False) -> tuple[list, list]:
    """The object and light records of camera.json (names as the glTF's nodes)."""
    origin = _frame_origin(scene, camera_relative)
    taken = {ROOT_NODE, CAMERA_NODE}
    light_names = _unique_names(
        [
            f"light{k}" + (f"_{light.name}" if light.name else "")
            for k, light in enumerate(scene.lights)
        ],
        taken,
    )
    object_names = _unique_names([o.name for o in scene.objects], taken)
    objects, first = [], 0
    for i, name in enumerate(object_names):
        objects.append(object_record(scene, i, origin, name, first))
        first += len(scene.objects[i].faces)
    lights = [light_record(scene, k, origin, name) for k, name in enumerate(light_names)]
    return objects, lights


class _GltfBuffer:
    """The binary buffer of a glTF export: its chunks, buffer views and accessors."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.views: list[dict] = []
        self.accessors: list[dict] = []
        self.offset = 0

    def add_accessor(self, array: np.ndarray, with_bounds: bool) -> int:
        """Append ``array`` as float32 VEC3 data; the index of its accessor."""
        data = np.ascontiguousarray(array, "<f4")
        self.views.append(
            {
                "buffer": 0,
                "byteOffset": self.offset,
                "byteLength": data.nbytes,
                "target": _ARRAY_BUFFER,
            }
        )
        accessor = {
            "bufferView": len(self.views) - 1,
            "componentType": _FLOAT,
            "count": int(len(data)),
            "type": "VEC3",
        }
        if with_bounds:  # glTF requires min and max on POSITION
            accessor["min"] = [float(v) for v in data.min(axis=0)]
            accessor["max"] = [float(v) for v in data.max(axis=0)]
        self.accessors.append(accessor)
        self.chunks.append(data.tobytes())
        self.offset += data.nbytes  # float32 data keeps every view 4-byte aligned
        return len(self.accessors) - 1


def _object_geometry(obj) -> tuple[np.ndarray, np.ndarray]:
    """An object's unindexed positions (relative to its centre) and flat normals."""
    tri = obj.vertices[obj.faces]  # (T, 3, 3) float64, world space
    centre = 0.5 * (obj.vertices.min(axis=0) + obj.vertices.max(axis=0))
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    positions = (tri - centre).reshape(-1, 3)  # float64 subtraction, then float32
    normals = np.repeat(normal, 3, axis=0)
    return positions, normals


def _material_entry(obj, record: dict) -> dict:
    """The glTF material of an object."""
    m = obj.material
    mirror = bool(m.mirror)
    return {
        "name": record["gltf_node"],
        "pbrMetallicRoughness": {
            "baseColorFactor": [float(c) for c in m.albedo] + [1.0],
            "metallicFactor": 1.0 if mirror else 0.0,
            "roughnessFactor": 0.0 if mirror else 1.0,
        },
        "doubleSided": record["double_sided"],
        "extras": {"mirror": mirror, "reflectance": float(m.reflectance)},
    }


def _add_object(
    obj, record: dict, buffer: _GltfBuffer, meshes: list, materials: list, nodes: list
) -> None:
    """Append an object's material, mesh (its data into ``buffer``) and node."""
    positions, normals = _object_geometry(obj)
    materials.append(_material_entry(obj, record))
    meshes.append(
        {
            "name": record["gltf_node"],
            "primitives": [
                {
                    "attributes": {
                        "POSITION": buffer.add_accessor(positions, True),
                        "NORMAL": buffer.add_accessor(normals, False),
                    },
                    "material": len(materials) - 1,
                    "mode": 4,
                }
            ],
        }
    )
    nodes.append(
        {
            "name": record["gltf_node"],
            "mesh": len(meshes) - 1,
            "translation": record["centre"],
            "extras": {
                "shadowproof_object": obj.name,
                "casts_shadows": record["casts_shadows"],
                "closed": record["closed"],
                "shadowproof_first_primitive": record["first_primitive"],
                "triangles": record["triangles"],
            },
        }
    )


def _camera_node(cam, origin: np.ndarray) -> dict:
    """The node of the camera: the inverse of the world-to-view matrix."""
    f, r, u = cam.basis()  # view to world: columns r, u, -f; the eye, subtracted in float64
    return {
        "name": CAMERA_NODE,
        "camera": 0,
        "matrix": _node_matrix(
            np.stack([r, u, -f], axis=1), np.asarray(cam.position, np.float64) - origin
        ),
    }


def _camera_entry(cam) -> dict:
    """The glTF perspective camera."""
    return {
        "name": CAMERA_NODE,
        "type": "perspective",
        "perspective": {
            "yfov": math.radians(cam.fov_y),
            "aspectRatio": cam.aspect,
            "znear": float(cam.near),
            "zfar": float(cam.far),
        },
    }


def _asset_entry(scene: Scene) -> dict:
    """The glTF ``asset``, with the scene's name, description and hash in its extras."""
    return {
        "version": "2.0",
        "generator": "shadowproof export",
        "extras": {
            "scene": scene.name,
            "description": scene.description,
            "content_hash": scene.content_hash(),
            "format_version": EXPORT_FORMAT_VERSION,
        },
    }


def scene_to_gltf(scene: Scene, bin_name: str, camera_relative: bool = False) -> tuple[dict, bytes]:
    """The glTF JSON document and its binary buffer for ``scene``."""
    origin = _frame_origin(scene, camera_relative)
    object_records, light_records = export_records(scene, camera_relative)
    buffer = _GltfBuffer()
    meshes, materials, nodes = [], [], []
    for obj, record in zip(scene.objects, object_records):
        _add_object(obj, record, buffer, meshes, materials, nodes)

    lights = []
    for record in light_records:
        entry, node = _light_entry(record)
        lights.append(entry)
        nodes.append(node)

    cam = scene.camera
    nodes.append(_camera_node(cam, origin))
    nodes.append(
        {
            "name": ROOT_NODE,
            "matrix": _column_major(GLTF_FROM_SCENE),
            "children": list(range(len(nodes))),
        }
    )
    doc = {
        "asset": _asset_entry(scene),
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": lights}},
        "scene": 0,
        "scenes": [{"name": scene.name, "nodes": [len(nodes) - 1]}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "cameras": [_camera_entry(cam)],
        "buffers": [{"uri": bin_name, "byteLength": buffer.offset}],
        "bufferViews": buffer.views,
        "accessors": buffer.accessors,
    }
    return doc, b"".join(buffer.chunks)


def camera_record(scene: Scene, gltf_name: str, camera_relative: bool = False) -> dict:
    """The contents of ``camera.json``."""
    cam = scene.camera
    origin = _frame_origin(scene, camera_relative)
    objects, lights = export_records(scene, camera_relative)
    return {
        "format_version": EXPORT_FORMAT_VERSION,
        "scene": scene.name,
        "content_hash": scene.content_hash(),
        "gltf": gltf_name,
        "frame": "camera_relative" if camera_relative else "world",
        "origin": _vec(origin),
        "frame_note": "every position and matrix here is in the scene's +Z-up coordinates "
        "less origin (the world position of the camera with --camera-relative, "
        "else 0): the coordinates inside the glTF's root node",
        "gltf_root_node": ROOT_NODE,
        "gltf_camera_node": CAMERA_NODE,
        "up_axis": "+Z (the glTF's root node turns it into glTF's +Y)",
        "gltf_from_scene": GLTF_FROM_SCENE.tolist(),
        "scene_from_gltf": SCENE_FROM_GLTF.tolist(),
        "position": _vec(np.asarray(cam.position) - origin),
        "target": _vec(np.asarray(cam.target) - origin),
        "up": _vec(cam.up),
        "fov_y": float(cam.fov_y),
        "fov_y_unit": "degrees, full vertical field of view",
        "resolution": [cam.width, cam.height],
        "near": float(cam.near),
        "far": float(cam.far),
        "view_matrix": world_view_matrix(cam, origin).tolist(),
        "projection_matrix": cam.projection_matrix().tolist(),
        "matrix_layout": "row-major m[row][column], float64, acting on column vectors: "
        "clip = projection_matrix @ view_matrix @ [x, y, z, 1]",
        "pixel_convention": PIXEL_CONVENTION,
        "lights": lights,
        "objects": objects,
        "visibility_image": (
            f"{cam.width}x{cam.height}, row 0 on top, visibility of one light "
            "in the first channel (1 lit, 0 shadowed; NaN where nothing is "
            "seen); score it with `shadowproof score --scene ... "
            "--visibility IMAGE --light K`"
        ),
    }


def export_scene(scene: Scene, out_dir, camera_relative: bool = False) -> dict[str, Path]:
    """Write ``<scene>.gltf``, ``<scene>.bin`` and ``camera.json`` into ``out_dir``.

    Each file goes through :func:`~shadowproof.harness.records.results.write_output`: a
    symlink at any of them is refused before anything is written, and each is replaced
    whole through a unique temporary file. ``out_dir`` itself may be a symlink (the user
    named it). Scene names are ``[a-z0-9_-]+``, so the file names stay inside it.

    camera_relative : bool
        Subtract the camera position from every coordinate (in float64) so that engines
        that work in float32 keep their precision far from the origin; camera.json's
        ``origin`` says what was subtracted.

    Raises
    ------
    OutputPathError
        A symlink at a file the export writes.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = {"gltf": f"{scene.name}.gltf", "bin": f"{scene.name}.bin", "camera": "camera.json"}
    paths = {key: output_path(out, name) for key, name in names.items()}
    doc, blob = scene_to_gltf(scene, names["bin"], camera_relative)
    record = camera_record(scene, names["gltf"], camera_relative)
    write_output(out, names["bin"], blob)
    write_output(out, names["gltf"], json.dumps(doc, indent=1, allow_nan=False) + "\n")
    write_output(out, names["camera"], json.dumps(record, indent=1, allow_nan=False) + "\n")
    return paths
