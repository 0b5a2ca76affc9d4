"""The ``pcss`` technique: percentage-closer soft shadows (Fernando, NVIDIA 2005).

A cube shadow map is rendered from the area light's centre (as ``shadow_map`` does for a
point light). Per pixel, the camera pass then

1. **searches for blockers**: ``blocker_samples`` taps over the region of the map where a
   caster between the light's near plane and the receiver could cover part of the light
   (radius ``light_radius * (z_receiver / near - 1)`` in the receiver's face plane, capped
   at ``max_search_texels``), averaging the depth ratio ``z_blocker / z_receiver`` of the
   taps that are closer to the light than the receiver;
2. **estimates the penumbra** by similar triangles, ``w = light_radius * (z_receiver -
   z_blocker) / z_blocker``, in scene units at the receiver;
3. **filters**: a percentage-closer filter of ``filter_samples`` taps over a disk of
   radius ``w``, clamped to ``[min_filter_texels, max_filter_texels]`` texels.

No blocker found: fully lit. The light's size comes from the scene, as the radius of the
disk with the emitter's area (rect: ``sqrt(|u x v| / pi)``; disk and sphere: their
radius), times ``light_size``. PCSS assumes a planar light parallel to the map; a cube
face that sees a rect or disk light edge-on still uses its equivalent disk. Kernels are
Vogel disks whose taps are moved onto the receiver's tangent plane along their light rays
(see ``shaders/pcss.glsl``), so ``depth_bias`` and ``slope_bias`` only have to cover the
map's own discretisation, as for ``shadow_map``.
"""

from __future__ import annotations

import math

import numpy as np

from . import declarations
from .gpu_scene import gl_matrix
from .light_depth import LightDepthMap, emitter_plane, time_passes
from .technique import Technique, TechniqueError, TechniqueResult


def equivalent_radius(light) -> float:
    """Radius of the disk with the emitter's area (rect), or the light's own radius."""
    if light.shape == "rect":
        return math.sqrt(float(np.linalg.norm(np.cross(light.u, light.v))) / math.pi)
    return float(light.radius)


class PCSS(Technique, declared=declarations.PCSS):
    """Percentage-closer soft shadows from a cube map at the area light's centre.

    Parameters (``-t pcss:key=value``)
    ----------------------------------
    resolution : int, default 1024
        Texels per cube-face side (the atlas is 3 x 2 faces).
    light_size : float, default 1.0
        Scale of the light's equivalent disk radius used for the search and penumbra.
    blocker_samples : int, default 32
        Taps of the blocker search.
    filter_samples : int, default 48
        Taps of the variable PCF.
    max_search_texels : float, default 256
        Cap of the blocker-search radius, in texels at the receiver's depth.
    min_filter_texels, max_filter_texels : float, defaults 1 and 192
        Bounds of the PCF radius, in texels at the receiver's depth.
    rotate : bool, default false
        Turn the kernels by a per-pixel angle: banding becomes noise.
    depth_bias, slope_bias : float, defaults 0.0 and 1.5
        As for ``shadow_map``.
    depth_format : str, default depth24
    """

    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        scene = gpu_scene.scene
        area = scene.lights[light_index]
        if not area.is_area:
            raise TechniqueError(
                f"technique pcss: light {light_index} is a {area.type} light; "
                "pcss needs an area light (use shadow_map for hard lights)"
            )
        depth_map = LightDepthMap(
            gpu_scene, area, self.name, params["resolution"], params["depth_format"]
        )
        camera_prog = gpu_scene.program("pcss")
        target = gpu_scene.camera_target()
        radius = equivalent_radius(area) * params["light_size"]
        self._set_uniforms(camera_prog, gpu_scene, area, depth_map, params, radius)

        def camera_pass():
            depth_map.use(location=0)
            target.draw(gpu_scene.vao(camera_prog))

        total = time_passes(ctx, depth_map.render, camera_pass, repetitions)
        primitive, visibility, footprint = target.read()
        diagnostics = {**depth_map.diagnostics(), "light_radius": radius}
        return TechniqueResult(
            visibility=visibility,
            primitive_id=primitive,
            texel_footprint_px=footprint,
            timing=total,
            diagnostics=diagnostics,
        )

    @staticmethod
    def _set_uniforms(prog, gpu_scene, light, depth_map, params, radius):
        origin = gpu_scene.soup.origin
        prog["view_proj"].write(gl_matrix(gpu_scene.view_proj))
        prog["light_centre"].value = tuple(np.asarray(light.position, np.float64) - origin)
        prog["emitter_plane"].value = emitter_plane(light, origin)
        prog["light_radius"].value = radius
        depth_map.write_uniforms(prog)
        for name in (
            "depth_bias",
            "slope_bias",
            "blocker_samples",
            "filter_samples",
            "max_search_texels",
            "min_filter_texels",
            "max_filter_texels",
        ):
            prog[name].value = params[name]
        prog["rotate_kernel"].value = params["rotate"]
