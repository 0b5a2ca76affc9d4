"""The ``lightmap`` technique: shadows precomputed into a texture atlas, sampled per frame.

The oldest way of getting shadows in real time: bake each light's visibility once into
textures laid over the surfaces, then look it up at run time. The errors are the
texture's: stair-stepped or blurred edges at low texel density, bleeding across UV seams
and chart borders, texel-centre offsets.

1. **Unwrap** (once per ``texels_per_unit`` and ``padding``): every object's triangles are
   welded into an indexed mesh (equal float32 positions become one vertex, triangle order
   kept) and all objects are packed into one shared atlas by xatlas, ``texels_per_unit``
   texels per scene unit, ``padding`` empty texels between charts. xatlas keeps the
   faces' order, which :func:`unwrap` checks, so a soup triangle's UVs and chart are known.
2. **Texel surface points**: the scene is rasterised in UV space at ``supersample`` times
   the atlas resolution into float targets (camera-relative point, geometric normal,
   triangle), so every texel gets up to ``supersample**2`` surface points.
3. **Bake**: each point's visibility of the light, its normal turned to the side the
   scene's camera sees (one side per surface: the camera is static), by
   - ``bake=raytrace``: the scene's :class:`~shadowproof.raster.technique.VisibilityOracle`
     (the reference's shadow rays: exact for hard lights, ``area_samples`` stratified
     light samples for area lights), or
   - ``bake=shadow_map``: a light depth map (:mod:`raster.light_depth`, the
     ``shadow_map`` technique's default biases, ``map_resolution`` texels), compared on
     the CPU; an area light is then projected from its centre (a hard bake).
   A texel's value is the mean over its covered points; ``dilate`` passes then fill each
   empty texel beside a filled one with the mean of its filled 8-neighbours.
4. **Camera pass** (per frame): the atlas sampled through per-vertex UVs (a second
   vertex buffer) with ``filter`` = ``nearest`` or ``bilinear``.

Timing: ``bake_ms`` is the one-off bake (steps 2-3 and the upload, CPU wall clock);
``unwrap_ms`` the atlas (step 1); ``technique_gpu_ms`` the per-frame camera pass only.
``setup_ms`` is what a bake pays before it starts and a process pays once: the UV pass's
targets and program (a software GL compiles a shader at its first draw) and the first
query of the visibility (numba's import and the reference kernels' load, about a second
in a fresh process, measured). Kept out of ``bake_ms``, it no longer makes a run's first
light map look the dearest (``pareto --time bake_ms``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import moderngl
import numpy as np
from scipy import ndimage

from . import declarations, gl_raw
from .gpu_scene import gl_matrix, timed
from .light_depth import LightDepthMap, point_proxy
from .technique import Technique, TechniqueError, TechniqueResult

#: Bake points (texels x supersample^2) one bake may trace: 2^24, about 600 MB of point,
#: normal and triangle arrays; beyond it a bake takes minutes on a CPU.
MAX_BAKE_POINTS = 1 << 24

#: The ``uv`` buffer's layout: two float32 per vertex.
UV_FORMAT = "2f"


@dataclass(eq=False)
class LightmapAtlas:
    """One scene's triangles unwrapped into one atlas.

    Attributes
    ----------
    size : (width, height)
        Texels.
    uv : (T, 3, 2) float32
        Atlas coordinates in [0, 1] of each soup triangle's corners.
    chart : (T,) int32
        Atlas-wide chart of each soup triangle; -1 for a triangle xatlas left out
        (zero area).
    charts : int
    unwrap_ms : float
        Wall time xatlas took.
    """

    size: tuple[int, int]
    uv: np.ndarray
    chart: np.ndarray
    charts: int
    unwrap_ms: float

    def release(self):  # kept with the GPU scene's targets; nothing on the GPU itself
        pass


def weld(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An indexed mesh of a triangle soup: equal float32 positions become one vertex.

    Parameters
    ----------
    triangles : (T, 3, 3) float32

    Returns
    -------
    vertices : (V, 3) float32
    faces : (T, 3) uint32
        Triangle ``i`` of the soup is face ``i``.
    """
    vertices, inverse = np.unique(triangles.reshape(-1, 3), axis=0, return_inverse=True)
    return vertices.astype(np.float32), inverse.reshape(-1, 3).astype(np.uint32)


def unwrap(soup, texels_per_unit: float, padding: int) -> LightmapAtlas:
    """Pack every object of ``soup`` into one xatlas atlas (see the module docstring).

    Raises
    ------
    TechniqueError
        If xatlas is not installed, or it reordered or dropped faces.
    """
    try:
        import xatlas
    except ImportError as exc:
        raise TechniqueError(
            f"technique lightmap: xatlas is unavailable ({exc}); install it "
            "with `pip install xatlas`"
        ) from None
    start = time.perf_counter()
    atlas = xatlas.Atlas()
    objects = np.unique(soup.object_index)
    faces_of = []
    for k in objects:
        rows = np.flatnonzero(soup.object_index == k)
        vertices, faces = weld(soup.triangles[rows])
        atlas.add_mesh(vertices, faces)
        faces_of.append((rows, faces))
    pack = xatlas.PackOptions()
    pack.texels_per_unit = float(texels_per_unit)
    pack.padding = int(padding)
    pack.bilinear = False  # the gap between charts is `padding`, nothing more
    atlas.generate(pack_options=pack)
    if atlas.atlas_count != 1:
        raise TechniqueError(
            f"technique lightmap: xatlas made {atlas.atlas_count} atlases "
            f"at texels_per_unit {texels_per_unit}; expected one"
        )
    uv = np.zeros((len(soup.triangles), 3, 2), np.float32)
    chart = np.full(len(soup.triangles), -1, np.int32)
    first_chart = 0
    for mesh, (rows, faces) in enumerate(faces_of):
        vertex_map, indices, uvs = atlas.get_mesh(mesh)
        indices = indices.reshape(-1, 3)
        if indices.shape != faces.shape or not np.array_equal(vertex_map[indices], faces):
            raise TechniqueError(
                "technique lightmap: xatlas changed the order of object "
                f"{int(objects[mesh])}'s triangles; cannot map them back"
            )
        uv[rows] = uvs[indices]
        count = atlas.get_mesh_chart_count(mesh)
        for c in range(count):
            chart[rows[np.asarray(atlas.get_mesh_chart(mesh, c).faces, np.int64)]] = first_chart + c
        first_chart += count
    return LightmapAtlas(
        size=(int(atlas.width), int(atlas.height)),
        uv=uv,
        chart=chart,
        charts=first_chart,
        unwrap_ms=(time.perf_counter() - start) * 1e3,
    )


def surface_area(soup) -> float:
    """Total area of the soup's triangles, scene units squared."""
    t = soup.triangles.astype(np.float64)
    return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())


@dataclass(eq=False)
class TexelPoints:
    """The covered samples of the UV-space pass, in the atlas's GL row order.

    Attributes
    ----------
    texel : (M,) int64
        Flat texel index ``row * width + column`` (row 0 at ``v = 0``).
    points : (M, 3) float64
        Camera-relative surface points.
    normals : (M, 3) float64
        Unit normals turned to the side the camera sees.
    primitive : (M,) int32
        Soup triangle per point.
    """

    texel: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    primitive: np.ndarray


class _UVTarget:
    """Float targets of the UV-space pass: point + coverage, normal, triangle."""

    def __init__(self, ctx, size):
        self.size = size
        self.position = ctx.texture(size, 4, dtype="f4")
        self.normal = ctx.texture(size, 4, dtype="f4")
        self.primitive = ctx.texture(size, 1, dtype="u4")
        self.fbo = ctx.framebuffer([self.position, self.normal, self.primitive])

    def release(self):
        for obj in (self.fbo, self.position, self.normal, self.primitive):
            obj.release()


def _uv_pass(ctx, gpu_scene, uv_buffer, atlas: LightmapAtlas, supersample: int):
    """The UV-space pass's target and vertex array (made once per scene and size), bound
    and ready to draw: ``(target, vao, size)``."""
    w, h = atlas.size
    size = (w * supersample, h * supersample)
    target = gpu_scene.target(("lightmap_uv", size), lambda: _UVTarget(ctx, size))
    prog = gpu_scene.program("lightmap_texels")
    vao = gpu_scene.target(
        ("lightmap_uv_vao", uv_buffer.glo),
        lambda: ctx.vertex_array(
            prog,
            [
                (gpu_scene.all_buffer, "3f 3f", "in_position", "in_normal"),
                (uv_buffer, UV_FORMAT, "in_uv"),
            ],
        ),
    )
    target.fbo.use()
    target.fbo.viewport = (0, 0, *size)
    ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
    return target, vao, size


def warm_uv_pass(ctx, gpu_scene, uv_buffer, atlas: LightmapAtlas, supersample: int) -> None:
    """Make the UV pass's target and program, clear the target (a new texture's memory is
    committed at its first write) and draw one triangle with them: the start-up
    :func:`texel_points` would otherwise pay inside the bake (it clears again)."""
    target, vao, _ = _uv_pass(ctx, gpu_scene, uv_buffer, atlas, supersample)
    target.fbo.clear(0.0, 0.0, 0.0, 0.0)
    vao.render(moderngl.TRIANGLES, vertices=3)
    ctx.finish()


def texel_points(ctx, gpu_scene, uv_buffer, atlas: LightmapAtlas, supersample: int) -> TexelPoints:
    """Rasterise the scene in UV space at ``supersample`` x the atlas's resolution."""
    w, _ = atlas.size
    target, vao, size = _uv_pass(ctx, gpu_scene, uv_buffer, atlas, supersample)
    target.fbo.clear(0.0, 0.0, 0.0, 0.0)
    vao.render(moderngl.TRIANGLES)
    prim = np.frombuffer(target.primitive.read(), np.uint32).astype(np.int64) - 1
    covered = np.flatnonzero(prim >= 0)
    position = np.frombuffer(target.position.read(), np.float32).reshape(-1, 4)[covered]
    normal = np.frombuffer(target.normal.read(), np.float32).reshape(-1, 4)[covered]
    points = position[:, :3].astype(np.float64)
    normals = normal[:, :3].astype(np.float64)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    # The side the camera sees (the eye is the origin): as the camera passes turn it.
    normals *= np.where(np.einsum("ij,ij->i", normals, -points) < 0.0, -1.0, 1.0)[:, None]
    row, column = np.divmod(covered, size[0])
    texel = (row // supersample) * w + column // supersample
    return TexelPoints(texel, points, normals, prim[covered].astype(np.int32))


def shadow_map_visibility(
    ctx, gpu_scene, light_index: int, samples: TexelPoints, resolution: int
) -> np.ndarray:
    """Hard visibility at each bake point from a light depth map, compared on the CPU.

    The comparison is ``shadow_map.glsl``'s at a single tap: the ``shadow_map``
    technique's default constant, slope-scaled and normal-offset biases, linear depths
    along the light's axis; an area light is projected from its centre.

    Returns
    -------
    visibility : (M,) float32 in {0, 1}; 0 where the point does not receive the light.
    """
    from .shadow_map import ShadowMap

    defaults = ShadowMap.resolve_params({})
    light = gpu_scene.scene.lights[light_index]
    depth_map = LightDepthMap(gpu_scene, light, "lightmap", resolution)
    depth_map.render()
    width, height = depth_map.size
    stored = np.frombuffer(depth_map.texture.read(), np.float32).reshape(height, width)
    proj, res = depth_map.projection, depth_map.resolution
    origin = gpu_scene.soup.origin
    p, n = samples.points, samples.normals
    position, n_dot_l, receives = _facing_light(light, origin, p, n)
    face = _cube_face(p - position) if proj.faces == 6 else np.zeros(len(p), np.int64)
    views = np.asarray(proj.views)[face]  # (M, 4, 4)

    def light_view(x):
        return np.einsum("mij,mj->mi", views, np.concatenate([x, np.ones((len(x), 1))], axis=1))

    receiver_depth = -light_view(p)[:, 2]
    texel = (
        proj.texel_world * receiver_depth if proj.perspective else np.full(len(p), proj.texel_world)
    )
    lv = light_view(p + n * (defaults["normal_offset"] * texel)[:, None])
    clip = lv @ np.asarray(proj.projection).T
    tc = (clip[:, :2] / clip[:, 3:4] * 0.5 + 0.5) * res
    cell = np.clip(np.floor(tc).astype(np.int64), 0, res - 1)
    tiles = np.asarray(proj.tiles, np.int64)[face] * res
    window = stored[cell[:, 1] + tiles[:, 1], cell[:, 0] + tiles[:, 0]].astype(np.float64)
    cos_t = np.clip(n_dot_l, 1e-4, 1.0)
    slope = np.minimum(np.sqrt(1.0 - cos_t * cos_t) / cos_t, MAX_RECEIVER_SLOPE)
    z_receiver = -lv[:, 2] - (defaults["depth_bias"] + defaults["slope_bias"] * slope * texel)
    lit = (window >= 1.0) | (z_receiver <= _linear_depth(window, proj))
    return np.where(receives & lit, 1.0, 0.0).astype(np.float32)


def _facing_light(light, origin, p: np.ndarray, n: np.ndarray):
    """Which points face ``light`` (its centre for an area light: in its cone, in front of
    its emitter): ``(light position or None, n . l, receives)``."""
    proxy = point_proxy(light)
    if proxy.type == "directional":
        to_light = np.broadcast_to(-np.asarray(proxy.direction, np.float64), p.shape)
        position = None
    else:
        position = np.asarray(proxy.position, np.float64) - origin
        to_light = position - p
        to_light = to_light / np.linalg.norm(to_light, axis=1, keepdims=True)
    n_dot_l = np.einsum("ij,ij->i", n, to_light)
    receives = n_dot_l > 0.0
    if proxy.type == "spot":
        receives &= -to_light @ np.asarray(proxy.direction, np.float64) >= np.cos(
            np.radians(proxy.cone_half_angle)
        )
    if light.is_area and light.shape != "sphere":
        from .light_depth import emitter_plane

        plane = np.asarray(emitter_plane(light, origin))
        receives &= p @ plane[:3] + plane[3] > 0.0
    return position, n_dot_l, receives


#: Bake points the visibility's warm-up query traces: one packet of the reference's rays.
WARM_UP_POINTS = 16


def warm_oracle(gpu_scene, light_index: int, samples: TexelPoints, area_samples: int) -> None:
    """Query the scene's oracle at a few bake points that face the light, and drop the
    answer: its first query in a process loads numba and the reference's kernels (and
    builds the Embree scene), which the bake's clock must not count."""
    light = gpu_scene.scene.lights[light_index]
    _, _, receives = _facing_light(light, gpu_scene.soup.origin, samples.points, samples.normals)
    rows = np.flatnonzero(receives)[:WARM_UP_POINTS]
    if len(rows) == 0:
        return  # no point faces the light: the bake casts no ray either
    args = (light_index, samples.points[rows], samples.normals[rows], samples.primitive[rows])
    if light.is_area:
        gpu_scene.oracle.area(*args, samples=area_samples)
    else:
        gpu_scene.oracle.hard(*args)


#: ``lib/light_space.glsl``'s MAX_SLOPE: the steepest receiver slope the slope bias follows.
MAX_RECEIVER_SLOPE = 10.0


def _cube_face(d: np.ndarray) -> np.ndarray:
    """``lib/light_space.glsl``'s ``cube_face``: +X, -X, +Y, -Y, +Z, -Z by major axis."""
    a = np.abs(d)
    x_major = (a[:, 0] >= a[:, 1]) & (a[:, 0] >= a[:, 2])
    y_major = ~x_major & (a[:, 1] >= a[:, 2])
    axis = np.where(x_major, 0, np.where(y_major, 1, 2))
    negative = d[np.arange(len(d)), axis] < 0.0
    return 2 * axis + negative


def _linear_depth(window: np.ndarray, proj) -> np.ndarray:
    """``lib/light_space.glsl``'s ``linear_depth`` of stored window depths."""
    near, far = proj.near, proj.far
    if not proj.perspective:
        return near + window * (far - near)
    ndc = 2.0 * window - 1.0
    return 2.0 * near * far / (far + near - ndc * (far - near))


def dilate(
    values: np.ndarray, covered: np.ndarray, iterations: int
) -> tuple[np.ndarray, np.ndarray]:
    """Fill empty texels from their filled 8-neighbours, one ring per iteration.

    Parameters
    ----------
    values : (H, W) float64
        Texel values; ignored where not ``covered``.
    covered : (H, W) bool

    Returns
    -------
    values, covered : the filled atlas and which texels now hold a value.
    """
    values = np.where(covered, values, 0.0)
    covered = covered.copy()
    ring = np.ones((3, 3))
    for _ in range(iterations):
        weight = ndimage.convolve(covered.astype(np.float64), ring, mode="constant")
        total = ndimage.convolve(values * covered, ring, mode="constant")
        fill = ~covered & (weight > 0)
        if not fill.any():
            break
        values[fill] = total[fill] / weight[fill]
        covered |= fill
    return values, covered


def _check_bake_target(atlas: LightmapAtlas, params: dict) -> None:
    """Refuse a supersampled bake target larger than this GL's textures."""
    w, h = atlas.size
    ss = params["supersample"]
    limit = gl_raw.max_texture_size()
    if max(w, h) * ss > limit:
        raise TechniqueError(
            f"technique lightmap: parameters texels_per_unit="
            f"{params['texels_per_unit']:g}, supersample={ss}: a "
            f"{w * ss}x{h * ss} bake target exceeds this GL's "
            f"{limit} texels per side"
        )


def _bake_visibility(ctx, gpu_scene, light_index: int, light, samples, params: dict):
    """Each bake point's visibility of the light: a shadow map's, or the oracle's rays."""
    if params["bake"] == "shadow_map":
        return shadow_map_visibility(ctx, gpu_scene, light_index, samples, params["map_resolution"])
    if light.is_area:
        return gpu_scene.oracle.area(
            light_index,
            samples.points,
            samples.normals,
            samples.primitive,
            samples=params["area_samples"],
        )
    return gpu_scene.oracle.hard(light_index, samples.points, samples.normals, samples.primitive)


def _write_light_map(
    light_map, samples, visible: np.ndarray, size: tuple[int, int], params: dict
) -> tuple[np.ndarray, np.ndarray]:
    """Average the bake points per texel, dilate, and upload into ``light_map``.

    Returns the texels that held bake points and those that hold a value after dilation.
    """
    w, h = size
    count = np.bincount(samples.texel, minlength=w * h)
    total = np.bincount(samples.texel, weights=visible.astype(np.float64), minlength=w * h)
    covered = count > 0
    values = np.divide(total, count, out=np.zeros(w * h), where=covered)
    values, filled = dilate(values.reshape(h, w), covered.reshape(h, w), params["dilate"])
    light_map.write(np.ascontiguousarray(values, np.float32).tobytes())
    gl_filter = moderngl.LINEAR if params["filter"] == "bilinear" else moderngl.NEAREST
    light_map.filter = (gl_filter, gl_filter)
    light_map.repeat_x = light_map.repeat_y = False
    return covered, filled


class Lightmap(Technique, declared=declarations.LIGHTMAP):
    # A one-off bake of seconds a scene light: named with -t lightmap or by a suite, not
    # added to every run (the default suite keeps its cases and its time).
    default_suite = False
    precomputed = True  # baked once: an animated scene keeps frame 0's lights (temporal_miss_rate)

    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        light = gpu_scene.scene.lights[light_index]
        if params["bake"] == "raytrace" and gpu_scene.oracle is None:
            raise TechniqueError(
                "technique lightmap: parameter bake: raytrace needs a "
                "visibility oracle; make the scene with GPUScene(ctx, scene, "
                "oracle=ReferenceOracle(scene)) (shadowproof.harness.run.oracle), "
                "or use bake=shadow_map"
            )
        atlas = self._atlas(gpu_scene, params)
        w, h = atlas.size
        ss = params["supersample"]
        _check_bake_target(atlas, params)
        uv_buffer = gpu_scene.target(
            ("lightmap_uv_buffer", id(atlas)),
            lambda: ctx.buffer(np.ascontiguousarray(atlas.uv).tobytes()),
        )

        # One-off start-up, timed apart (setup_ms): the UV pass's target and program, the
        # light map's texture, and the visibility's first query (see the module docstring).
        start = time.perf_counter()
        warm_uv_pass(ctx, gpu_scene, uv_buffer, atlas, ss)
        light_map = gpu_scene.target(
            ("lightmap_texture", atlas.size), lambda: ctx.texture(atlas.size, 1, dtype="f4")
        )
        setup_s = time.perf_counter() - start

        start = time.perf_counter()
        samples = texel_points(ctx, gpu_scene, uv_buffer, atlas, ss)
        bake_s = time.perf_counter() - start
        if params["bake"] == "raytrace":
            start = time.perf_counter()
            warm_oracle(gpu_scene, light_index, samples, params["area_samples"])
            setup_s += time.perf_counter() - start

        start = time.perf_counter()
        visible = _bake_visibility(ctx, gpu_scene, light_index, light, samples, params)
        covered, filled = _write_light_map(light_map, samples, visible, atlas.size, params)
        ctx.finish()
        bake_ms = (bake_s + time.perf_counter() - start) * 1e3

        prog = gpu_scene.program("lightmap")
        prog["view_proj"].write(gl_matrix(gpu_scene.camera_view_proj()))
        prog["atlas_size"].value = (float(w), float(h))
        prog["light_map"].value = 0
        vao = gpu_scene.target(
            ("lightmap_camera_vao", uv_buffer.glo),
            lambda: ctx.vertex_array(
                prog,
                [(gpu_scene.all_buffer, "3f 12x", "in_position"), (uv_buffer, UV_FORMAT, "in_uv")],
            ),
        )
        target = gpu_scene.camera_target()

        def camera_pass():
            light_map.use(location=0)
            target.draw(vao)

        timing = timed(ctx, camera_pass, repetitions)
        timing.update(bake_ms=bake_ms, setup_ms=setup_s * 1e3, unwrap_ms=atlas.unwrap_ms)
        primitive, visibility, footprint = target.read()
        chart_id = np.where(primitive >= 0, atlas.chart[np.maximum(primitive, 0)], -1)
        diagnostics = {
            "atlas_size": [w, h],
            "charts": atlas.charts,
            "covered_texels": int(covered.sum()),
            "filled_texels": int(filled.sum()),
            "bake_points": int(len(samples.texel)),
        }
        return TechniqueResult(
            visibility=visibility,
            primitive_id=primitive,
            texel_footprint_px=footprint,
            timing=timing,
            diagnostics=diagnostics,
            chart_id=chart_id.astype(np.int32),
        )

    @staticmethod
    def _atlas(gpu_scene, params) -> LightmapAtlas:
        tpu, ss = params["texels_per_unit"], params["supersample"]
        points = surface_area(gpu_scene.soup) * tpu * tpu * ss * ss
        if points > MAX_BAKE_POINTS:
            raise TechniqueError(
                f"technique lightmap: parameters texels_per_unit={tpu:g}, "
                f"supersample={ss}: about {points:.3g} bake points on this "
                f"scene; at most {MAX_BAKE_POINTS} (lower either)"
            )
        key = ("lightmap_atlas", tpu, params["padding"])
        return gpu_scene.target(key, lambda: unwrap(gpu_scene.soup, tpu, params["padding"]))
