"""The ``shadow_map`` technique (Williams 1978): depth from the light, compared per pixel.

Biases, all applied on the receiver's side when it is compared (in scene units along the
light's axis, so the same numbers mean the same thing for every light type):

- ``depth_bias``: a constant, in scene units;
- ``slope_bias``: multiples of the receiver's depth slope across one texel,
  ``tan(theta) * texel size`` (theta between normal and light), capped at a slope of 10;
- ``normal_offset``: the lookup point moves along the surface normal by this many texels.

``texel_offset`` shifts the lookup by that many texels along both map axes: a deliberate
half-texel or one-texel bug (0, the default, is right) whose shadow scoring must call
misregistration.

Fault injection: ``ambient``, ``aspect_fault`` and ``light_offset`` reproduce real engines'
faults with this technique's own render, so that the diagnoses can be tested without an
outside engine. Each is off at its default and then stays out of the resolved parameters
(``omit_default``), so the case ids and renders of every configuration without it are
unchanged:

- ``ambient`` ``a``: the visibility becomes ``a + (1 - a) * visibility`` on every drawn
  pixel: a shadowed picture with ambient light, whose umbra is faint (reads ``a``);
- ``aspect_fault``: the map is drawn with the light's projection at the window's aspect
  ratio (its x axis squeezed by ``height / width``) and looked up at aspect 1: the engine
  that builds its shadow camera from the window's aspect. A receiver at light-space ``x``
  reads the occluders at ``x * width / height``: shadows shrink towards the map's centre
  line along its x axis, leaving straight-edged false-lit and false-shadow regions;
- ``light_offset`` ``s`` (scene units): the map is drawn from the light moved by ``s``
  along the map's horizontal axis (the light view's x axis; a point light's first cube
  face's), and looked up from the light where it is: a light placed wrongly, or a map
  whose lookup matrix is not the one it was drawn with (a stale shadow matrix). A
  directional light's shadows move by ``-s`` along that axis (``s / texel_world`` texels).

``pcf`` averages the binary test over a ``pcf x pcf`` block of texels (1 = none).
``cull`` selects which faces are drawn into the map: ``none``; ``front`` culls front faces
(the "back faces only" acne fix, which misses single-sided casters facing the light);
``back`` culls back faces.

Area lights (soft shadows) are projected from their centre, as a point light (cube map);
``pcf`` is then the only softening. Pixels behind a one-sided emitter's plane receive
nothing.
"""

from __future__ import annotations

import numpy as np

from . import declarations
from .gpu_scene import LIGHT_TYPE_CODES, gl_matrix, set_light_uniforms
from .light_depth import LightDepthMap, emitter_plane, point_proxy, time_passes
from .technique import Technique, TechniqueError, TechniqueResult


def prepare_shadow_map(
    gpu_scene, light_index: int, params: dict, camera_prog, technique: str = "shadow_map"
) -> LightDepthMap:
    """Fit light ``light_index``'s depth map and set every uniform of ``camera_prog`` (a
    program of ``shadow_map.glsl``) from ``params`` (shadow_map's parameters).

    Raises
    ------
    TechniqueError
        When the map does not fit this GL's largest texture (named after ``technique``).
    """
    light = gpu_scene.scene.lights[light_index]
    depth_map = LightDepthMap(
        gpu_scene,
        light,
        technique,
        params["resolution"],
        params["depth_format"],
        params["cull"],
        params.get("fit", "scene"),
        params.get("stabilize", False),
    )
    prog = camera_prog
    prog["view_proj"].write(gl_matrix(gpu_scene.camera_view_proj(params["camera_depth"])))
    set_light_uniforms(prog, gpu_scene, depth_map.light)
    depth_map.write_uniforms(prog)
    prog["emitter_plane"].value = emitter_plane(light, gpu_scene.soup.origin)
    for name in ("depth_bias", "slope_bias", "normal_offset", "pcf", "pcf_receiver_plane"):
        if name in prog:  # a variant of the shader (vsm) may not read every one
            prog[name].value = params[name]
    if "texel_offset" in prog:  # techniques sharing the shader without it look up right
        prog["texel_offset"].value = params.get("texel_offset", 0.0)
    return depth_map


def inject_map_faults(depth_map: LightDepthMap, gpu_scene, params: dict) -> dict:
    """Apply ``aspect_fault`` and ``light_offset`` to the matrices ``depth_map`` is drawn
    with (never to those it is looked up with); returns the faults injected (empty: the
    map is drawn as it would be without them)."""
    aspect_fault = params.get("aspect_fault", False)
    offset = params.get("light_offset", 0.0)
    if not aspect_fault and offset == 0.0:
        return {}
    proj, faults = depth_map.projection, {}
    squeeze = np.eye(4)
    if aspect_fault:
        camera = gpu_scene.scene.camera
        squeeze[0, 0] = camera.height / camera.width  # clip x of a projection at aspect w / h
        faults["aspect_fault"] = camera.width / camera.height
    move = np.eye(4)
    if offset != 0.0:
        right = proj.views[0][0, :3]  # the light view's x axis, world (camera-relative) frame
        move[:3, 3] = -offset * right  # drawn from the light moved by offset * right
        faults["light_offset"] = [float(v) for v in offset * right]
    depth_map.face_view_proj = [squeeze @ proj.projection @ view @ move for view in proj.views]
    return faults


def add_ambient(visibility: np.ndarray, primitive: np.ndarray, ambient: float) -> np.ndarray:
    """``ambient + (1 - ambient) * visibility`` where something was drawn."""
    if ambient == 0.0:
        return visibility
    lit = np.float32(ambient) + np.float32(1.0 - ambient) * visibility
    return np.where(primitive >= 0, lit, visibility).astype(np.float32)


class ShadowMap(Technique, declared=declarations.SHADOW_MAP):
    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        scene = gpu_scene.scene
        light = point_proxy(scene.lights[light_index])
        if light.type not in LIGHT_TYPE_CODES:
            raise TechniqueError(
                f"technique shadow_map: light {light_index} is an {light.type} "
                "light; shadow maps need directional, spot or point lights"
            )
        camera_prog = gpu_scene.program("shadow_map")
        target = gpu_scene.camera_target(params["camera_depth"])
        depth_map = prepare_shadow_map(gpu_scene, light_index, params, camera_prog)
        faults = inject_map_faults(depth_map, gpu_scene, params)

        def camera_pass():
            depth_map.use(location=0)
            target.draw(gpu_scene.vao(camera_prog))

        total = time_passes(ctx, depth_map.render, camera_pass, repetitions)
        fill = depth_map.fill_fragments()  # shadow-pass fragments that passed the depth test
        primitive, visibility, footprint = target.read()
        ambient = params.get("ambient", 0.0)
        visibility = add_ambient(visibility, primitive, ambient)
        if ambient != 0.0:
            faults["ambient"] = ambient
        proj = depth_map.projection
        # The map's projection, for scoring its shadow's misregistration in texels
        # (shadowproof.harness.scoring.light_texels reads this record).
        light_projection = {
            "views": proj.views.tolist(),
            "projection": proj.projection.tolist(),
            "tiles": [list(t) for t in proj.tiles],
            "resolution": depth_map.resolution,
        }
        diagnostics = {
            **depth_map.diagnostics(),
            "fill_fragments_per_frame": fill,
            "light_projection": light_projection,
        }
        if faults:  # only where a fault was injected: other cases' diagnostics are unchanged
            diagnostics["injected_faults"] = faults
        return TechniqueResult(
            visibility=visibility,
            primitive_id=primitive,
            texel_footprint_px=footprint,
            timing=total,
            diagnostics=diagnostics,
        )
