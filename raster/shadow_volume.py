"""The ``shadow_volume`` technique (Crow 1977; Heidmann 1991; Everitt and Kilgard 2002).

Four passes per light:

1. **depth**: the scene into depth, primitive ID and an ambient visibility of 0;
2. **stencil**: every caster's shadow volume, depth writes off, two-sided stencil with
   wrapping counts. ``zpass`` counts from the eye (front faces +1, back faces -1 where the
   volume passes the depth test); ``zfail`` (Carmack's reverse) counts from infinity (back
   faces +1, front faces -1 where it fails), which needs the volume closed by a light cap
   (the caster's light-facing triangles) and a dark cap (those triangles extruded);
3. **lighting**: the scene again with the same program and depth test ``<=``, stencil test
   ``== 0``: visibility 1 there for surfaces facing the light and inside a spot's cone;
4. read-back of visibility and primitive ID (row 0 on top).

Volumes are built on the CPU in float64, camera-relative, per scene object, from the
caster's edge-face adjacency (:mod:`raster.mesh_topology`), then uploaded as float32
homogeneous points. ``far`` picks how a volume ends: ``infinite`` extrudes to points at
infinity (``w = 0``) with an infinite-far-plane projection, used by the depth pass too so
depths match; ``clamp`` extrudes a finite distance far past the far plane and enables GL
depth clamping; ``finite`` extrudes a finite distance with the ordinary projection.
Infinite volume triangles with an edge at infinity that passes behind the eye are clipped
to the frustum's sides on the CPU first (:func:`clip_infinite_triangles`: llvmpipe drops
part of such triangles when it clips them at the near plane itself).

The fill (``stencil_fill_fragments``) counts every fragment the volumes rasterise, from a
samples-passed query with the depth test off: each one costs a stencil read-modify-write
whichever way its depth test goes. ``stencil_depth_passed_fragments`` counts those passing.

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

import time
from dataclasses import dataclass, field

import moderngl
import numpy as np

from . import gl_raw
from .gpu_scene import LIGHT_TYPE_CODES, gl_matrix, set_light_uniforms, timed
from .mesh_topology import edge_topology, face_normals, silhouette_edges, weld_vertices
from .technique import Param, Technique, TechniqueError, TechniqueResult


#: Infinite-far projection: a point at infinity gets NDC depth 1 - epsilon rather than 1,
#: so float32 rounding of its clip-space z cannot push it past the far clip plane (Everitt
#: and Kilgard, "Practical and Robust Stenciled Shadow Volumes", 2002). 2^-22 is four
#: float32 ULPs of 1.0 below it: the smallest margin that survives the matrix product's
#: rounding with room to spare, and it moves finite depths by no more than that.
INFINITE_FAR_EPSILON = 2.0 ** -22
#: far=finite: extrusion length in scene diagonals. Every receiver lies within one
#: diagonal of every caster vertex, so 2 reaches past all of them with margin for a point
#: light's dark cap, which is planar between its extruded vertices and so dips a little
#: nearer than the extrusion length at its centre.
FINITE_EXTRUSION_DIAGONALS = 2.0
#: far=clamp: extrusion length in camera far distances. A caster in the view is at most
#: ``far`` from the eye, so extruding by 2 ``far`` puts the dark cap beyond the far plane
#: wherever it is in view: depth clamping holds it at depth 1 instead of clipping it away.
CLAMP_EXTRUSION_FAR_MULTIPLE = 2.0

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
    pieces = np.stack([polygons[rows, 0], polygons[rows, cols + 1], polygons[rows, cols + 2]],
                      axis=1)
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
    order = np.argsort(~chosen, axis=1, kind="stable")[:, :m + 1]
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


def build_volumes(soup, scene, light, method: str, silhouette: bool,
                  distance: float | None, view_proj: np.ndarray | None = None) -> ShadowVolumes:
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
    return ShadowVolumes(vertices=vertices, volume_quads=quads, cap_triangles=caps,
                         objects=objects)


def _object_volume(tri, direction, position, method, silhouette, distance):
    """Volume triangles ``(K, 3, 4)`` float64 and the diagnostics of one caster object."""
    points, faces = weld_vertices(tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3))
    proper = ((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
              & (faces[:, 2] != faces[:, 0]))
    faces = faces[proper]  # welding can collapse a sliver; it has no area to shadow with
    topology = edge_topology(faces)
    corners = points[faces]
    to_light = (-direction if direction is not None else position - corners.mean(axis=1))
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
    info = {"closed": topology.closed, "open_edges": topology.open_edges,
            "non_manifold_edges": topology.non_manifold_edges,
            "inconsistent_winding_edges": topology.inconsistent_edges,
            "strategy": strategy, "volume_quads": int(len(edges)), "cap_triangles": cap_count,
            "light_facing_triangles": int(np.count_nonzero(orientation))}
    return np.concatenate(parts), info


def stencil_target(ctx, gpu_scene) -> "_StencilTarget":
    """The camera-sized depth-stencil target of ``gpu_scene`` (made once, kept alive)."""
    cam = gpu_scene.scene.camera
    return gpu_scene.target(("shadow_volume", cam.width, cam.height),
                            lambda: _StencilTarget(ctx, cam.width, cam.height))


class _StencilTarget:
    """Primitive ID and visibility colour targets sharing one DEPTH24_STENCIL8 texture.

    Three framebuffers over the same attachments, each with its own depth-write mask
    (moderngl applies a framebuffer's masks at ``use()``): ``depth_fbo`` writes depth,
    ``volume_fbo`` has no colour and leaves depth alone, ``light_fbo`` leaves depth alone.
    """

    def __init__(self, ctx, width: int, height: int):
        self.size = (width, height)
        self.primitive = ctx.texture(self.size, 1, dtype="u4")
        self.visibility = ctx.texture(self.size, 1, dtype="f4")
        self.depth_stencil = ctx.depth_texture(self.size)
        gl_raw.respecify_depth24_stencil8(self.depth_stencil)
        colour = [self.primitive, self.visibility]
        self.depth_fbo = ctx.framebuffer(colour, self.depth_stencil)
        self.volume_fbo = ctx.framebuffer(depth_attachment=self.depth_stencil)
        self.light_fbo = ctx.framebuffer(colour, self.depth_stencil)
        for fbo in (self.depth_fbo, self.volume_fbo, self.light_fbo):
            gl_raw.attach_depth_stencil(fbo, self.depth_stencil)
        self.volume_fbo.depth_mask = False
        self.light_fbo.depth_mask = False

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """``(primitive_id, visibility)``, (H, W) each, row 0 on top; ID -1 where empty."""
        w, h = self.size

        def grab(texture, dtype):
            return np.frombuffer(texture.read(), dtype=dtype).reshape(h, w)[::-1]

        prim = grab(self.primitive, np.uint32).astype(np.int64) - 1
        return prim.astype(np.int32), grab(self.visibility, np.float32).copy()

    def read_stencil(self) -> np.ndarray:
        """The stencil counts, (H, W) uint8, row 0 on top (for tests and debugging)."""
        return gl_raw.read_stencil(self.volume_fbo, self.size)

    def release(self):
        for obj in (self.depth_fbo, self.volume_fbo, self.light_fbo, self.primitive,
                    self.visibility, self.depth_stencil):
            obj.release()


class ShadowVolume(Technique):
    name = "shadow_volume"
    effects = ("hard_shadows",)
    summary = ("Stencil shadow volumes: z-pass or z-fail counting, silhouette or "
               "per-triangle volumes, extruded to infinity, depth-clamped or finite")
    params = (
        Param("method", str, "zfail", "stencil counting: zpass (from the eye) or zfail "
              "(Carmack's reverse, from infinity; capped volumes)", choices=("zpass", "zfail")),
        Param("silhouette", bool, True, "true: sides on silhouette edges; false: three "
              "quads per light-facing triangle"),
        Param("far", str, "infinite", "volume end: infinite (w = 0, infinite far plane), "
              "clamp (depth clamp, finite extrusion past the far plane), finite",
              choices=("infinite", "clamp", "finite")),
    )

    def render(self, ctx, gpu_scene, light_index: int, params: dict,
               repetitions: int) -> TechniqueResult:
        scene = gpu_scene.scene
        light = scene.lights[light_index]
        if light.type not in LIGHT_TYPE_CODES:
            raise TechniqueError(f"technique shadow_volume: light {light_index} is an "
                                 f"{light.type} light; shadow volumes need directional, spot "
                                 "or point lights")
        method, far_mode = params["method"], params["far"]
        cam = scene.camera
        if far_mode == "infinite":
            view_proj, distance = infinite_projection(cam) @ cam.view_matrix(), None
        else:
            view_proj = gpu_scene.view_proj
            distance = FINITE_EXTRUSION_DIAGONALS * scene.diagonal
            if far_mode == "clamp":
                distance = max(distance, CLAMP_EXTRUSION_FAR_MULTIPLE * cam.far)

        start = time.perf_counter()
        volumes = build_volumes(gpu_scene.soup, scene, light, method, params["silhouette"],
                                distance, view_proj)
        build_ms = (time.perf_counter() - start) * 1e3

        target = stencil_target(ctx, gpu_scene)
        surface_prog = gpu_scene.program("shadow_volume_surface")
        volume_prog = gpu_scene.program("shadow_volume")
        set_light_uniforms(surface_prog, gpu_scene, light)
        surface_prog["view_proj"].write(gl_matrix(view_proj))
        volume_prog["view_proj"].write(gl_matrix(view_proj))
        surface_vao = gpu_scene.vao(surface_prog)
        volume_count = 3 * len(volumes.vertices)
        volume_buffer = volume_vao = None
        if volume_count:
            volume_buffer = ctx.buffer(np.ascontiguousarray(volumes.vertices).tobytes())
            volume_vao = ctx.vertex_array(volume_prog, [(volume_buffer, "4f", "in_position")])
        ops = STENCIL_OPERATIONS[method]

        def depth_clamped(draw):
            """Run ``draw`` with GL_DEPTH_CLAMP on for far=clamp. Every pass that draws
            surfaces or caps must clip alike: with clamping only around the volumes, a
            near-clipped surface and its unclipped light cap rasterise to depths that
            differ in the last bits, and the z-fail count flickers (streaks)."""
            if far_mode != "clamp":
                return draw()
            ctx.depth_clamp_range = (0.0, 1.0)
            try:
                return draw()
            finally:
                ctx.depth_clamp_range = None

        def draw_volumes():
            if volume_vao is not None:
                depth_clamped(lambda: volume_vao.render(moderngl.TRIANGLES, vertices=volume_count))

        def draw_surfaces():
            depth_clamped(lambda: surface_vao.render(moderngl.TRIANGLES))

        def depth_pass():
            target.depth_fbo.use()
            target.depth_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE)
            surface_prog["lighting"].value = False
            draw_surfaces()

        def stencil_pass():
            target.volume_fbo.use()
            gl_raw.clear_stencil(0)
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE)  # both faces count, with opposite signs
            gl_raw.enable_stencil("always", 0, front=ops["front"], back=ops["back"])
            try:
                draw_volumes()
            finally:
                gl_raw.disable_stencil()

        def lighting_pass():
            target.light_fbo.use()
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.depth_func = "<="  # the depth pass's own fragments, again
            gl_raw.enable_stencil("equal", 0, write_mask=0)
            try:
                surface_prog["lighting"].value = True
                draw_surfaces()
            finally:
                gl_raw.disable_stencil()
                ctx.depth_func = "<"

        def technique():
            depth_pass()
            stencil_pass()
            lighting_pass()

        try:
            depth_time = timed(ctx, depth_pass, repetitions)
            stencil_time = timed(ctx, stencil_pass, repetitions)
            lighting_time = timed(ctx, lighting_pass, repetitions)
            fill, depth_passed = self._count_fill(ctx, target, draw_volumes, stencil_pass)
            total = timed(ctx, technique, repetitions)
            primitive, visibility = target.read()
        finally:
            if volume_vao is not None:
                volume_vao.release()
                volume_buffer.release()
        total.update(depth_pass_gpu_ms=depth_time["technique_gpu_ms"],
                     stencil_pass_gpu_ms=stencil_time["technique_gpu_ms"],
                     lighting_pass_gpu_ms=lighting_time["technique_gpu_ms"],
                     volume_build_cpu_ms=build_ms)
        objects = volumes.objects
        strategies = sorted({o["strategy"] for o in objects})
        diagnostics = {
            "method": method, "silhouette": params["silhouette"], "far": far_mode,
            "projection": "infinite_far" if far_mode == "infinite" else "standard",
            "extrusion_distance": distance,
            "closed": all(o["closed"] for o in objects),
            "open_edges": sum(o["open_edges"] for o in objects),
            "non_manifold_edges": sum(o["non_manifold_edges"] for o in objects),
            "inconsistent_winding_edges": sum(o["inconsistent_winding_edges"] for o in objects),
            "strategy": strategies[0] if len(strategies) == 1 else
                        ("mixed: " + ", ".join(strategies) if strategies else "no casters"),
            "volume_quads": volumes.volume_quads,
            "cap_triangles": volumes.cap_triangles,
            "volume_triangles": len(volumes.vertices),
            "stencil_fill_fragments": fill,
            "stencil_depth_passed_fragments": depth_passed,
            "objects": objects,
        }
        return TechniqueResult(visibility=visibility, primitive_id=primitive,
                               texel_footprint_px=None, timing=total, diagnostics=diagnostics)

    @staticmethod
    def _count_fill(ctx, target, draw_volumes, stencil_pass) -> tuple[int, int]:
        """Fragments the volumes rasterise (all of them: each costs a stencil update
        whether or not it passes the depth test), and those passing the depth test."""
        query = ctx.query(samples=True)
        target.volume_fbo.use()
        ctx.disable(moderngl.DEPTH_TEST)
        with query:
            draw_volumes()
        fill = int(query.samples)
        ctx.enable(moderngl.DEPTH_TEST)
        with query:
            stencil_pass()
        return fill, int(query.samples)
