"""The ``vsm`` technique: variance shadow maps (Donnelly and Lauritzen 2006).

The light's map stores the first two moments of the occluders' linear depth,
``(z, z^2)``, in an RG32F atlas (the same projections and tiles as ``shadow_map``:
orthographic, perspective or a cube map). A separable box filter of ``blur`` texels then
averages them inside each tile (one blur program per width, the width a compile-time
constant), so the map can be filtered like a colour texture. Per
pixel, Chebyshev's one-sided inequality bounds the share of the filter that is lit:

    p_max = var / (var + (z_receiver - mean)^2),  var = max(E[z^2] - E[z]^2, floor)

for receivers behind the mean occluder (1 otherwise). ``bleed_reduction`` maps shares below
it to shadow and rescales the rest, against VSM's light bleeding where two occluders
overlap at very different depths. The receiver's depth has the same ``depth_bias``,
``slope_bias`` and ``normal_offset`` as ``shadow_map``; the camera pass is
``shadow_map.glsl`` compiled with ``VARIANCE_SHADOW_MAP``.

Area lights are projected from their centre (like ``shadow_map``), so on soft scenes the
blur is the only softening: a fixed width in texels, not a penumbra estimate.
"""

from __future__ import annotations

import moderngl
import numpy as np

from . import declarations
from .gpu_scene import LIGHT_TYPE_CODES, gl_matrix
from .light_depth import point_proxy, time_passes
from .shadow_map import ShadowMap, prepare_shadow_map
from .technique import Technique, TechniqueError, TechniqueResult

#: Texture units: the (unused) depth map of the shared setup, and the moments.
MOMENTS_UNIT = 1
#: Moments of an empty texel: an occluder this many far distances away, so nothing is behind it.
EMPTY_DEPTH_FARS = 2.0


class FilteredMapTargets:
    """Two float atlases of a filtered shadow map (its values and a blur scratch), with a
    depth buffer for the first: ``vsm``'s RG32F moments, ``esm``'s R32F depths.

    Parameters
    ----------
    components : int
        Channels a texel holds (2: depth and depth squared; 1: a depth).
    texture_filter : int
        moderngl's filter of both atlases (``LINEAR`` for moments; ``NEAREST`` for depths
        that are filtered in log space by the shader).
    """

    def __init__(self, ctx, size, components: int, texture_filter: int):
        self.values = ctx.texture(size, components, dtype="f4")
        self.scratch = ctx.texture(size, components, dtype="f4")
        for texture in (self.values, self.scratch):
            texture.filter = (texture_filter, texture_filter)
            texture.repeat_x = texture.repeat_y = False
        self.depth = ctx.depth_renderbuffer(size)
        self.fbo = ctx.framebuffer([self.values], self.depth)
        self.scratch_fbo = ctx.framebuffer([self.scratch])
        self.values_fbo = ctx.framebuffer([self.values])

    def release(self):
        for obj in (
            self.fbo,
            self.scratch_fbo,
            self.values_fbo,
            self.values,
            self.scratch,
            self.depth,
        ):
            obj.release()


def prepare_filtered_map(gpu_scene, light_index: int, params: dict, camera_prog, *, technique):
    """``prepare_shadow_map`` for a filtered map: ``shadow_map``'s parameters of ``params``."""
    map_params = ShadowMap.resolve_params(
        {
            k: params[k]
            for k in ("resolution", "depth_bias", "slope_bias", "normal_offset", "camera_depth")
        }
    )
    return prepare_shadow_map(gpu_scene, light_index, map_params, camera_prog, technique=technique)


def blur_programs(ctx, gpu_scene, name: str, params: dict) -> list:
    """The ``<name>_blur`` programs, each with its full-screen triangle, along x then y."""
    blurs = []  # (program, its full-screen triangle), along x then along y
    for axis in (0, 1):
        defines = {
            "BLUR_RADIUS": params["blur"] // 2,
            "BLUR_TILE": params["resolution"],
            "BLUR_AXIS": axis,
        }
        prog = gpu_scene.program(f"{name}_blur", defines)
        blurs.append(
            (
                prog,
                gpu_scene.target(
                    (name, "triangle", tuple(sorted(defines.items()))),
                    lambda prog=prog: FullScreenTriangle(ctx, prog),
                ),
            )
        )
    return blurs


def run_blurs(ctx, blurs: list, sources: tuple, fbos: tuple, size, *, uniforms=None) -> None:
    """The separable blur: each of ``blurs`` reads its source and draws into its fbo.

    ``uniforms`` (name to value) are set on each blur program after its ``source``.
    """
    ctx.disable(moderngl.DEPTH_TEST)
    for source, fbo, (prog, corners) in zip(sources, fbos, blurs):
        fbo.use()
        fbo.viewport = (0, 0, *size)
        source.use(location=0)
        prog["source"].value = 0
        for key, value in (uniforms or {}).items():
            prog[key].value = value
        corners.render()


class VarianceShadowMap(Technique, declared=declarations.VSM):
    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        light = point_proxy(gpu_scene.scene.lights[light_index])
        if light.type not in LIGHT_TYPE_CODES:
            raise TechniqueError(f"technique vsm: light {light_index} is an {light.type} light")
        if params["bleed_reduction"] >= 1.0:
            raise TechniqueError(
                f"technique vsm: parameter bleed_reduction: "
                f"{params['bleed_reduction']} must be below 1"
            )
        camera_prog = gpu_scene.program("shadow_map", {"VARIANCE_SHADOW_MAP": 1})
        depth_map = prepare_filtered_map(
            gpu_scene, light_index, params, camera_prog, technique=self.name
        )
        camera_prog["moments"].value = MOMENTS_UNIT
        camera_prog["min_variance"].value = params["min_variance"]
        camera_prog["bleed_reduction"].value = params["bleed_reduction"]
        targets = gpu_scene.shared_target(
            ("vsm", depth_map.size),
            lambda: FilteredMapTargets(ctx, depth_map.size, 2, moderngl.LINEAR),
        )
        moments_prog = gpu_scene.program("vsm_moments")
        blurs = blur_programs(ctx, gpu_scene, "vsm", params)
        target = gpu_scene.camera_target(params["camera_depth"])
        proj, res = depth_map.projection, params["resolution"]
        empty = EMPTY_DEPTH_FARS * proj.far

        def shadow_pass():
            targets.fbo.use()
            targets.fbo.clear(empty, empty * empty, 0.0, 0.0, depth=1.0)
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE)
            vao = gpu_scene.vao(moments_prog, casters_only=True)
            moments_prog["light_proj"].write(gl_matrix(proj.projection))
            for (col, row), view in zip(proj.tiles, proj.views):
                targets.fbo.viewport = (col * res, row * res, res, res)
                moments_prog["light_view"].write(gl_matrix(view))
                vao.render(moderngl.TRIANGLES, vertices=gpu_scene.caster_vertex_count)
            if params["blur"] > 1:
                run_blurs(
                    ctx,
                    blurs,
                    (targets.values, targets.scratch),
                    (targets.scratch_fbo, targets.values_fbo),
                    depth_map.size,
                )

        def camera_pass():
            targets.values.use(location=MOMENTS_UNIT)
            target.draw(gpu_scene.vao(camera_prog))

        total = time_passes(ctx, shadow_pass, camera_pass, repetitions)
        primitive, visibility, footprint = target.read()
        diagnostics = {
            **depth_map.diagnostics(),
            "moments_format": "rg32f",
            "blur_texels": params["blur"],
        }
        return TechniqueResult(
            visibility=visibility,
            primitive_id=primitive,
            texel_footprint_px=footprint,
            timing=total,
            diagnostics=diagnostics,
        )


class FullScreenTriangle:
    """One triangle covering the viewport, for the blur passes."""

    def __init__(self, ctx, program):
        self.buffer = ctx.buffer(np.array([[-1, -1], [3, -1], [-1, 3]], np.float32).tobytes())
        self.vao = ctx.vertex_array(program, [(self.buffer, "2f", "in_corner")])

    def render(self):
        self.vao.render(moderngl.TRIANGLES)

    def release(self):
        self.vao.release()
        self.buffer.release()
