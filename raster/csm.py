"""The ``csm`` technique: cascaded shadow maps for directional lights.

The camera's view depth range (the part of ``[near, far]`` the scene occupies) is split
into ``cascades`` intervals (``split``: ``uniform``, ``log`` or ``practical`` with
``lambda``, Zhang et al.'s parallel-split blend). Each cascade gets its own orthographic
depth map of ``resolution`` texels a side, tile ``c`` of one atlas:

- ``fit = cascade``: the map covers its interval's frustum slice; ``fit = scene``: the
  slice from the camera's near plane to the interval's end (Microsoft's "fit to scene":
  cascades overlap, texels are larger, but they change less as the camera turns);
- ``stabilize``: a bounding-sphere fit (the map's size does not change as the camera
  turns) with the map's origin snapped to whole texels of a grid fixed in the world (a
  moving camera does not move texel edges);
- ``selection = interval`` picks a pixel's cascade by its view depth; ``map`` picks the
  first cascade whose map holds it;
- ``blend``: over the last ``blend`` share of each interval, the visibility fades into
  the next cascade's (0: hard seams).

Biases, PCF and depth formats are those of ``shadow_map``, applied per cascade with that
cascade's texel size (so a constant ``depth_bias`` is the same number of scene units in
every cascade, and slope bias and normal offset scale with each cascade's texels).

The result records each cascade's split depths and texel size in world units; the
cascade-index image (which cascade each pixel read) is rendered by a second camera pass
and returned as ``cascade_index``.
"""

from __future__ import annotations

import moderngl
import numpy as np

from . import declarations, gl_raw, light_space
from .declarations import MAX_CASCADES
from .gpu_scene import gl_matrix, samples_query
from .light_depth import DepthTarget, time_passes
from .technique import Technique, TechniqueError, TechniqueResult


def fit_cascades(camera, light, bounds, origin, params: dict):
    """Split depths and light projections of every cascade.

    Returns
    -------
    splits : (n + 1,) float64
        View depths bounding the cascades' intervals.
    projections : list of LightProjection
        One per cascade.
    """
    near, far = light_space.view_depth_range(camera, bounds)
    splits = light_space.cascade_splits(
        near, far, params["cascades"], params["split"], params["lambda"]
    )
    projections = []
    for c in range(params["cascades"]):
        start = splits[0] if params["fit"] == "scene" else splits[c]
        corners = light_space.frustum_slice_corners(camera, start, splits[c + 1])
        projections.append(
            light_space.fit_view(
                light, corners, bounds, origin, params["resolution"], params["stabilize"]
            )
        )
    return splits, projections


class CascadedShadowMap(Technique, declared=declarations.CSM):
    default_suite = False  # directional lights only: named with -t csm or by a suite

    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        scene = gpu_scene.scene
        light = scene.lights[light_index]
        if light.type != "directional":
            raise TechniqueError(
                f"technique csm: light {light_index} is a {light.type} "
                "light; cascaded shadow maps need a directional light"
            )
        res, count = params["resolution"], params["cascades"]
        size = (count * res, res)
        if size[0] > gl_raw.max_texture_size():
            raise TechniqueError(
                f"technique csm: parameter resolution: {count} cascades of "
                f"{res} texels need a {size[0]}x{size[1]} texture; this GL "
                f"allows at most {gl_raw.max_texture_size()} texels a side"
            )
        splits, projections = fit_cascades(
            scene.camera, light, gpu_scene.bounds, gpu_scene.soup.origin, params
        )
        atlas = gpu_scene.target(
            ("csm_atlas", size, params["depth_format"]),
            lambda: DepthTarget(ctx, size, params["depth_format"]),
        )
        depth_prog = gpu_scene.program("depth_only")
        caster_vao = gpu_scene.vao(depth_prog, casters_only=True)
        view_projs = [p.projection @ p.views[0] for p in projections]

        def shadow_pass():
            atlas.fbo.use()
            atlas.fbo.clear(depth=1.0)
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE)
            for c, vp in enumerate(view_projs):
                atlas.fbo.viewport = (c * res, 0, res, res)
                depth_prog["light_view_proj"].write(gl_matrix(vp))
                caster_vao.render(moderngl.TRIANGLES, vertices=gpu_scene.caster_vertex_count)

        target = gpu_scene.camera_target()
        programs = [gpu_scene.program("csm"), gpu_scene.program("csm", {"CASCADE_INDEX": 1})]
        for prog in programs:
            self._set_uniforms(prog, gpu_scene, light, params, splits, projections)

        def camera_pass(prog=programs[0]):
            atlas.texture.use(location=0)
            target.draw(gpu_scene.vao(prog))

        total = time_passes(ctx, shadow_pass, camera_pass, repetitions)
        query = samples_query(ctx)
        with query:
            shadow_pass()
        fill = int(query.samples)
        primitive, visibility, footprint = target.read()
        camera_pass(programs[1])
        _, cascade_index, _ = target.read()
        cascade_index = np.where(primitive >= 0, cascade_index, -1).astype(np.int8)
        diagnostics = {
            "light_space": "cascades",
            "map_size": list(size),
            "cascades": count,
            "cascade_splits": [float(s) for s in splits],
            "cascade_texel_world": [float(p.texel_world) for p in projections],
            "fill_fragments_per_frame": fill,
        }
        return TechniqueResult(
            visibility=visibility,
            primitive_id=primitive,
            texel_footprint_px=footprint,
            timing=total,
            diagnostics=diagnostics,
            cascade_index=cascade_index,
        )

    @staticmethod
    def _set_uniforms(prog, gpu_scene, light, params, splits, projections) -> None:
        count = len(projections)
        pad = MAX_CASCADES - count

        def floats(values):
            return np.array(list(values) + [0.0] * pad, np.float32).tobytes()

        arrays = {
            "view_proj": gl_matrix(gpu_scene.view_proj),
            "light_view": b"".join(
                gl_matrix(m) for m in [p.views[0] for p in projections] + [np.eye(4)] * pad
            ),
            "light_proj": b"".join(
                gl_matrix(m) for m in [p.projection for p in projections] + [np.eye(4)] * pad
            ),
            "light_near": floats(p.near for p in projections),
            "light_far": floats(p.far for p in projections),
            "texel_world": floats(p.texel_world for p in projections),
            "split_near": floats(splits[:-1]),
            "split_far": floats(splits[1:]),
        }
        scalars = {
            "light_vector": tuple(-np.asarray(light.direction, np.float64)),
            "camera_forward": tuple(gpu_scene.scene.camera.basis()[0]),
            "cascade_count": count,
            "resolution": params["resolution"],
            "select_by_map": params["selection"] == "map",
            "shadow_map": 0,
        }
        # The cascade-index variant compiles out the uniforms only visibility reads.
        for name, data in arrays.items():
            if name in prog:
                prog[name].write(data)
        for name, value in scalars.items():
            if name in prog:
                prog[name].value = value
        for name in (
            "blend",
            "depth_bias",
            "slope_bias",
            "normal_offset",
            "pcf",
            "pcf_receiver_plane",
        ):
            if name in prog:
                prog[name].value = params[name]
