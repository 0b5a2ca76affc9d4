"""The ``esm`` technique: exponential shadow maps (Annen et al. 2008).

The light's map stores the occluders' linear depth along the light's axis, normalised to
``[0, 1]`` between the map's near and far planes, in an R32F atlas (the same projections
and tiles as ``shadow_map``: orthographic, perspective or a cube map). Per pixel the lit
share is

    visibility = min(1, E[exp(c * d_occluder)] * exp(-c * d_receiver))

with ``c`` the ``exponent``: 1 in front of the occluders, falling off exponentially behind
them. ESM filters ``exp(c * d)`` like a colour: a separable box filter of ``blur`` texels
inside each tile (as ``vsm``'s, one program per width), and a bilinear lookup. Both run in
log space, relative to the largest term (``raster/shaders/esm_blur.glsl``), so nothing
overflows whatever ``c``: the map keeps depths, never ``exp(c * d)`` itself (which leaves
float32 beyond ``c`` of about 88).

A high ``c`` (Annen's 80; Babylon.js's ``depthScale`` 50) is close to the binary test but
for a thin light leak where occluder and receiver meet; a low one draws a **faint umbra**:
at a receiver ``dz`` behind its occluder (normalised depth) the visibility is
``exp(-c * dz)``, well above 0 when ``c * dz`` is small, the fault of an engine whose
exponent does not match its depth range. The receiver's depth has the same
``depth_bias``, ``slope_bias`` and ``normal_offset`` as ``shadow_map``; the camera pass is
``shadow_map.glsl`` compiled with ``EXPONENTIAL_SHADOW_MAP``.

Not in the default suite (``-t esm`` opts in), so that the default suite's cases stay those
of its published results.
"""

from __future__ import annotations

import moderngl

from . import declarations
from .gpu_scene import LIGHT_TYPE_CODES, gl_matrix
from .light_depth import point_proxy, time_passes
from .technique import Technique, TechniqueError, TechniqueResult
from .vsm import FilteredMapTargets, blur_programs, prepare_filtered_map, run_blurs

#: Texture unit of the filtered depths (unit 0: the unused depth map of the shared setup).
DEPTHS_UNIT = 1
#: Normalised depth of an empty texel: beyond the far plane, so nothing is behind it.
EMPTY_DEPTH = 2.0


class ExponentialShadowMap(Technique, declared=declarations.ESM):
    default_suite = False  # reproduces engines' faults (a low exponent); -t esm opts in

    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        light = point_proxy(gpu_scene.scene.lights[light_index])
        if light.type not in LIGHT_TYPE_CODES:
            raise TechniqueError(f"technique esm: light {light_index} is an {light.type} light")
        camera_prog = gpu_scene.program("shadow_map", {"EXPONENTIAL_SHADOW_MAP": 1})
        depth_map = prepare_filtered_map(
            gpu_scene, light_index, params, camera_prog, technique=self.name
        )
        exponent = params["exponent"]
        camera_prog["esm_depths"].value = DEPTHS_UNIT
        camera_prog["exponent"].value = exponent
        targets = gpu_scene.shared_target(
            ("esm", depth_map.size),
            lambda: FilteredMapTargets(ctx, depth_map.size, 1, moderngl.NEAREST),  # log space
        )
        depth_prog = gpu_scene.program("esm_depth")
        blurs = blur_programs(ctx, gpu_scene, "esm", params)
        target = gpu_scene.camera_target(params["camera_depth"])
        proj, res = depth_map.projection, params["resolution"]

        def shadow_pass():
            targets.fbo.use()
            targets.fbo.clear(EMPTY_DEPTH, 0.0, 0.0, 0.0, depth=1.0)
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE)
            vao = gpu_scene.vao(depth_prog, casters_only=True)
            depth_prog["light_proj"].write(gl_matrix(proj.projection))
            depth_prog["light_near"].value = proj.near
            depth_prog["light_far"].value = proj.far
            for (col, row), view in zip(proj.tiles, proj.views):
                targets.fbo.viewport = (col * res, row * res, res, res)
                depth_prog["light_view"].write(gl_matrix(view))
                vao.render(moderngl.TRIANGLES, vertices=gpu_scene.caster_vertex_count)
            if params["blur"] > 1:
                run_blurs(
                    ctx,
                    blurs,
                    (targets.values, targets.scratch),
                    (targets.scratch_fbo, targets.values_fbo),
                    depth_map.size,
                    uniforms={"exponent": exponent},
                )

        def camera_pass():
            targets.values.use(location=DEPTHS_UNIT)
            target.draw(gpu_scene.vao(camera_prog))

        total = time_passes(ctx, shadow_pass, camera_pass, repetitions)
        primitive, visibility, footprint = target.read()
        diagnostics = {
            **depth_map.diagnostics(),
            "depths_format": "r32f",
            "blur_texels": params["blur"],
            "exponent": exponent,
        }
        return TechniqueResult(
            visibility=visibility,
            primitive_id=primitive,
            texel_footprint_px=footprint,
            timing=total,
            diagnostics=diagnostics,
        )
