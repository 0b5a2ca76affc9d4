"""Stencil shadow volumes shared by ``shadow_volume`` and ``planar_reflection``.

The geometry (:func:`build_volumes`: sides on silhouette edges or per triangle, light and
dark caps for z-fail, extruded a finite distance or to infinity, clipped on the CPU where
llvmpipe would mishandle an edge at infinity), the infinite-far projection they are drawn
with, the two-sided stencil operations of z-pass and z-fail counting, and the GPU passes
that count volumes into a stencil and light the surfaces where the count is zero. Each pass
sets the GL state it needs and restores the stencil and depth function it changed.

Volumes are built on the CPU in float64, camera-relative, per scene object, from the
caster's edge-face adjacency (:mod:`raster.mesh_topology`), then uploaded as float32
homogeneous points.

Open and non-manifold casters
-----------------------------
The classic volume (light-facing faces as the light cap, silhouette edges as sides) is
closed only when the caster is a closed, consistently wound 2-manifold. Any other caster
is treated as a *two-sided* triangle set: every triangle not edge-on to the light is
turned to face the light (its winding is ignored) and is its own closed prism. With
``silhouette=false`` those prisms are drawn as they are; with ``silhouette=true`` only the
sides whose coincident, opposite copies do not cancel are drawn (net directed edge
multiplicity): open edges become silhouette edges of their one face, and a non-manifold
edge gets as many sides as its faces leave uncancelled. The stencil then holds the number
of triangles between each point and the light, which is the ray-traced definition of
shadow for any triangle soup. The strategy chosen is recorded per object.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import moderngl
import numpy as np

from . import gl_raw
from .mesh_topology import edge_topology, face_normals, silhouette_edges, weld_vertices

#: Infinite-far projection: a point at infinity gets NDC depth 1 - epsilon rather than 1,
#: so float32 rounding of its clip-space z cannot push it past the far clip plane (Everitt
#: and Kilgard, "Practical and Robust Stenciled Shadow Volumes", 2002). 2^-22 is four
#: float32 ULPs of 1.0 below it: the smallest margin that survives the matrix product's
#: rounding with room to spare, and it moves finite depths by no more than that.
INFINITE_FAR_EPSILON = 2.0**-22

#: Side planes of the CPU clip applied to volume triangles with an edge at infinity
#: (:func:`clip_infinite_triangles`), as a share outside the viewport: any margin above
#: float rounding keeps the clipped edges off screen; 1 % is far above it.
FRUSTUM_CLIP_MARGIN = 0.01

#: Stencil operations (stencil fail, depth fail, depth pass) per method, front and back.
STENCIL_OPERATIONS = {
    "zpass": {"front": ("keep", "keep", "incr_wrap"), "back": ("keep", "keep", "decr_wrap")},
    "zfail": {"front": ("keep", "decr_wrap", "keep"), "back": ("keep", "incr_wrap", "keep")},
}


@dataclass(eq=False)
class ShadowVolumes:
    """Shadow-volume polygons of every caster for one light.

    Attributes
    ----------
    vertices : (K, 3, 4) float32
        Triangles to draw into the stencil, camera-relative homogeneous points (w = 0 at
        infinity), each wound counter-clockwise seen from outside its volume.
    volume_quads : int
        Side quads (one per extruded edge; a single triangle each for a directional light
        extruded to infinity, whose far edge is one point).
    cap_triangles : int
        Light-cap plus dark-cap triangles.
    objects : list of dict
        Per caster object: ``name``, ``closed``, ``open_edges``, ``non_manifold_edges``,
        ``inconsistent_winding_edges``, ``strategy``, ``volume_quads``, ``cap_triangles``.
    """

    vertices: np.ndarray
    volume_quads: int
    cap_triangles: int
    objects: list = field(default_factory=list)


def infinite_projection(camera, epsilon: float = INFINITE_FAR_EPSILON) -> np.ndarray:
    """The camera's perspective matrix with its far plane moved to infinity.

    Returns
    -------
    projection : (4, 4) float64
        Maps eye-space ``(x, y, z, w)`` to clip space; a direction ``(x, y, z, 0)`` in front
        of the eye lands at depth ``1 - epsilon / 2`` (window space), inside the clip volume.
    """
    m = camera.projection_matrix()
    m[2, 2] = epsilon - 1.0
    m[2, 3] = (epsilon - 2.0) * camera.near
    return m


def clip_infinite_triangles(triangles: np.ndarray, view_proj: np.ndarray) -> np.ndarray:
    """Clip volume triangles that have an edge at infinity to the view frustum's sides.

    An edge between two points at infinity (``w = 0``) that passes behind the eye meets
    GL's near plane at clip-space ``w = 0`` exactly: a point at infinity of the image plane,
    which the software rasterizer (llvmpipe) mishandles, dropping part of the triangle.
    Clipping such triangles first against the four side planes of the frustum (widened by
    ``FRUSTUM_CLIP_MARGIN``) leaves only vertices with clip ``w > 0``, so GL never has to
    clip them at the near plane. Triangles with at most one point at infinity, which GL
    clips correctly, and every finite triangle (light caps, which must keep the surface's
    exact vertices) are left as they are.

    Parameters
    ----------
    triangles : (K, 3, 4) float64
        Homogeneous camera-relative volume triangles.
    view_proj : (4, 4) float64
        The infinite-far view-projection they are drawn with.

    Returns
    -------
    triangles : (K', 3, 4) float64
        The same surface inside the widened frustum, winding kept.
    """
    clip = triangles @ view_proj.T
    infinite = np.count_nonzero(triangles[:, :, 3] == 0.0, axis=1) >= 2
    crossing = infinite & (clip[:, :, 3].min(axis=1) <= 0.0)
    if not crossing.any():
        return triangles
    inverse = np.linalg.inv(view_proj)
    polygons, counts = clip[crossing], np.full(int(crossing.sum()), 3)
    widen = 1.0 + FRUSTUM_CLIP_MARGIN
    for axis in (0, 1):
        for side in (1.0, -1.0):
            plane = np.zeros(4)
            plane[axis], plane[3] = -side, widen  # inside: widen * w - side * x >= 0
            polygons, counts = _clip_polygons(polygons, counts, plane)
    fan = np.arange(1, polygons.shape[1] - 1)
    used = fan[None, :] < (counts[:, None] - 1)
    rows, cols = np.nonzero(used)
    pieces = np.stack(
        [polygons[rows, 0], polygons[rows, cols + 1], polygons[rows, cols + 2]], axis=1
    )
    return np.concatenate([triangles[~crossing], pieces @ inverse.T])


def _clip_polygons(polygons: np.ndarray, counts: np.ndarray, plane: np.ndarray):
    """One Sutherland-Hodgman step: convex polygons ``(N, M, 4)`` with ``counts`` (N,)
    vertices each, clipped to ``plane . v >= 0``; returns ``(N, M + 1, 4)`` and counts."""
    n, m = polygons.shape[:2]
    index = np.arange(m)
    valid = index[None, :] < counts[:, None]
    following = np.where(index[None, :] + 1 < counts[:, None], index[None, :] + 1, 0)
    p = polygons
    q = np.take_along_axis(polygons, following[:, :, None], axis=1)
    dp, dq = p @ plane, q @ plane
    keep = valid & (dp >= 0)
    cross = valid & ((dp >= 0) != (dq >= 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, dp / (dp - dq), 0.0)
    candidates = np.stack([p, p + t[:, :, None] * (q - p)], axis=2).reshape(n, 2 * m, 4)
    chosen = np.stack([keep, cross], axis=2).reshape(n, 2 * m)
    order = np.argsort(~chosen, axis=1, kind="stable")[:, : m + 1]
    return np.take_along_axis(candidates, order[:, :, None], axis=1), chosen.sum(axis=1)


def _light_frame(light, origin: np.ndarray):
    """``(direction, position)``, camera-relative float64: one of them is None."""
    if light.type == "directional":
        return np.asarray(light.direction, np.float64), None
    return None, np.asarray(light.position, np.float64) - origin


def extrude(points: np.ndarray, direction, position, distance: float | None) -> np.ndarray:
    """Points pushed away from the light.

    Parameters
    ----------
    points : (N, 3) float64
        Camera-relative caster vertices.
    direction : (3,) float64 or None
        Directional light: the unit direction the light travels.
    position : (3,) float64 or None
        Point or spot light: its camera-relative position.
    distance : float or None
        Extrusion length in scene units; None extrudes to infinity.

    Returns
    -------
    extruded : (N, 4) float64
        Homogeneous points: ``(d, 0)`` at infinity, else ``(p + distance * d, 1)`` with
        ``d`` the unit direction away from the light.
    """
    if direction is not None:
        away = np.broadcast_to(direction, points.shape)
    else:
        away = points - position
    if distance is None:
        return np.concatenate([away, np.zeros((len(points), 1))], axis=1)
    length = np.linalg.norm(away, axis=1, keepdims=True)
    unit_away = np.divide(away, length, out=np.zeros_like(away), where=length > 0)
    return np.concatenate([points + distance * unit_away, np.ones((len(points), 1))], axis=1)


def build_volumes(
    soup,
    scene,
    light,
    method: str,
    silhouette: bool,
    distance: float | None,
    view_proj: np.ndarray | None = None,
) -> ShadowVolumes:
    """Shadow-volume triangles of every shadow-casting object of ``scene`` for ``light``.

    Parameters
    ----------
    soup : TriangleSoup
        The scene's camera-relative soup (the same float32 vertices the passes draw).
    method : ``"zpass"`` or ``"zfail"``
        zfail adds light and dark caps; zpass draws the sides only.
    silhouette : bool
        True: sides on silhouette edges only; False: three per oriented triangle.
    distance : float or None
        Extrusion length; None extrudes to infinity (w = 0).
    view_proj : (4, 4) float64 or None
        With ``distance=None``: the projection the volumes are drawn with, to clip the
        triangles with an edge at infinity (:func:`clip_infinite_triangles`).
    """
    direction, position = _light_frame(light, soup.origin)
    chunks, objects = [], []
    quads = caps = 0
    for k, obj in enumerate(scene.objects):
        if not obj.casts_shadows:
            continue
        tri = soup.triangles[soup.object_index == k].astype(np.float64)
        if not len(tri):
            continue
        tris, info = _object_volume(tri, direction, position, method, silhouette, distance)
        info["name"] = obj.name
        objects.append(info)
        chunks.append(tris)
        quads += info["volume_quads"]
        caps += info["cap_triangles"]
    vertices = np.concatenate(chunks) if chunks else np.zeros((0, 3, 4))
    if distance is None and view_proj is not None:
        vertices = clip_infinite_triangles(vertices, view_proj)
    vertices = vertices.astype(np.float32)
    return ShadowVolumes(vertices=vertices, volume_quads=quads, cap_triangles=caps, objects=objects)


def _object_volume(tri, direction, position, method, silhouette, distance):
    """Volume triangles ``(K, 3, 4)`` float64 and the diagnostics of one caster object."""
    points, faces = weld_vertices(tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3))
    proper = (
        (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    )
    faces = faces[proper]  # welding can collapse a sliver; it has no area to shadow with
    topology = edge_topology(faces)
    corners = points[faces]
    to_light = -direction if direction is not None else position - corners.mean(axis=1)
    to_light = np.broadcast_to(to_light, (len(faces), 3))
    facing = np.einsum("ij,ij->i", face_normals(corners), to_light)  # N . L, winding normal
    if topology.consistently_wound:
        kind = "closed"
        orientation = (facing > 0).astype(np.int64)
    else:
        # Two-sided: each triangle turned to face the light, its own closed prism.
        kind = "two_sided"
        orientation = np.sign(facing).astype(np.int64)
    oriented = faces[orientation != 0]
    flip = orientation[orientation != 0] < 0
    oriented[flip] = oriented[flip][:, [0, 2, 1]]
    if silhouette:
        edges = silhouette_edges(topology, orientation)
        strategy = f"{kind}_silhouette_edges"
    else:
        edges = np.concatenate([oriented[:, [0, 1]], oriented[:, [1, 2]], oriented[:, [2, 0]]])
        strategy = f"{kind}_per_triangle"

    near = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    far = extrude(points, direction, position, distance)
    apex_only = direction is not None and distance is None  # all far points: one at infinity
    a, b = edges[:, 0], edges[:, 1]
    # Side quad of edge a -> b (wound as in its light-facing face): outward means
    # counter-clockwise seen from outside the volume: (b, a, a') and (b, a', b').
    sides = [np.stack([near[b], near[a], far[a]], axis=1)]
    if not apex_only:
        sides.append(np.stack([near[b], far[a], far[b]], axis=1))
    parts = sides
    cap_count = 0
    if method == "zfail":
        parts = parts + [near[oriented]]  # light cap: faces the light, outward
        cap_count += len(oriented)
        if not apex_only:  # a directional light's dark cap is one point: no area
            parts.append(far[oriented[:, [0, 2, 1]]])
            cap_count += len(oriented)
    info = {
        "closed": topology.closed,
        "open_edges": topology.open_edges,
        "non_manifold_edges": topology.non_manifold_edges,
        "inconsistent_winding_edges": topology.inconsistent_edges,
        "strategy": strategy,
        "volume_quads": int(len(edges)),
        "cap_triangles": cap_count,
        "light_facing_triangles": int(np.count_nonzero(orientation)),
    }
    return np.concatenate(parts), info


# --- On the GPU ---------------------------------------------------------------------------


def depth_stencil_texture(ctx, size: tuple[int, int]):
    """A moderngl depth texture of ``size`` (width, height) with DEPTH24_STENCIL8 storage."""
    texture = ctx.depth_texture(size)
    gl_raw.respecify_depth24_stencil8(texture)
    return texture


class VolumeFramebuffers:
    """The three framebuffers of the shadow-volume passes over one DEPTH24_STENCIL8 texture.

    Each has its own depth-write mask (moderngl applies a framebuffer's masks at ``use()``):
    ``depth_fbo`` (``colour``, writes depth) for the depth pass, ``volume_fbo`` (no colour,
    no depth writes) for counting volumes, ``light_fbo`` (``colour``, no depth writes) for
    the lighting pass.

    Parameters
    ----------
    colour : list of moderngl.Texture
        The surface program's outputs (primitive ID, visibility).
    depth_stencil : moderngl.Texture
        From :func:`depth_stencil_texture`; not released here.
    """

    def __init__(self, ctx, colour, depth_stencil):
        self.depth_fbo = ctx.framebuffer(colour, depth_stencil)
        self.volume_fbo = ctx.framebuffer(depth_attachment=depth_stencil)
        self.light_fbo = ctx.framebuffer(colour, depth_stencil)
        for fbo in self.framebuffers:
            gl_raw.attach_depth_stencil(fbo, depth_stencil)
        self.volume_fbo.depth_mask = False
        self.light_fbo.depth_mask = False

    @property
    def framebuffers(self) -> tuple:
        return (self.depth_fbo, self.volume_fbo, self.light_fbo)

    def release(self):
        for fbo in self.framebuffers:
            fbo.release()


class VolumeMesh:
    """One view's :class:`ShadowVolumes` uploaded for ``program`` (the ``shadow_volume``
    shader): a vertex buffer and its vertex array, none for an empty set. Release after use.
    """

    def __init__(self, ctx, program, volumes: ShadowVolumes):
        self.volumes = volumes
        self.vertex_count = 3 * len(volumes.vertices)
        self.buffer = self.vao = None
        if self.vertex_count:
            self.buffer = ctx.buffer(np.ascontiguousarray(volumes.vertices).tobytes())
            self.vao = ctx.vertex_array(program, [(self.buffer, "4f", "in_position")])

    def draw(self) -> None:
        if self.vao is not None:
            self.vao.render(moderngl.TRIANGLES, vertices=self.vertex_count)

    def release(self) -> None:
        if self.vao is not None:
            self.vao.release()
            self.buffer.release()
            self.buffer = self.vao = None


def count_volumes(
    ctx, draw, method: str, mask_bit: int | None = None, count_bits: int = gl_raw.STENCIL_ALL_BITS
) -> None:
    """The stencil pass: ``draw()`` (volume polygons) counted into the bound framebuffer's
    stencil with ``method``'s two-sided operations, depth test on, both faces drawn.

    Parameters
    ----------
    method : ``"zpass"`` or ``"zfail"``
    mask_bit : int or None
        Count only where this stencil bit is set (a mirror's mask), in ``count_bits``.
    count_bits : int
        Stencil bits the counts may change (they wrap within them).
    """
    ops = STENCIL_OPERATIONS[method]
    ctx.enable(moderngl.DEPTH_TEST)
    ctx.disable(moderngl.CULL_FACE)  # both faces count, with opposite signs
    if mask_bit is None:
        gl_raw.enable_stencil(
            "always", 0, write_mask=count_bits, front=ops["front"], back=ops["back"]
        )
    else:
        gl_raw.enable_stencil(
            "equal",
            mask_bit,
            write_mask=count_bits,
            front=ops["front"],
            back=ops["back"],
            read_mask=mask_bit,
        )
    try:
        draw()
    finally:
        gl_raw.disable_stencil()


def light_unshadowed(
    ctx, program, draw, stencil_ref: int = 0, read_mask: int = gl_raw.STENCIL_ALL_BITS
) -> None:
    """The lighting pass: ``draw()`` the depth pass's surfaces again with ``program``'s
    ``lighting`` on, depth test ``<=`` (their own fragments), where the stencil
    (``& read_mask``) equals ``stencil_ref``: unshadowed. Restores the depth function,
    the stencil and ``lighting = false``.
    """
    ctx.enable(moderngl.DEPTH_TEST)
    ctx.depth_func = "<="
    gl_raw.enable_stencil("equal", stencil_ref, write_mask=0, read_mask=read_mask)
    program["lighting"].value = True
    try:
        draw()
    finally:
        program["lighting"].value = False
        gl_raw.disable_stencil()
        ctx.depth_func = "<"
