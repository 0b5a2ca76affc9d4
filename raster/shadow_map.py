"""The ``shadow_map`` technique (Williams 1978): depth from the light, compared per pixel.

Biases, all applied on the receiver's side when it is compared (in scene units along the
light's axis, so the same numbers mean the same thing for every light type):

- ``depth_bias``: a constant, in scene units;
- ``slope_bias``: multiples of the receiver's depth slope across one texel,
  ``tan(theta) * texel size`` (theta between normal and light), capped at a slope of 10;
- ``normal_offset``: the lookup point moves along the surface normal by this many texels.

``pcf`` averages the binary test over a ``pcf x pcf`` block of texels (1 = none).
``cull`` selects which faces are drawn into the map: ``none``; ``front`` culls front faces
(the "back faces only" acne fix, which misses single-sided casters facing the light);
``back`` culls back faces.

Area lights (soft shadows) are projected from their centre, as a point light (cube map);
``pcf`` is then the only softening. Pixels behind a one-sided emitter's plane receive
nothing.
"""

from __future__ import annotations

import dataclasses

import moderngl
import numpy as np

from . import gl_raw, light_space
from .gpu_scene import LIGHT_TYPE_CODES, gl_matrix, set_light_uniforms, timed
from .registry import Param, Technique, TechniqueError, TechniqueResult, register



def point_proxy(light):
    """The light a shadow map projects from: an area light's centre as a point light."""
    return dataclasses.replace(light, type="point") if light.is_area else light


def emitter_plane(light, origin) -> tuple[float, float, float, float]:
    """A one-sided emitter's plane ``(n, -n . centre)`` camera-relative; zeros for none.

    Points ``p`` with ``n . p + w > 0`` lie in front of it (rect: ``n = cross(u, v)``).
    """
    if not light.is_area or light.shape == "sphere":
        return (0.0, 0.0, 0.0, 0.0)
    n = np.cross(light.u, light.v) if light.shape == "rect" else np.asarray(light.normal)
    n = np.asarray(n, np.float64) / np.linalg.norm(n)
    centre = np.asarray(light.position, np.float64) - origin
    return (*map(float, n), float(-n @ centre))


class _DepthTarget:
    """A shadow-map depth texture and its framebuffer."""

    def __init__(self, ctx, size, depth_format):
        self.texture = ctx.depth_texture(size)
        if depth_format == "depth32f":
            gl_raw.respecify_depth32f(self.texture)
        self.texture.compare_func = ""  # raw depths: the shader compares them itself
        self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.fbo = ctx.framebuffer(depth_attachment=self.texture)

    def release(self):
        self.fbo.release()
        self.texture.release()


@dataclasses.dataclass(eq=False)
class PreparedShadowMap:
    """One light's shadow map, ready to draw and to sample (see :func:`prepare_shadow_map`).

    Attributes
    ----------
    projection : light_space.LightProjection
    atlas : (width, height)
        Size of the depth texture, texels.
    depth : moderngl.Texture
        The map; a camera pass samples it at texture unit 0.
    fbo : moderngl.Framebuffer
        The map's framebuffer.
    draw : callable
        ``draw()`` renders the map (the shadow pass).
    """

    projection: light_space.LightProjection
    atlas: tuple
    depth: object
    fbo: object
    draw: object


def prepare_shadow_map(ctx, gpu_scene, light_index: int, params: dict, camera_prog,
                       technique: str = "shadow_map") -> PreparedShadowMap:
    """Fit light ``light_index``'s map, make its target, and set the light-space uniforms
    of ``camera_prog`` (a program of ``shadow_map.glsl``) from ``params`` (this technique's
    parameters); ``technique`` names the technique in error messages.

    Raises
    ------
    TechniqueError
        When the map does not fit this GL's largest texture.
    """
    scene = gpu_scene.scene
    light = point_proxy(scene.lights[light_index])
    res = params["resolution"]
    proj = light_space.fit(light, gpu_scene.soup.caster_triangles, gpu_scene.bounds,
                           gpu_scene.soup.origin, res)
    atlas = proj.atlas_size(res)
    if max(atlas) > gl_raw.max_texture_size():
        limit = gl_raw.max_texture_size() // (3 if proj.faces == 6 else 1)
        raise TechniqueError(f"technique {technique}: parameter resolution: {res} needs a "
                             f"{atlas[0]}x{atlas[1]} texture; this GL allows resolution "
                             f"<= {limit} for a {light.type} light")
    shadow_target = gpu_scene.target(("shadow_map", atlas, params["depth_format"]),
                                     lambda: _DepthTarget(ctx, atlas, params["depth_format"]))
    map_fbo = shadow_target.fbo
    depth_prog = gpu_scene.program("depth_only")
    face_vp = [proj.projection @ v for v in proj.views]
    ShadowMap._set_uniforms(camera_prog, gpu_scene, light, proj, params)
    camera_prog["emitter_plane"].value = emitter_plane(scene.lights[light_index],
                                                       gpu_scene.soup.origin)

    def shadow_pass():
        map_fbo.use()
        map_fbo.clear(depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        if params["cull"] == "none":
            ctx.disable(moderngl.CULL_FACE)
        else:
            ctx.enable(moderngl.CULL_FACE)
            ctx.cull_face = params["cull"]
        vao = gpu_scene.vao(depth_prog, casters_only=True)
        for (col, row), vp in zip(proj.tiles, face_vp):
            map_fbo.viewport = (col * res, row * res, res, res)
            depth_prog["light_view_proj"].write(gl_matrix(vp))
            vao.render(moderngl.TRIANGLES, vertices=gpu_scene.caster_vertex_count)
        ctx.disable(moderngl.CULL_FACE)

    return PreparedShadowMap(projection=proj, atlas=atlas, depth=shadow_target.texture,
                             fbo=map_fbo, draw=shadow_pass)


@register
class ShadowMap(Technique):
    name = "shadow_map"
    effects = ("hard_shadows", "soft_shadows")
    summary = ("Shadow mapping: orthographic map for directional lights, perspective for "
               "spot lights, a cube map (3x2 atlas) for point lights and for area lights "
               "(from their centre)")
    params = (
        Param("resolution", int, 2048, "texels per side (per cube face)", minimum=16),
        Param("depth_bias", float, 0.0, "constant bias, scene units", minimum=0.0),
        Param("slope_bias", float, 1.5, "scale of the receiver's depth slope across a texel",
              minimum=0.0),
        Param("normal_offset", float, 0.5, "lookup offset along the normal, texels", minimum=0.0),
        Param("pcf", int, 1, "odd PCF kernel width in texels; 1 = none", minimum=1, odd=True),
        Param("pcf_receiver_plane", bool, True, "PCF taps compare at the receiver's plane "
              "(receiver-plane depth bias): wide kernels do not shadow tilted receivers"),
        Param("depth_format", str, "depth24", "shadow-map depth format",
              choices=("depth24", "depth32f")),
        Param("cull", str, "none", "faces culled when drawing the map",
              choices=("none", "front", "back")),
        Param("camera_depth", str, "depth24", "camera pass depth buffer: 24-bit, or float32 "
              "reversed-Z for huge near/far ratios", choices=("depth24", "reversed_z")),
    )

    def render(self, ctx, gpu_scene, light_index: int, params: dict,
               repetitions: int) -> TechniqueResult:
        scene = gpu_scene.scene
        light = point_proxy(scene.lights[light_index])
        if light.type not in LIGHT_TYPE_CODES:
            raise TechniqueError(f"technique shadow_map: light {light_index} is an {light.type} "
                                 "light; shadow maps need directional, spot or point lights")
        camera_prog = gpu_scene.program("shadow_map")
        target = gpu_scene.camera_target(params["camera_depth"])
        prepared = prepare_shadow_map(ctx, gpu_scene, light_index, params, camera_prog)
        proj, atlas, depth, shadow_pass = (prepared.projection, prepared.atlas, prepared.depth,
                                           prepared.draw)

        def camera_pass():
            target.begin()
            depth.use(location=0)
            gpu_scene.vao(camera_prog).render(moderngl.TRIANGLES)
            target.end()

        shadow_time = timed(ctx, shadow_pass, repetitions)
        camera_time = timed(ctx, camera_pass, repetitions)
        fill_query = ctx.query(samples=True)  # shadow-pass fragments that passed the depth test
        with fill_query:
            shadow_pass()
        total = timed(ctx, lambda: (shadow_pass(), camera_pass()), repetitions)
        primitive, visibility, footprint = target.read()
        total.update(shadow_pass_gpu_ms=shadow_time["technique_gpu_ms"],
                     camera_pass_gpu_ms=camera_time["technique_gpu_ms"])
        diagnostics = {"light_space": "orthographic" if not proj.perspective else
                       ("cube" if proj.faces == 6 else "perspective"),
                       "map_size": list(atlas), "light_near": proj.near, "light_far": proj.far,
                       "texel_world": proj.texel_world,
                       "fill_fragments_per_frame": int(fill_query.samples)}
        return TechniqueResult(visibility=visibility, primitive_id=primitive,
                               texel_footprint_px=footprint, timing=total,
                               diagnostics=diagnostics)

    @staticmethod
    def _set_uniforms(prog, gpu_scene, light, proj, params):
        prog["view_proj"].write(gl_matrix(gpu_scene.camera_view_proj(params["camera_depth"])))
        set_light_uniforms(prog, gpu_scene, light)
        views = np.zeros((6, 4, 4))
        views[:proj.faces] = proj.views
        prog["light_view"].write(b"".join(gl_matrix(v) for v in views))
        prog["light_proj"].write(gl_matrix(proj.projection))
        tiles = list(proj.tiles) + [(0, 0)] * (6 - proj.faces)
        res = params["resolution"]
        prog["tile_origin"].write(np.array([(c * res, r * res) for c, r in tiles], np.int32).tobytes())
        prog["resolution"].value = res
        prog["perspective"].value = proj.perspective
        prog["light_near"].value = proj.near
        prog["light_far"].value = proj.far
        prog["texel_world"].value = proj.texel_world
        prog["depth_bias"].value = params["depth_bias"]
        prog["slope_bias"].value = params["slope_bias"]
        prog["normal_offset"].value = params["normal_offset"]
        prog["pcf"].value = params["pcf"]
        prog["pcf_receiver_plane"].value = params["pcf_receiver_plane"]
        prog["shadow_map"].value = 0
