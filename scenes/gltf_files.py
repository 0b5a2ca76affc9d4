"""glTF 2.0 mesh files (``.gltf``, ``.glb``), checked in pure Python before trimesh reads them.

trimesh opens every buffer and image a glTF names and instances every node: a hostile
glTF made a scene load wait on a FIFO forever, read a 20 GB sparse buffer into memory,
build 2^29 triangles from 8192 nodes instancing one mesh, and accept a cyclic node graph
(issue 28). :func:`read_layout` reads the document itself and checks, before anything
is decoded or allocated:

- the document: a regular file; a GLB's header and chunks agree with the file's size;
  UTF-8 JSON (NaN, duplicate keys, nesting too deep refused), an object, glTF 2.x;
- every buffer: a ``byteLength`` (all of them together at most
  :data:`~shadowproof.scenes.limits.MAX_GLTF_BUFFER_BYTES`) whose bytes are there: the
  GLB's BIN chunk, a ``data:`` URI, or a relative path to a regular file inside the
  scene's folder (a FIFO, a device, a folder or a symlink out of the folder is refused
  from its ``stat``, never opened), holding at least that many bytes;
- every image a URI names: where it exists, inside the folder and a regular file. Images
  are never read: shadowproof uses a mesh file's geometry alone (trimesh is told to skip
  materials);
- every bufferView inside its buffer, every accessor inside its bufferView, each of at
  most :data:`MAX_ACCESSOR_COUNT` elements, all of them together of at most
  ``MAX_GLTF_BUFFER_BYTES``;
- the node graph: indices in range, a set of trees (no cycle, one parent a node, a
  scene's nodes roots), with at most :data:`MAX_ENTRIES` entries in any list;
- triangles and vertices: those of every primitive (trimesh builds each one), and those
  after instancing (the scene trimesh loads: each primitive once per node that reaches
  it), which the caller holds to the scene's triangle budget.

:func:`load_mesh` then reads each buffer (only its ``byteLength`` bytes, from a
non-blocking open checked again with ``fstat``) and hands trimesh the document from
memory with a resolver that serves those bytes and nothing else.

Every refusal is a :class:`GltfError`: ``<file>: <key>: <what is wrong and what is valid>``.
"""

from __future__ import annotations

import io
import math
import os
import re
import stat
import struct
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

from . import limits
from .errors import UserError
from .files import StrictJSONError, _file_kind, parse_strict_json

#: Most elements in one accessor: 3 per triangle of MAX_TRIANGLES (an index list of the
#: largest mesh a scene holds, or a vertex attribute of its unshared corners).
MAX_ACCESSOR_COUNT = 3 * limits.MAX_TRIANGLES
#: Most entries in any one list of a glTF (nodes, accessors, bufferViews, buffers, images,
#: a node's children), most primitives in all its meshes and most primitive instances
#: after instancing: trimesh builds an object or a scene-graph frame (kilobytes, and time)
#: for each; large CAD exports hold a few thousand.
MAX_ENTRIES = 2**16

#: Bytes of each accessor componentType, and the elements of each accessor type.
COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
TYPE_ELEMENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
#: Primitive modes (0-6: points, lines, line loop, line strip, triangles, strip, fan).
MODES = range(7)
_TRIANGLES, _STRIP, _FAN = 4, 5, 6

_GLB_MAGIC, _GLB_JSON, _GLB_BIN = b"glTF", 0x4E4F534A, 0x004E4942
#: A URI scheme (``file:``, ``http:``); ``data:`` is the one glTF buffers may use inline.
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
_DATA_URI = re.compile(r"^data:[^,]*;base64,", re.ASCII)


class GltfError(UserError):
    """A glTF mesh file that is malformed or exceeds a bound: ``<file>: <key>: <message>``."""

    def __init__(self, path, key: str, message: str):
        self.path, self.key = str(path), key
        super().__init__(f"{path}: {key}: {message}" if key else f"{path}: {message}")


@dataclass
class GltfLayout:
    """A checked glTF: what :func:`load_mesh` needs, and what it will build.

    ``triangles`` and ``vertices`` are those after instancing; ``instancing`` says how
    they arise, for a message that refuses them.
    """

    path: Path
    raw: bytes  # the whole file (a .gltf's JSON, or the GLB)
    glb: bool
    bin_chunk: bytes | None
    tree: dict
    triangles: int = 0
    vertices: int = 0
    instancing: str = ""
    files: dict = field(default_factory=dict)  # buffer index -> resolved Path


def _show(value) -> str:
    if isinstance(value, dict):
        return "an object"
    text = repr(value) if isinstance(value, str) else _json_text(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _json_text(value) -> str:
    if value is True or value is False or value is None:
        return {True: "true", False: "false", None: "null"}[value]
    return repr(value)


class _Document:
    """Typed look-ups in a glTF's JSON, each naming its key in the error it raises."""

    def __init__(self, path: Path, tree: dict):
        self.path, self.tree = path, tree

    def fail(self, key: str, message: str):
        raise GltfError(self.path, key, message)

    def items(self, table: dict, name: str, key: str, kind=dict) -> list:
        """``table[name]``, a list (missing: empty) of ``kind`` entries."""
        value = table.get(name, [])
        if not isinstance(value, list):
            self.fail(key, f"{_show(value)}; expected a list")
        if len(value) > MAX_ENTRIES:
            self.fail(key, f"{len(value)} entries; at most {MAX_ENTRIES} (MAX_ENTRIES)")
        for i, item in enumerate(value):
            if not isinstance(item, kind) or isinstance(item, bool):
                self.fail(f"{key}[{i}]", f"{_show(item)}; expected {_KIND_WORDS[kind]}")
        return value

    def whole(self, table: dict, name: str, key: str, *, low=0, default=None) -> int:
        """``table[name]``, a whole number of at least ``low``."""
        value = table.get(name, default)
        if value is None:
            self.fail(key, "missing; expected a whole number")
        if not isinstance(value, int) or isinstance(value, bool):
            self.fail(key, f"{_show(value)}; expected a whole number")
        if value < low:
            self.fail(key, f"{value}; expected a whole number of at least {low}")
        return value

    def index(self, value, key: str, of: str) -> int:
        """``value``, an index of the document's ``of`` list."""
        length = len(self.tree.get(of, []))
        if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < length:
            valid = f"(0 to {length - 1})" if length else "(there are none)"
            shown = "missing" if value is None else _show(value)
            self.fail(key, f"{shown}; expected an index of {of} {valid}")
        return value

    def one_of(self, table: dict, name: str, key: str, valid, default=None):
        value = table.get(name, default)
        if value is None:
            self.fail(key, f"missing; expected one of {_listed(valid)}")
        if isinstance(value, bool) or value not in valid:
            self.fail(key, f"{_show(value)}; expected one of {_listed(valid)}")
        return value


_KIND_WORDS = {dict: "an object", int: "a whole number", str: "a string"}


def _listed(valid) -> str:
    return ", ".join(_show(v) for v in valid)


# --------------------------------------------------------------------------- the file


def _read_document_file(path: Path) -> bytes:
    """The glTF's own bytes: a regular file of at most MAX_MESH_FILE_BYTES (a FIFO is
    refused from ``fstat`` of a non-blocking open, never read)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise GltfError(path, "", f"cannot read it: {exc.strerror or exc}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise GltfError(path, "", f"{_file_kind(info.st_mode)}, not a regular file")
        with os.fdopen(os.dup(fd), "rb") as fh:
            raw = fh.read(limits.MAX_MESH_FILE_BYTES + 1)
    except OSError as exc:
        raise GltfError(path, "", f"cannot read it: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(raw) > limits.MAX_MESH_FILE_BYTES:
        raise GltfError(
            path, "", f"more than the {limits.MAX_MESH_FILE_BYTES} bytes a mesh file may hold"
        )
    return raw


def _glb_chunks(path: Path, raw: bytes) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the BIN chunk (or None) of the GLB ``raw``, after checking that
    its header and chunk lengths agree with the file's size."""
    if len(raw) < 20 or raw[:4] != _GLB_MAGIC:
        raise GltfError(path, "", f"not a GLB file (it starts {raw[:4]!r}, not b'glTF')")
    version, length = struct.unpack_from("<II", raw, 4)
    if version != 2:
        raise GltfError(path, "", f"GLB version {version}; expected 2 (glTF 2.0)")
    if length != len(raw):
        raise GltfError(
            path, "", f"the GLB header declares {length} bytes, but the file has {len(raw)}"
        )
    chunks, offset = [], 12
    while offset < len(raw) and len(chunks) < 2:
        if offset + 8 > len(raw):
            raise GltfError(path, "", f"a GLB chunk header at byte {offset} runs past the end")
        size, kind = struct.unpack_from("<II", raw, offset)
        if offset + 8 + size > len(raw):
            raise GltfError(
                path,
                "",
                f"the GLB chunk at byte {offset} of {size} bytes runs past the end of the "
                f"file ({len(raw)} bytes)",
            )
        chunks.append((kind, raw[offset + 8 : offset + 8 + size]))
        offset += 8 + size
    if chunks[0][0] != _GLB_JSON:
        raise GltfError(path, "", "the GLB's first chunk is not its JSON chunk")
    binary = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == _GLB_BIN else None
    return chunks[0][1], binary


def _parse(path: Path, text: bytes) -> dict:
    try:
        tree = parse_strict_json(text)
    except StrictJSONError as exc:
        if exc.kind == "not_utf8":
            message = f"not UTF-8 (at byte {exc.detail})"
        elif exc.kind == "invalid":
            line, column, words = exc.detail
            message = f"not JSON (at line {line}, column {column}: {words})"
        elif exc.kind == "too_deep":
            message = "nested too deeply to parse"
        else:
            message = str(exc.detail)
        raise GltfError(path, "", f"{message}; expected a glTF 2.0 document") from None
    if not isinstance(tree, dict):
        kind = "a list" if isinstance(tree, list) else f"a JSON {type(tree).__name__}"
        raise GltfError(path, "", f"{kind}; expected a JSON object (a glTF 2.0 document)")
    return tree


def _check_asset(doc: _Document) -> None:
    asset = doc.tree.get("asset")
    if not isinstance(asset, dict):
        doc.fail("asset", f"{'missing' if asset is None else _show(asset)}; expected an object")
    version = asset.get("version")
    if not isinstance(version, str) or not re.fullmatch(r"2\.\d+", version):
        doc.fail("asset.version", f"{_show(version)}; expected '2.0' (glTF 2.0)")


# --------------------------------------------------------------------------- buffers


def _resolve_uri(doc: _Document, key: str, uri, *, folder: Path, allow_outside: bool) -> Path:
    """The file a buffer's or image's relative ``uri`` names, inside ``folder``."""
    if not isinstance(uri, str):
        doc.fail(key, f"{_show(uri)}; expected a string")
    name = unquote(uri)
    if "\0" in name:
        doc.fail(key, f"{_show(uri)} contains a NUL byte; expected a relative path")
    if _SCHEME.match(name) or name.startswith(("/", "\\")):
        what = "a URI with a scheme" if _SCHEME.match(name) else "an absolute path"
        doc.fail(key, f"{_show(uri)} is {what}; expected a relative path (a file beside the glTF)")
    try:
        path = (doc.path.parent / name).resolve()
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop (Python < 3.13)
        doc.fail(key, f"{_show(uri)}: cannot resolve the path: {getattr(exc, 'strerror', exc)}")
    if not allow_outside and not path.is_relative_to(folder):
        doc.fail(
            key,
            f"{_show(uri)} resolves to {path}, outside the scene's folder {folder}; move it "
            "next to the scene, or allow it explicitly (--allow-outside-paths)",
        )
    return path


def _file_problem(path: Path, length: int | None) -> str | None:
    """Why ``path`` cannot be a buffer of ``length`` bytes (None: any size, an image), or
    None; from its ``stat``: nothing is opened."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        return f"does not exist ({path})"
    except OSError as exc:
        return f"cannot be read ({path}: {exc.strerror or exc})"
    if not stat.S_ISREG(info.st_mode):
        return f"is {_file_kind(info.st_mode)}, not a regular file ({path})"
    if length is not None and info.st_size < length:
        return f"holds {info.st_size} bytes, fewer than its byteLength {length}"
    return None


def _data_uri_length(doc: _Document, key: str, uri: str) -> int:
    """Bytes a base64 ``data:`` URI decodes to, counted without decoding it."""
    payload = uri[_DATA_URI.match(uri).end() :]
    if re.search(r"[^A-Za-z0-9+/=]", payload):
        doc.fail(key, "a data: URI whose payload is not base64")
    return len(payload) * 3 // 4 - payload[-2:].count("=")


def _check_buffers(doc: _Document, layout: GltfLayout, folder: Path, allow_outside: bool) -> list:
    """Each buffer's byteLength, after checking its bytes are there (see the module)."""
    lengths = []
    for i, buffer in enumerate(doc.items(doc.tree, "buffers", "buffers")):
        key = f"buffers[{i}]"
        length = doc.whole(buffer, "byteLength", f"{key}.byteLength", low=1)
        lengths.append(length)
        if sum(lengths) > limits.MAX_GLTF_BUFFER_BYTES:
            doc.fail(
                f"{key}.byteLength",
                f"{length} bytes, {sum(lengths)} with the buffers before it; a glTF's "
                f"buffers may hold at most {limits.MAX_GLTF_BUFFER_BYTES} bytes "
                "(MAX_GLTF_BUFFER_BYTES, the data of MAX_TRIANGLES triangles)",
            )
        uri = buffer.get("uri")
        if uri is None:
            if not layout.glb or i != 0:
                doc.fail(f"{key}.uri", "missing; only a GLB's first buffer may have none")
            held = len(layout.bin_chunk or b"")
            if held < length:
                doc.fail(
                    f"{key}.byteLength",
                    f"the GLB's BIN chunk holds {held} bytes, fewer than its byteLength {length}",
                )
        elif isinstance(uri, str) and _DATA_URI.match(uri):
            held = _data_uri_length(doc, f"{key}.uri", uri)
            if held < length:
                doc.fail(
                    f"{key}.uri",
                    f"a data: URI of {held} bytes, fewer than its byteLength {length}",
                )
        else:
            path = _resolve_uri(doc, f"{key}.uri", uri, folder=folder, allow_outside=allow_outside)
            problem = _file_problem(path, length)
            if problem is not None:
                doc.fail(f"{key}.uri", f"{_show(uri)} {problem}")
            layout.files[i] = path
    return lengths


def _check_images(doc: _Document, folder: Path, allow_outside: bool) -> None:
    """Images named by a file URI: inside the folder and, where they exist, regular files.
    They are never read (see the module)."""
    for i, image in enumerate(doc.items(doc.tree, "images", "images")):
        uri = image.get("uri")
        if uri is None or (isinstance(uri, str) and uri.startswith("data:")):
            continue
        key = f"images[{i}].uri"
        path = _resolve_uri(doc, key, uri, folder=folder, allow_outside=allow_outside)
        problem = _file_problem(path, None)
        if problem is not None and not problem.startswith("does not exist"):
            doc.fail(key, f"{_show(uri)} {problem}")


def _check_views(doc: _Document, buffer_lengths: list) -> list:
    """Each bufferView's byteLength, after checking it lies inside its buffer."""
    lengths = []
    for i, view in enumerate(doc.items(doc.tree, "bufferViews", "bufferViews")):
        key = f"bufferViews[{i}]"
        buffer = doc.index(view.get("buffer"), f"{key}.buffer", "buffers")
        offset = doc.whole(view, "byteOffset", f"{key}.byteOffset", default=0)
        length = doc.whole(view, "byteLength", f"{key}.byteLength", low=1)
        if "byteStride" in view:
            stride = doc.whole(view, "byteStride", f"{key}.byteStride", low=4)
            if stride > 252:
                doc.fail(f"{key}.byteStride", f"{stride}; expected at most 252")
        if offset + length > buffer_lengths[buffer]:
            doc.fail(
                key,
                f"bytes {offset} to {offset + length} lie beyond the "
                f"{buffer_lengths[buffer]} bytes of buffers[{buffer}]",
            )
        lengths.append(length)
        if sum(lengths) > limits.MAX_GLTF_BUFFER_BYTES:
            doc.fail(
                key,
                f"the bufferViews span {sum(lengths)} bytes; at most "
                f"{limits.MAX_GLTF_BUFFER_BYTES} (MAX_GLTF_BUFFER_BYTES) are read",
            )
    return lengths


def _check_accessors(doc: _Document, view_lengths: list) -> list:
    """Each accessor's count, after checking its type, its bound and its extent."""
    counts, total = [], 0
    for i, accessor in enumerate(doc.items(doc.tree, "accessors", "accessors")):
        key = f"accessors[{i}]"
        component = doc.one_of(accessor, "componentType", f"{key}.componentType", COMPONENT_BYTES)
        kind = doc.one_of(accessor, "type", f"{key}.type", TYPE_ELEMENTS)
        count = doc.whole(accessor, "count", f"{key}.count", low=1)
        if count > MAX_ACCESSOR_COUNT:
            doc.fail(
                f"{key}.count",
                f"{count} elements; an accessor may hold at most {MAX_ACCESSOR_COUNT} "
                "(3 per triangle of MAX_TRIANGLES)",
            )
        size = COMPONENT_BYTES[component] * TYPE_ELEMENTS[kind]
        total += count * size
        if total > limits.MAX_GLTF_BUFFER_BYTES:
            doc.fail(
                key,
                f"the accessors decode to {total} bytes; at most "
                f"{limits.MAX_GLTF_BUFFER_BYTES} (MAX_GLTF_BUFFER_BYTES)",
            )
        offset = doc.whole(accessor, "byteOffset", f"{key}.byteOffset", default=0)
        if "bufferView" in accessor:
            view = doc.index(accessor["bufferView"], f"{key}.bufferView", "bufferViews")
            stride = doc.tree["bufferViews"][view].get("byteStride", size)
            end = offset + stride * (count - 1) + size
            if end > view_lengths[view]:
                doc.fail(
                    key,
                    f"{count} {kind} of {COMPONENT_BYTES[component]}-byte components from "
                    f"byte {offset} end at byte {end}, beyond the {view_lengths[view]} "
                    f"bytes of bufferViews[{view}]",
                )
        if "sparse" in accessor:
            sparse = accessor["sparse"]
            if not isinstance(sparse, dict):
                doc.fail(f"{key}.sparse", f"{_show(sparse)}; expected an object")
            sparse_count = doc.whole(sparse, "count", f"{key}.sparse.count", low=1)
            if sparse_count > count:
                doc.fail(f"{key}.sparse.count", f"{sparse_count}; expected at most {count}")
        counts.append(count)
    return counts


# --------------------------------------------------------------------------- geometry


def _primitive_counts(doc: _Document, counts: list) -> list:
    """Per mesh, (triangles, vertices, primitives) of its primitives."""
    meshes = []
    for m, mesh in enumerate(doc.items(doc.tree, "meshes", "meshes")):
        primitives = doc.items(mesh, "primitives", f"meshes[{m}].primitives")
        if not primitives:
            doc.fail(f"meshes[{m}].primitives", "missing or empty; expected a primitive")
        triangles = vertices = 0
        for p, primitive in enumerate(primitives):
            key = f"meshes[{m}].primitives[{p}]"
            attributes = primitive.get("attributes")
            if not isinstance(attributes, dict):
                doc.fail(f"{key}.attributes", f"{_show(attributes)}; expected an object")
            for name, accessor in attributes.items():
                doc.index(accessor, f"{key}.attributes.{name}", "accessors")
            if "POSITION" not in attributes:
                doc.index(None, f"{key}.attributes.POSITION", "accessors")
            corners = vertices_here = counts[attributes["POSITION"]]
            if "indices" in primitive:
                corners = counts[doc.index(primitive["indices"], f"{key}.indices", "accessors")]
            mode = doc.one_of(primitive, "mode", f"{key}.mode", MODES, default=_TRIANGLES)
            if mode == _TRIANGLES:
                triangles += corners // 3
            elif mode in (_STRIP, _FAN):
                triangles += max(corners - 2, 0)
            vertices += vertices_here
        meshes.append((triangles, vertices, len(primitives)))
    return meshes


def _check_nodes(doc: _Document) -> list:
    """The nodes, after checking their fields; returns each node's children."""
    nodes = doc.items(doc.tree, "nodes", "nodes")
    children = []
    for i, node in enumerate(nodes):
        key = f"nodes[{i}]"
        if "mesh" in node:
            doc.index(node["mesh"], f"{key}.mesh", "meshes")
        kids = doc.items(node, "children", f"{key}.children", kind=int)
        for c, child in enumerate(kids):
            doc.index(child, f"{key}.children[{c}]", "nodes")
        for name, size in (("matrix", 16), ("translation", 3), ("rotation", 4), ("scale", 3)):
            value = node.get(name)
            if value is None:
                continue
            if (
                not isinstance(value, list)
                or len(value) != size
                or not all(
                    isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in value
                )
            ):
                entries = f"{len(value)} entries" if isinstance(value, list) else _show(value)
                doc.fail(f"{key}.{name}", f"{entries}; expected {size} finite numbers")
        children.append(kids)
    return children


def _check_tree(doc: _Document, children: list) -> list:
    """Each node's parent (or None), after checking the nodes form a set of trees: no
    cycle (a depth-first walk, without recursion), then one parent a node."""
    state = [0] * len(children)  # 0 unseen, 1 on the walk's path, 2 done
    for start in range(len(children)):
        if state[start]:
            continue
        path, stack = [start], [iter(children[start])]
        state[start] = 1
        while stack:
            child = next(stack[-1], None)
            if child is None:
                state[path.pop()] = 2
                stack.pop()
            elif state[child] == 1:
                loop = path[path.index(child) :] + [child]
                doc.fail(
                    f"nodes[{path[-1]}].children",
                    f"node {child} is its own ancestor (nodes "
                    f"{' -> '.join(map(str, loop))}): a cycle; glTF's nodes form trees",
                )
            elif state[child] == 0:
                state[child] = 1
                path.append(child)
                stack.append(iter(children[child]))
    parent = [None] * len(children)
    for i, kids in enumerate(children):
        for child in kids:
            if parent[child] is not None:
                doc.fail(
                    f"nodes[{i}].children",
                    f"node {child} is already a child of nodes[{parent[child]}]; glTF's "
                    "nodes form trees (a node has at most one parent)",
                )
            parent[child] = i
    return parent


def _scene_roots(doc: _Document, parent: list) -> list | None:
    """The root nodes of the scene trimesh loads (``scene``, else the first), checked;
    None when the document has no scenes (each mesh then counts once: an upper bound, as
    trimesh instances none)."""
    scenes = doc.items(doc.tree, "scenes", "scenes")
    if "scene" in doc.tree:
        doc.index(doc.tree["scene"], "scene", "scenes")
    if not scenes:
        return None
    number = doc.tree.get("scene", 0)
    key = f"scenes[{number}].nodes"
    roots = doc.items(scenes[number], "nodes", key, kind=int)
    seen = set()
    for r, root in enumerate(roots):
        doc.index(root, f"{key}[{r}]", "nodes")
        if parent[root] is not None:
            doc.fail(
                key, f"node {root} is a child of nodes[{parent[root]}]; a scene's nodes are roots"
            )
        if root in seen:
            doc.fail(key, f"node {root} is listed twice")
        seen.add(root)
    return roots


def _count_instances(doc: _Document, layout: GltfLayout, meshes: list, children, roots) -> None:
    """Triangles and vertices after instancing, into ``layout``."""
    nodes = doc.tree.get("nodes", [])
    if roots is None:
        uses = {m: 1 for m in range(len(meshes))}
    else:
        uses, stack = {}, list(roots)
        while stack:  # a set of trees: each node is reached once
            node = stack.pop()
            stack.extend(children[node])
            if "mesh" in nodes[node]:
                uses[nodes[node]["mesh"]] = uses.get(nodes[node]["mesh"], 0) + 1
    layout.triangles = sum(meshes[m][0] * n for m, n in uses.items())
    layout.vertices = sum(meshes[m][1] * n for m, n in uses.items())
    instances = sum(meshes[m][2] * n for m, n in uses.items())
    most = max(uses, key=lambda m: meshes[m][0] * uses[m], default=None)
    if most is not None:
        layout.instancing = (
            f"{uses[most]} node(s) instance meshes[{most}] ({meshes[most][0]} triangles "
            f"each), of {sum(uses.values())} mesh instances in all"
        )
    if instances > MAX_ENTRIES:
        doc.fail(
            "nodes",
            f"{instances} primitive instances after instancing; at most {MAX_ENTRIES} "
            "(MAX_ENTRIES: trimesh builds a frame for each)",
        )


def _check_geometry(doc: _Document, layout: GltfLayout, counts: list) -> None:
    meshes = _primitive_counts(doc, counts)
    primitives = sum(p for _, _, p in meshes)
    if primitives > MAX_ENTRIES:
        doc.fail("meshes", f"{primitives} primitives; at most {MAX_ENTRIES} (MAX_ENTRIES)")
    built = sum(t for t, _, _ in meshes), sum(v for _, v, _ in meshes)
    if built[0] > limits.MAX_TRIANGLES or built[1] > 3 * limits.MAX_TRIANGLES:
        doc.fail(
            "meshes",
            f"{built[0]} triangles and {built[1]} vertices in all the meshes' primitives "
            "(each is built, instanced or not); a mesh file may hold at most "
            f"{limits.MAX_TRIANGLES} triangles (MAX_TRIANGLES) and 3 vertices a triangle",
        )
    children = _check_nodes(doc)
    parent = _check_tree(doc, children)
    roots = _scene_roots(doc, parent)
    _count_instances(doc, layout, meshes, children, roots)


def read_layout(path, *, folder, allow_outside: bool = False) -> GltfLayout:
    """The glTF (or GLB) at ``path``, checked as the module says; nothing but the file
    itself is read, nothing decoded.

    Parameters
    ----------
    path : path-like
        The mesh file, resolved.
    folder : path-like
        The scene's folder: every file the glTF names must resolve inside it. A relative
        folder is taken from the working directory, as ``path`` is.
    allow_outside : bool
        Allow files outside ``folder`` (``--allow-outside-paths``).

    Raises
    ------
    GltfError
    """
    path, folder = Path(path), Path(folder).resolve()  # files' paths are compared resolved
    raw = _read_document_file(path)
    glb = raw[:4] == _GLB_MAGIC or path.suffix.lower() == ".glb"
    text, bin_chunk = _glb_chunks(path, raw) if glb else (raw, None)
    layout = GltfLayout(path, raw, glb, bin_chunk, _parse(path, text))
    doc = _Document(path, layout.tree)
    _check_asset(doc)
    buffer_lengths = _check_buffers(doc, layout, folder, allow_outside)
    _check_images(doc, folder, allow_outside)
    view_lengths = _check_views(doc, buffer_lengths)
    counts = _check_accessors(doc, view_lengths)
    _check_geometry(doc, layout, counts)
    return layout


# --------------------------------------------------------------------------- loading


def _read_buffer(layout: GltfLayout, index: int, length: int) -> bytes:
    """The first ``length`` bytes of buffer ``index``'s file, opened without blocking and
    without following a link, checked again with ``fstat``."""
    path, key = layout.files[index], f"buffers[{index}].uri"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        raise GltfError(layout.path, key, f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise GltfError(layout.path, key, f"{path} is {_file_kind(info.st_mode)}")
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(length)
    except OSError as exc:
        raise GltfError(layout.path, key, f"cannot read {path}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(data) < length:
        raise GltfError(layout.path, key, f"{path} holds {len(data)} bytes, fewer than {length}")
    return data


def _resources(layout: GltfLayout) -> dict:
    """URI -> bytes of every buffer that lives in a file (the only names trimesh gets)."""
    served = {}
    for i, buffer in enumerate(layout.tree.get("buffers", [])):
        if i in layout.files:  # data: URIs trimesh decodes; the GLB's BIN it has
            served[buffer["uri"]] = _read_buffer(layout, i, buffer["byteLength"])
    return served


def load_mesh(layout: GltfLayout):
    """The checked glTF as one trimesh mesh (geometry only; the node transforms applied).

    Raises
    ------
    GltfError
        A buffer changed since it was checked.
    Exception
        Whatever trimesh raises on input it cannot read.
    """
    import trimesh  # deferred: only scenes that name mesh files pay for the import

    resolver = trimesh.resolvers.ZipResolver(_resources(layout))
    return trimesh.load(
        io.BytesIO(layout.raw),
        file_type="glb" if layout.glb else "gltf",
        resolver=resolver,
        force="mesh",
        process=False,
        skip_materials=True,
    )
