"""Build the hostile glTF mesh files of issue 28 in a temporary folder.

A scene names a glTF (or GLB) as an object's ``mesh.file``; before issue 28 the loader
handed it to trimesh, which opens every buffer and texture the glTF names. Each case here
is a fresh folder holding a scene file that names ``mesh.gltf`` (or ``mesh.glb``) and the
hostile glTF with its buffers; :func:`build` makes one and returns a :class:`GltfCase`:
the scene, the exit code ``shadowproof export --scene SCENE`` must give (it loads the
scene, reading the mesh file, and traces nothing), the fragment its one error line must
hold and the glTF key it must name. Nothing is committed: the cases are FIFOs, symlinks,
sparse 20 GB files and instancing bombs, built afresh under pytest's ``tmp_path``;
``python tests/make_hostile_gltf.py FOLDER`` writes them all into FOLDER to try by hand.

:data:`TABLE` lists every case with its outcome: the issue's own five (a buffer or a
texture that is a FIFO, a 20 GB sparse buffer, a node instancing 8192 x 65536 triangles,
a cyclic node graph), then more of their kind (files outside the folder, devices, folders,
URIs with a scheme, a GLB whose chunks lie, accessors beyond their views, a node with two
parents), malformed documents (not JSON, not UTF-8, missing and mistyped keys), and
valid files that must load (exit 0). tests/test_hostile_gltf.py runs them.
"""

from __future__ import annotations

import base64
import json
import os
import struct
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The triangles of the instancing bomb's one mesh and how many nodes instance it
#: (issue 28: 8192 x 65536 = 2^29 triangles, 256 times MAX_TRIANGLES).
BOMB_TRIANGLES, BOMB_INSTANCES = 65536, 8192
#: The sparse buffer's size (issue 28: 20 GB), never written: a hole in the file.
SPARSE_BYTES = 20 * 2**30
#: What a victim file outside the scene's folder holds.
VICTIM_BYTES = b"the victim: outside the scene's folder\n"
#: Nesting of the deep documents (Python's recursion limit is 1000).
DEEP = 10_000

_FLOAT, _UINT = 5126, 5125  # glTF componentType FLOAT, UNSIGNED_INT
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = 0x46546C67, 0x4E4F534A, 0x004E4942


@dataclass
class GltfCase:
    """One hostile (or valid) glTF mesh file and what ``export --scene`` must do with it."""

    id: str
    scene: Path
    mesh: Path
    code: int
    fragment: str = ""  # in the error line (code 2)
    key: str = ""  # the glTF key the error line names (code 2)
    victims: tuple = ()  # files outside the folder that must keep VICTIM_BYTES


def strip_mesh(triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat strip of ``triangles`` (even) triangles in the unit square: vertices (V, 3)
    float32 and indices (T * 3,) uint32."""
    quads = triangles // 2
    x = np.linspace(0.0, 1.0, quads + 1, dtype=np.float32)
    vertices = np.zeros((2 * (quads + 1), 3), np.float32)
    vertices[0::2, 0], vertices[1::2, 0], vertices[1::2, 1] = x, x, 1.0
    a = 2 * np.arange(quads, dtype=np.uint32)
    indices = np.stack([a, a + 2, a + 1, a + 1, a + 2, a + 3], axis=1).reshape(-1)
    return vertices, indices


def document(triangles: int = 2, instances: int = 1, uri: str | None = "mesh.bin"):
    """A valid glTF document of one strip mesh of ``triangles`` triangles, instanced by
    ``instances`` root nodes, and its binary buffer (named ``uri``; None: a GLB's)."""
    vertices, indices = strip_mesh(triangles)
    data = indices.tobytes() + vertices.tobytes()
    buffer = {"byteLength": len(data)} | ({} if uri is None else {"uri": uri})
    tree = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": list(range(instances))}],
        "nodes": [{"mesh": 0, "translation": [0.0, 0.0, 0.01 * i]} for i in range(instances)],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0}]}],
        "accessors": [
            {"bufferView": 0, "componentType": _UINT, "count": len(indices), "type": "SCALAR"},
            {
                "bufferView": 1,
                "componentType": _FLOAT,
                "count": len(vertices),
                "type": "VEC3",
                "min": vertices.min(axis=0).tolist(),
                "max": vertices.max(axis=0).tolist(),
            },
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": indices.nbytes},
            {"buffer": 0, "byteOffset": indices.nbytes, "byteLength": vertices.nbytes},
        ],
        "buffers": [buffer],
    }
    return tree, data


def glb_bytes(tree: dict, data: bytes) -> bytes:
    """``tree`` and ``data`` as one GLB: header, JSON chunk, BIN chunk (each padded to 4)."""
    text = json.dumps(tree).encode()
    text += b" " * (-len(text) % 4)
    data += b"\0" * (-len(data) % 4)
    chunks = struct.pack("<II", len(text), _JSON_CHUNK) + text
    chunks += struct.pack("<II", len(data), _BIN_CHUNK) + data
    return struct.pack("<III", _GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def scene_text(mesh_name: str) -> str:
    """A scene of a ground slab and the glTF mesh above it, seen from the side."""
    return f'''name = "hostile_gltf"
description = "a glTF mesh file on a ground slab"
[camera]
position = [3.2, -3.6, 2.4]
target = [0.5, 0.5, 0.2]
up = [0.0, 0.0, 1.0]
resolution = [32, 24]
[[lights]]
type = "directional"
direction = [0.9, 0.35, -0.7]
[[objects]]
name = "ground"
mesh = {{ primitive = "box", extents = [6.0, 6.0, 0.2] }}
transform = {{ translate = [0.0, 0.0, -0.1] }}
[[objects]]
name = "gltf"
mesh = {{ file = "{mesh_name}" }}
transform = {{ translate = [0.0, 0.0, 0.5] }}
'''


def write_case(folder: Path, tree, data: bytes | None, *, glb: bool = False) -> tuple[Path, Path]:
    """The scene and its mesh file in ``folder``: ``tree`` (a dict, or raw bytes of the
    .gltf) and ``data`` written as ``mesh.bin`` (None: not written). Returns (scene, mesh)."""
    folder.mkdir(parents=True, exist_ok=True)
    mesh = folder / ("mesh.glb" if glb else "mesh.gltf")
    if glb:
        mesh.write_bytes(tree if isinstance(tree, bytes) else glb_bytes(tree, data or b""))
    else:
        mesh.write_bytes(tree if isinstance(tree, bytes) else json.dumps(tree).encode())
        if data is not None:
            (folder / "mesh.bin").write_bytes(data)
    scene = folder / "scene.toml"
    scene.write_text(scene_text(mesh.name))
    return scene, mesh


def victim(folder: Path) -> Path:
    """A file outside the scene's folder (its sibling ``outside/``)."""
    path = folder.parent / "outside" / "victim.bin"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(VICTIM_BYTES)
    return path


# --------------------------------------------------------------------------- the builders
#
# Each builder writes one case into ``folder`` and returns (scene, mesh file, victims);
# :data:`TABLE` says what ``export --scene`` must do with it.


def _textured(tree: dict, uri: str) -> dict:
    """``tree`` with a material whose base colour texture is the image at ``uri``."""
    tree["images"] = [{"uri": uri}]
    tree["textures"] = [{"source": 0}]
    tree["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    tree["meshes"][0]["primitives"][0]["material"] = 0
    return tree


def _buffer_fifo(folder: Path):
    scene, mesh = write_case(folder, document()[0], None)
    os.mkfifo(folder / "mesh.bin")
    return scene, mesh, ()


def _texture(uri: str, setup=None):
    def build(folder: Path):
        tree, data = document()
        scene, mesh = write_case(folder, _textured(tree, uri), data)
        if setup is not None:
            setup(folder / uri)
        return scene, mesh, ()

    return build


def _sparse(declared: int):
    """A buffer whose file is a 20 GB hole after its data, declaring ``declared`` bytes
    (None: its true length)."""

    def build(folder: Path):
        tree, data = document()
        tree["buffers"][0]["byteLength"] = declared or len(data)
        scene, mesh = write_case(folder, tree, None)
        with open(folder / "mesh.bin", "wb") as fh:
            fh.write(data)
            fh.truncate(SPARSE_BYTES)
        return scene, mesh, ()

    return build


def _changed(change, *, triangles: int = 2, instances: int = 1, uri: str = "mesh.bin"):
    """The valid document with ``change(tree, data)`` applied: it returns the tree (or the
    .gltf's raw bytes) and the buffer's bytes."""

    def build(folder: Path):
        tree, data = change(*document(triangles, instances, uri))
        return (*write_case(folder, tree, data), ())

    return build


def _nodes(roots: list, nodes: list):
    def change(tree, data):
        tree["scenes"][0]["nodes"], tree["nodes"] = roots, nodes
        return tree, data

    return change


def _set(path: tuple, value=None, *, drop: bool = False):
    """A change that sets (or drops) the key at ``path`` of the document."""

    def change(tree, data):
        at = tree
        for part in path[:-1]:
            at = at[part]
        if drop:
            del at[path[-1]]
        else:
            at[path[-1]] = value
        return tree, data

    return change


def _raw(text: bytes):
    return lambda tree, data: (text, data)


def _data_uri(cut: int = 0):
    """The buffer inline as a base64 data: URI, its last ``cut`` bytes left out."""

    def change(tree, data):
        payload = base64.b64encode(data[: len(data) - cut]).decode()
        tree["buffers"][0]["uri"] = "data:application/octet-stream;base64," + payload
        return tree, None

    return change


def _short_file(tree, data):
    return tree, data[:-12]


def _beside(uri: str, setup):
    """The buffer named ``uri``, with ``setup(folder)`` making what it names."""

    def build(folder: Path):
        tree, data = document(uri=uri)
        scene, mesh = write_case(folder, tree, data)
        return scene, mesh, setup(folder)

    return build


def _link_out(folder: Path) -> tuple:
    target = victim(folder)
    (folder / "link.bin").symlink_to(target)
    return (target,)


def _link_device(name: str):
    return lambda folder: (folder / name).symlink_to("/dev/zero") or ()


def _glb(patch=None, change=None):
    """A GLB of the valid document (``change`` applied), ``patch(raw)`` then applied."""

    def build(folder: Path):
        tree, data = document(8, uri=None)
        if change is not None:
            tree, data = change(tree, data)
        raw = bytearray(glb_bytes(tree, data))
        if patch is not None:
            patch(raw)
        return (*write_case(folder, bytes(raw), None, glb=True), ())

    return build


def _poke(offset: int, value: bytes):
    def patch(raw):
        raw[offset : offset + len(value)] = value

    return patch


def _a_longer_buffer(tree, data):
    tree["buffers"][0]["byteLength"] = len(data) + 64
    return tree, data


def _zeros(tree, data):
    """An accessor without a bufferView is zeros of its count: trimesh allocates them."""
    tree["accessors"][1].pop("bufferView")
    tree["accessors"][1]["count"] = 2**40
    return tree, data


def _tree_and_percent(folder: Path):
    """A tree of nodes (one mesh instanced twice, once scaled), the buffer named with %20."""
    tree, data = document(8, uri="mesh%20data.bin")
    _nodes(
        [0], [{"children": [1, 2]}, {"mesh": 0}, {"children": [3]}, {"mesh": 0, "scale": [2, 2, 2]}]
    )(tree, data)
    scene, mesh = write_case(folder, tree, None)
    (folder / "mesh data.bin").write_bytes(data)
    return scene, mesh, ()


_B = "buffers[0].uri"
_FIFO, _OUT, _RELATIVE = (
    "is a FIFO, not a regular file",
    "outside the scene's folder",
    "expected a relative path",
)
_P0 = ("meshes", 0, "primitives", 0)
_NOT_A_TREE = [{"children": [2]}, {"children": [2]}, {"mesh": 0}]

#: ``(id, builder, exit code, fragment of the error line, glTF key it names)``: the issue's
#: five first, then more of their kind, malformed documents, and valid files (exit 0).
TABLE = (
    ("buffer a FIFO", _buffer_fifo, 2, _FIFO, _B),
    ("texture a FIFO", _texture("texture.png", os.mkfifo), 2, _FIFO, "images[0].uri"),
    ("buffer a 20 GB sparse file", _sparse(SPARSE_BYTES), 2, "MAX_GLTF_BUFFER_BYTES", "buffers[0].byteLength"),
    ("8192 nodes instancing 65536 triangles", _changed(lambda t, d: (t, d), triangles=BOMB_TRIANGLES, instances=BOMB_INSTANCES), 2, f"{BOMB_TRIANGLES * BOMB_INSTANCES} triangles after instancing", "nodes"),
    ("a cyclic node graph", _changed(_nodes([0], [{"mesh": 0, "children": [1]}, {"children": [2]}, {"children": [1]}])), 2, "a cycle", "nodes[2].children"),
    # More of their kind.
    ("a node its own child", _changed(_set(("nodes", 0, "children"), [0])), 2, "a cycle", "nodes[0].children"),
    ("a node with two parents", _changed(_nodes([0, 1], _NOT_A_TREE)), 2, "is already a child of nodes[0]", "nodes[1].children"),
    ("a scene root that is a child", _changed(_nodes([0, 1], [{"children": [1]}, {"mesh": 0}])), 2, "is a child of nodes[0]", "scenes[0].nodes"),
    ("buffer a symlink out of the folder", _beside("link.bin", _link_out), 2, _OUT, _B),
    ("buffer a symlink to /dev/zero", _beside("zero.bin", _link_device("zero.bin")), 2, _OUT, _B),
    ("buffer a folder", _beside("sub.bin", lambda f: (f / "sub.bin").mkdir() or ()), 2, "is a folder, not a regular file", _B),
    ("buffer ../ out of the folder", _beside("../outside/victim.bin", lambda f: (victim(f),)), 2, _OUT, _B),
    ("buffer an absolute path", _beside("/etc/passwd", lambda f: ()), 2, _RELATIVE, _B),
    ("buffer a file: URI", _beside("file:///etc/passwd", lambda f: ()), 2, _RELATIVE, _B),
    ("buffer an http: URI", _beside("http://127.0.0.1:9/mesh.bin", lambda f: ()), 2, _RELATIVE, _B),
    ("buffer missing", _beside("missing.bin", lambda f: ()), 2, "does not exist", _B),
    ("buffer a NUL in its URI", _beside("mesh\0.bin", lambda f: ()), 2, "contains a NUL byte", _B),
    ("texture a symlink to /dev/zero", _texture("zero.png", lambda p: p.symlink_to("/dev/zero")), 2, _OUT, "images[0].uri"),
    ("buffer file shorter than its byteLength", _changed(_short_file), 2, "fewer than its byteLength", _B),
    ("data: URI shorter than its byteLength", _changed(_data_uri(cut=12)), 2, "fewer than its byteLength", _B),
    ("an accessor beyond its bufferView", _changed(_set(("accessors", 1, "count"), 10**6)), 2, "beyond the", "accessors[1]"),
    ("an accessor of 2^40 zeros (no bufferView)", _changed(_zeros), 2, "elements; an accessor may hold at most", "accessors[1].count"),
    ("a bufferView beyond its buffer", _changed(_set(("bufferViews", 1, "byteOffset"), 2**31)), 2, "beyond the", "bufferViews[1]"),
    # Malformed documents.
    ("not JSON", _changed(_raw(b'{"asset": {')), 2, "not JSON (at line 1, column 12", ""),
    ("not UTF-8", _changed(_raw(b'{"asset": "\xff"}')), 2, "not UTF-8 (at byte 11)", ""),
    ("nested 10,000 deep", _changed(_raw(b"[" * DEEP + b"]" * DEEP)), 2, "nested too deeply to parse", ""),
    ("a list, not an object", _changed(_raw(b"[]")), 2, "a list; expected a JSON object", ""),
    ("NaN", _changed(_raw(b'{"asset": {"version": "2.0"}, "x": NaN}')), 2, "NaN is not a JSON number", ""),
    ("glTF 1.0", _changed(_set(("asset", "version"), "1.0")), 2, "'1.0'; expected '2.0'", "asset.version"),
    ("asset missing", _changed(_set(("asset",), drop=True)), 2, "missing", "asset"),
    ("byteLength missing", _changed(_set(("buffers", 0, "byteLength"), drop=True)), 2, "missing; expected a whole number", "buffers[0].byteLength"),
    ("byteLength a string", _changed(_set(("buffers", 0, "byteLength"), "48")), 2, "'48'; expected a whole number", "buffers[0].byteLength"),
    ("count a float", _changed(_set(("accessors", 0, "count"), 6.5)), 2, "6.5; expected a whole number", "accessors[0].count"),
    ("componentType unknown", _changed(_set(("accessors", 0, "componentType"), 7)), 2, "7; expected one of", "accessors[0].componentType"),
    ("type unknown", _changed(_set(("accessors", 1, "type"), "VEC7")), 2, "'VEC7'; expected one of", "accessors[1].type"),
    ("POSITION missing", _changed(_set((*_P0, "attributes"), {})), 2, "missing", "meshes[0].primitives[0].attributes.POSITION"),
    ("primitive mode unknown", _changed(_set((*_P0, "mode"), 9)), 2, "9; expected one of", "meshes[0].primitives[0].mode"),
    ("mesh index out of range", _changed(_set(("nodes", 0, "mesh"), 5)), 2, "5; expected an index of meshes (0 to 0)", "nodes[0].mesh"),
    ("child index out of range", _changed(_set(("nodes", 0, "children"), [-1])), 2, "-1; expected an index of nodes (0 to 0)", "nodes[0].children[0]"),
    ("children not a list", _changed(_set(("nodes", 0, "children"), 1)), 2, "1; expected a list", "nodes[0].children"),
    ("scene index out of range", _changed(_set(("scene",), 3)), 2, "3; expected an index of scenes (0 to 0)", "scene"),
    ("matrix of 3 numbers", _changed(_set(("nodes", 0, "matrix"), [1, 0, 0])), 2, "3 entries; expected 16 finite numbers", "nodes[0].matrix"),
    ("bufferViews a string", _changed(_set(("bufferViews",), "x")), 2, "'x'; expected a list", "bufferViews"),
    ("GLB: a wrong magic", _glb(_poke(0, b"xxxx")), 2, "not a GLB file", ""),
    ("GLB: a length that is not the file's", _glb(_poke(8, struct.pack("<I", 2**31))), 2, "but the file has", ""),
    ("GLB: a JSON chunk longer than the file", _glb(_poke(12, struct.pack("<I", 2**30))), 2, "runs past the end", ""),
    ("GLB: a BIN chunk shorter than buffers[0]", _glb(change=_a_longer_buffer), 2, "fewer than its byteLength", "buffers[0].byteLength"),
    # Valid files: they load.
    ("valid: a glTF and its buffer", _changed(lambda t, d: (t, d), triangles=8), 0, "", ""),
    ("valid: a GLB", _glb(), 0, "", ""),
    ("valid: a data: URI buffer and 4 instances", _changed(_data_uri(), triangles=8, instances=4), 0, "", ""),
    ("valid: a tree of nodes, a URI with %20", _tree_and_percent, 0, "", ""),
    ("valid: a texture that is missing (never read)", _texture("absent.png"), 0, "", ""),
    ("valid: a small buffer in a 20 GB sparse file (only byteLength read)", _sparse(None), 0, "", ""),
)  # fmt: skip


def build(cid: str, root: Path) -> GltfCase:
    """Case ``cid`` built in a fresh folder under ``root``."""
    _, builder, code, fragment, key = next(row for row in TABLE if row[0] == cid)
    scene, mesh, victims = builder(root / "scene")
    return GltfCase(cid, scene, mesh, code, fragment, key, victims)


#: Every case by id.
CASES = [row[0] for row in TABLE]
#: The issue's own cases (the rest are more of their kind).
ISSUE_CASES = CASES[:5]


if __name__ == "__main__":
    out = Path(sys.argv[1])
    for number, cid in enumerate(CASES):
        case = build(cid, out / f"{number:02d}")
        print(f"{number:02d}  {case.code}  {cid}: {case.scene}")
