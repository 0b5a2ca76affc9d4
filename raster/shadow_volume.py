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

The volumes and the stencil and lighting passes are :mod:`raster.stencil_volumes`'s (shared
with ``planar_reflection``); open and non-manifold casters are described there. ``far`` picks how a volume ends: ``infinite`` extrudes to points at
infinity (``w = 0``) with an infinite-far-plane projection, used by the depth pass too so
depths match; ``clamp`` extrudes a finite distance far past the far plane and enables GL
depth clamping; ``finite`` extrudes a finite distance with the ordinary projection.
Infinite volume triangles with an edge at infinity that passes behind the eye are clipped
to the frustum's sides on the CPU first (:func:`~raster.stencil_volumes.clip_infinite_triangles`: llvmpipe drops
part of such triangles when it clips them at the near plane itself).

The fill (``stencil_fill_fragments``) counts every fragment the volumes rasterise, from a
samples-passed query with the depth test off: each one costs a stencil read-modify-write
whichever way its depth test goes. ``stencil_depth_passed_fragments`` counts those passing.
whichever way its depth test goes. ``stencil_depth_passed_fragments`` counts those passing.
Each pass (:class:`_VolumePasses`) sets the state it draws with and restores what it changed.
"""

from __future__ import annotations

import time

import moderngl
import numpy as np

from . import declarations, gl_raw
from .gpu_scene import (
    LIGHT_TYPE_CODES,
    add_pass_timings,
    gl_matrix,
    samples_query,
    set_light_uniforms,
    timed,
)
from .stencil_volumes import (
    VolumeFramebuffers,
    VolumeMesh,
    build_volumes,
    count_volumes,
    depth_stencil_texture,
    infinite_projection,
    light_unshadowed,
)
from .technique import Technique, TechniqueError, TechniqueResult

#: far=finite: extrusion length in scene diagonals. Every receiver lies within one
#: diagonal of every caster vertex, so 2 reaches past all of them with margin for a point
#: light's dark cap, which is planar between its extruded vertices and so dips a little
#: nearer than the extrusion length at its centre.
FINITE_EXTRUSION_DIAGONALS = 2.0
#: far=clamp: extrusion length in camera far distances. A caster in the view is at most
#: ``far`` from the eye, so extruding by 2 ``far`` puts the dark cap beyond the far plane
#: wherever it is in view: depth clamping holds it at depth 1 instead of clipping it away.
CLAMP_EXTRUSION_FAR_MULTIPLE = 2.0


def stencil_target(ctx, gpu_scene) -> "_StencilTarget":
    """The camera-sized depth-stencil target of ``gpu_scene`` (made once, kept alive)."""
    cam = gpu_scene.scene.camera
    return gpu_scene.target(
        ("shadow_volume", cam.width, cam.height), lambda: _StencilTarget(ctx, cam.width, cam.height)
    )


class _StencilTarget(VolumeFramebuffers):
    """Primitive ID and visibility colour targets sharing one DEPTH24_STENCIL8 texture,
    with the passes' three framebuffers over them (:class:`VolumeFramebuffers`)."""

    def __init__(self, ctx, width: int, height: int):
        self.size = (width, height)
        self.primitive = ctx.texture(self.size, 1, dtype="u4")
        self.visibility = ctx.texture(self.size, 1, dtype="f4")
        self.depth_stencil = depth_stencil_texture(ctx, self.size)
        super().__init__(ctx, [self.primitive, self.visibility], self.depth_stencil)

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
        super().release()
        for obj in (self.primitive, self.visibility, self.depth_stencil):
            obj.release()


def volume_view(scene, far_mode: str, view_proj: np.ndarray):
    """``(view_proj, extrusion distance)`` for ``far_mode``: the infinite-far projection
    and None (to infinity), or the camera's ``view_proj`` and a finite length."""
    cam = scene.camera
    if far_mode == "infinite":
        return infinite_projection(cam) @ cam.view_matrix(), None
    distance = FINITE_EXTRUSION_DIAGONALS * scene.diagonal
    if far_mode == "clamp":
        distance = max(distance, CLAMP_EXTRUSION_FAR_MULTIPLE * cam.far)
    return view_proj, distance


class _VolumePasses:
    """The depth, stencil and lighting passes of one light, each testable alone.

    Each pass binds its framebuffer and sets the state it draws with; the stencil, depth
    function and depth clamp it changes are restored when it returns.
    """

    def __init__(
        self, ctx, gpu_scene, light, method: str, far_mode: str, view_proj: np.ndarray, volumes
    ):
        self.ctx, self.method, self.far_mode = ctx, method, far_mode
        self.target = stencil_target(ctx, gpu_scene)
        self.surface_prog = gpu_scene.program("shadow_volume_surface")
        volume_prog = gpu_scene.program("shadow_volume")
        set_light_uniforms(self.surface_prog, gpu_scene, light)
        self.surface_prog["view_proj"].write(gl_matrix(view_proj))
        volume_prog["view_proj"].write(gl_matrix(view_proj))
        self.surface_vao = gpu_scene.vao(self.surface_prog)
        self.volumes = VolumeMesh(ctx, volume_prog, volumes)

    def release(self) -> None:
        self.volumes.release()

    def _depth_clamped(self, draw):
        """Run ``draw`` with GL_DEPTH_CLAMP on for far=clamp. Every pass that draws
        surfaces or caps must clip alike: with clamping only around the volumes, a
        near-clipped surface and its unclipped light cap rasterise to depths that
        differ in the last bits, and the z-fail count flickers (streaks)."""
        if self.far_mode != "clamp":
            return draw()
        self.ctx.depth_clamp_range = (0.0, 1.0)
        try:
            return draw()
        finally:
            self.ctx.depth_clamp_range = None

    def draw_volumes(self) -> None:
        self._depth_clamped(self.volumes.draw)

    def draw_surfaces(self) -> None:
        self._depth_clamped(lambda: self.surface_vao.render(moderngl.TRIANGLES))

    def depth_pass(self) -> None:
        """Depth, primitive ID and visibility 0 of every surface."""
        ctx, target = self.ctx, self.target
        target.depth_fbo.use()
        target.depth_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        self.surface_prog["lighting"].value = False
        self.draw_surfaces()

    def stencil_pass(self) -> None:
        """The volumes counted into a cleared stencil."""
        self.target.volume_fbo.use()
        gl_raw.clear_stencil(0)
        count_volumes(self.ctx, self.draw_volumes, self.method)

    def lighting_pass(self) -> None:
        """Visibility of the light where the count is 0."""
        self.target.light_fbo.use()
        light_unshadowed(self.ctx, self.surface_prog, self.draw_surfaces)

    def frame(self) -> None:
        self.depth_pass()
        self.stencil_pass()
        self.lighting_pass()

    def count_fill(self) -> tuple[int, int]:
        """Fragments the volumes rasterise (all of them: each costs a stencil update
        whether or not it passes the depth test), and those passing the depth test."""
        ctx, query = self.ctx, samples_query(self.ctx)
        self.target.volume_fbo.use()
        ctx.disable(moderngl.DEPTH_TEST)
        with query:
            self.draw_volumes()
        fill = int(query.samples)
        ctx.enable(moderngl.DEPTH_TEST)
        with query:
            self.stencil_pass()
        return fill, int(query.samples)


def _diagnostics(params: dict, distance, volumes, fill: int, depth_passed: int) -> dict:
    objects = volumes.objects
    strategies = sorted({o["strategy"] for o in objects})
    far_mode = params["far"]
    return {
        "method": params["method"],
        "silhouette": params["silhouette"],
        "far": far_mode,
        "projection": "infinite_far" if far_mode == "infinite" else "standard",
        "extrusion_distance": distance,
        "closed": all(o["closed"] for o in objects),
        "open_edges": sum(o["open_edges"] for o in objects),
        "non_manifold_edges": sum(o["non_manifold_edges"] for o in objects),
        "inconsistent_winding_edges": sum(o["inconsistent_winding_edges"] for o in objects),
        "strategy": strategies[0]
        if len(strategies) == 1
        else ("mixed: " + ", ".join(strategies) if strategies else "no casters"),
        "volume_quads": volumes.volume_quads,
        "cap_triangles": volumes.cap_triangles,
        "volume_triangles": len(volumes.vertices),
        "stencil_fill_fragments": fill,
        "stencil_depth_passed_fragments": depth_passed,
        "objects": objects,
    }


class ShadowVolume(Technique, declared=declarations.SHADOW_VOLUME):
    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        scene = gpu_scene.scene
        light = scene.lights[light_index]
        if light.type not in LIGHT_TYPE_CODES:
            raise TechniqueError(
                f"technique shadow_volume: light {light_index} is an "
                f"{light.type} light; shadow volumes need directional, spot "
                "or point lights"
            )
        view_proj, distance = volume_view(scene, params["far"], gpu_scene.view_proj)
        start = time.perf_counter()
        volumes = build_volumes(
            gpu_scene.soup,
            scene,
            light,
            params["method"],
            params["silhouette"],
            distance,
            view_proj,
        )
        build_ms = (time.perf_counter() - start) * 1e3

        passes = _VolumePasses(
            ctx, gpu_scene, light, params["method"], params["far"], view_proj, volumes
        )
        try:
            depth_time = timed(ctx, passes.depth_pass, repetitions)
            stencil_time = timed(ctx, passes.stencil_pass, repetitions)
            lighting_time = timed(ctx, passes.lighting_pass, repetitions)
            fill, depth_passed = passes.count_fill()
            total = timed(ctx, passes.frame, repetitions)
            primitive, visibility = passes.target.read()
        finally:
            passes.release()
        add_pass_timings(
            total, depth_pass=depth_time, stencil_pass=stencil_time, lighting_pass=lighting_time
        )
        total["volume_build_cpu_ms"] = build_ms
        return TechniqueResult(
            visibility=visibility,
            primitive_id=primitive,
            texel_footprint_px=None,
            timing=total,
            diagnostics=_diagnostics(params, distance, volumes, fill, depth_passed),
        )
