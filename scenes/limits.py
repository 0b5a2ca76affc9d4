"""What a run can hold: the bounds every scene value and size flag is checked against.

Each bound is stated in the error that refuses a value beyond it, so a user learns the
limit from the message. The loader checks them while reading a file, before anything is
built, traced or rendered; the command line checks its flags against the same numbers.

Geometry reaches Embree and OpenGL as float32, camera-relative (see
:meth:`~shadowproof.scenes.model.Scene.camera_relative_soup`); the numeric bounds below
keep every product the reference and the shaders form (dot and cross products of
positions, squared distances, projection terms) finite and above float32's smallest
normal number, so no computation overflows, underflows to zero or turns into NaN.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from .errors import SceneError

if TYPE_CHECKING:  # numpy is imported by the checks that use it: `--help` needs none
    import numpy as np

#: Largest magnitude of any coordinate, vector component or length, in scene units.
#: Camera-relative positions then stay below ~2e12 and their squared sums below ~1.2e25,
#: thirteen orders of magnitude inside float32's 3.4e38, while float64 world coordinates
#: keep a resolution of 1.2e-4 units at the bound (the hard cases move scenes by 1e6).
MAX_COORDINATE = 1e12
#: Smallest accepted length (near plane, radii, primitive sizes, edge vectors) and the
#: smallest length of a direction vector, in scene units. Squares of it (1e-18) and areas
#: of triangles with such sides stay far above float32's smallest normal (1.2e-38).
MIN_LENGTH = 1e-9
#: Bounds on the magnitude of a scale factor (transform.scale, --scale): their product
#: with any accepted length stays within [MIN_LENGTH, MAX_COORDINATE] for sane geometry.
MIN_SCALE_FACTOR = 1e-9
MAX_SCALE_FACTOR = 1e9
#: An object must span at least this share of its greatest distance from the camera: at
#: 2^-20 (8 float32 ULPs of that distance) its float32 camera-relative triangles still
#: have distinct corners; a smaller object collapses to a point or a line.
MIN_OBJECT_SHARE = 2.0**-20
#: Narrowest and widest fov_y, degrees. At 0.1 degrees the rays of neighbouring pixels in
#: the tallest image (16384 rows) still differ by about 2 float32 ULPs; at 179.9 degrees
#: tan(fov_y / 2) is about 1146, far from overflowing the projection.
MIN_FOV_Y = 0.1
MAX_FOV_Y = 179.9
#: Most pixels in one frame. The reference holds about 200 bytes per pixel while it
#: traces (float64 positions, normals and directions, per-light visibility, occluder
#: distances) and a technique's float32 targets several more: 2^24 pixels (4096 x 4096)
#: keep one frame near 4 GB; larger frames would not fit in a CI runner's memory.
MAX_PIXELS = 2**24
#: Most triangles in one scene, all objects together. A 4096 x 4096 uv_sphere (33.5 M
#: triangles) reached 10.4 GB, over 300 bytes a triangle, before it was killed (issue 12);
#: 2^21 = 2,097,152 triangles keep a scene's geometry and its shadow-volume and Embree
#: copies under about 1 GB per process.
MAX_TRIANGLES = 2**21
#: Largest mesh file, bytes: an OBJ of MAX_TRIANGLES triangles is about 80 MB of text.
MAX_MESH_FILE_BYTES = 128 * 2**20
#: Most bytes in a glTF mesh file's buffers, all together (and in its bufferViews, and its
#: accessors decoded): MAX_TRIANGLES triangles with a position, a normal and a texture
#: coordinate (32 bytes) at each of their 3 * MAX_TRIANGLES unshared corners, and 32-bit
#: indices, are 226 MB.
MAX_GLTF_BUFFER_BYTES = 256 * 2**20
#: Largest scene file, bytes: hand-written scenes are a few kilobytes; 16 MiB holds
#: thousands of objects and parses in a few seconds.
MAX_SCENE_FILE_BYTES = 16 * 2**20
#: Most lights in a scene: each is one reference pass and one case per technique.
MAX_LIGHTS = 64
#: Most objects in a scene: each is its own mesh, buffers and draw ranges.
MAX_OBJECTS = 4096
#: Largest scoring.edge_tolerance_px: twice the longest image side, wider than the
#: diagonal of any accepted image, so a larger tolerance could mean nothing more.
MAX_EDGE_TOLERANCE_PX = 2.0 * 16384
#: Most area-light reference samples per pixel (reference.samples, --reference-samples):
#: 16 times the default cap of 4096; at 2^16 a 640 x 480 frame is already 2e10 rays.
MAX_REFERENCE_SAMPLES = 2**16
#: Most mirror rays per mirror pixel (reference.mirror_bounces).
MAX_MIRROR_BOUNCES = 64
#: Longest scene name: it names the folders of a run's case artefacts (cases/<name>/...),
#: and 100 characters leave room for the rest of a path under the 255-byte name limit.
MAX_NAME_LENGTH = 100


def robust_norm(v: np.ndarray) -> float:
    """Euclidean length of ``v`` without overflow or underflow in the squares."""
    import numpy as np

    scale = float(np.max(np.abs(v)))
    if scale == 0.0 or not np.isfinite(scale):
        return scale
    return scale * float(np.linalg.norm(v / scale))


def placed_object_problem(vertices: np.ndarray, eye: np.ndarray) -> str | None:
    """Why an object placed in the world cannot be traced and drawn, or None when it can.

    Parameters
    ----------
    vertices : (N, 3) float64
        World-space vertex positions.
    eye : (3,) float64
        Camera position: geometry is rebased around it before float32.
    """
    import numpy as np

    with np.errstate(over="ignore", invalid="ignore"):
        largest = float(np.max(np.abs(vertices))) if len(vertices) else 0.0
    if not np.isfinite(largest) or largest > MAX_COORDINATE:
        return (
            f"places a vertex at magnitude {largest:g}; every world coordinate must be "
            f"within [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] scene units"
        )
    extent = robust_norm(vertices.max(axis=0) - vertices.min(axis=0))
    distance = float(np.max(np.linalg.norm(vertices - eye, axis=1)))
    if extent < MIN_LENGTH or extent < MIN_OBJECT_SHARE * distance:
        return (
            f"makes the object {extent:g} units across at {distance:g} units from the "
            f"camera; it must span at least {MIN_LENGTH:g} units and 2^-20 of its "
            "camera distance, else its float32 triangles collapse"
        )
    return None


def require_scored_pixels(scene, hit: np.ndarray, receives: list) -> None:
    """Refuse a scene in which no pixel can be scored: a result of it would be all NaN.

    Called once a scene's reference frame is traced, before any technique runs.

    Parameters
    ----------
    scene : Scene
    hit : (H, W) bool
        Pixels whose primary ray hits the geometry.
    receives : list of (H, W) bool or None
        Per light, the pixels it reaches (None: the scene does not simulate that light's
        shadows, so it adds no scored pixel).

    Raises
    ------
    SceneError
        Every primary ray misses, or no light reaches any pixel the camera sees.
    """
    import numpy as np

    where = scene.source_path or scene.name
    if not np.any(hit):
        raise SceneError(
            where,
            "camera",
            f"every one of the {hit.size} primary rays misses "
            "the geometry, so no pixel can be scored; point camera.target at the "
            "objects (and check camera.far and any --translate / --scale)",
        )
    reached = [r for r in receives if r is not None]
    if reached and not any(np.any(hit & r) for r in reached):
        raise SceneError(
            where,
            "lights",
            f"no light reaches any of the {int(hit.sum())} "
            "pixels the camera sees, so no pixel can be scored; aim the lights "
            "at what the camera sees",
        )


# --------------------------------------------------------------------------- memory

#: Bytes a reference frame holds per pixel, whatever its lights: primitive id (4), hit
#: position (24, float64), normal (12), plus the run's working copies while it is traced
#: and scored (measured: 53 bytes a pixel for one light at 1920x1080, docs/reference.md).
FRAME_BYTES_PER_PIXEL = 53
#: ... and per pixel and light: visibility (4), receives (1), occluder distance (4) and
#: primitive (4), with a technique's images of the same size beside them when it is scored.
LIGHT_BYTES_PER_PIXEL = 13 + 12
#: Share of the machine's physical memory one scene's frame may need: the rest is the
#: interpreter, the GL driver, the techniques' targets and another process's room.
MEMORY_SHARE = 0.5


def physical_memory_bytes() -> int | None:
    """This machine's physical memory, or None where the system does not say."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def frame_bytes(scene) -> int:
    """About how many bytes a run needs to hold and score ``scene``'s reference frame."""
    pixels = scene.camera.width * scene.camera.height
    return pixels * (FRAME_BYTES_PER_PIXEL + LIGHT_BYTES_PER_PIXEL * len(scene.lights))


def require_memory(scene, available: int | None = None) -> None:
    """Refuse a scene whose frame would not fit the machine's memory with room to spare,
    whatever the individual bounds allow (64 lights at 4096x4096 need about 15 GB).

    Raises
    ------
    SceneError
        Naming the product that is too large and what would fit.
    """
    available = physical_memory_bytes() if available is None else available
    if available is None:
        return
    need, budget = frame_bytes(scene), int(MEMORY_SHARE * available)
    if need <= budget:
        return
    w, h, n = scene.camera.width, scene.camera.height, len(scene.lights)
    raise SceneError(
        str(scene.source_path or scene.name),
        "camera.resolution",
        f"{w}x{h} pixels x {n} light(s) need about {need / 2**30:.1f} GB for the "
        f"reference frame, more than the {budget / 2**30:.1f} GB ({MEMORY_SHARE:.0%} of this "
        f"machine's {available / 2**30:.1f} GB) a run may use; lower the resolution or "
        "split the lights over several scenes",
    )
