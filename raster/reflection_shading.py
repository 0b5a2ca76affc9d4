"""How the ``planar_reflection`` technique shades its views (:mod:`raster.planar_reflection`):
``shadows = shadow_map`` or ``none`` (``_MapShading``: the shadow map, or an empty one) and
``shadows = shadow_volume`` (``_VolumeShading``: z-fail volumes counted in each view's own
stencil), both with the passes of :class:`ReflectionShading`.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import moderngl

from . import gl_raw
from .gpu_scene import set_light_uniforms
from .programs import load_program
from .shadow_map import ShadowMap, prepare_shadow_map
from .stencil_volumes import VolumeMesh, build_volumes, count_volumes, light_unshadowed

#: shadows = shadow_volume: the shadow_volume technique's defaults (z-fail, silhouette edges,
#: extruded to infinity), the robust combination.
VOLUME_METHOD = "zfail"
VOLUME_SILHOUETTE = True

#: shadows = shadow_volume, method = stencil: the stencil bit that marks the mirror being
#: drawn; the seven bits below count its reflection's shadow volumes (modulo 128: a point
#: inside exactly 128 volumes would read as lit, far beyond any scene's nesting).
MIRROR_STENCIL_BIT = 0x80
VOLUME_COUNT_BITS = 0x7F


class ReflectionShading(Protocol):
    """The passes a shading strategy draws for the reflection methods
    (:mod:`raster.reflection_methods`); ``m`` is a :class:`~raster.mirror_geometry.MirrorPlane`
    and ``k`` its index in the frame's mirrors."""

    def release(self) -> None:
        """Release what the strategy made for this render (not the cached programs)."""

    def shadow_pass(self) -> None:
        """The shadow pass alone, as the technique times it."""

    def frame_shadow_pass(self) -> None:
        """What a whole frame draws before its views (the shadow pass, or nothing)."""

    def begin(self) -> None:
        """GL state every view of a frame shares."""

    def mask_ref(self, k: int) -> int:
        """The stencil reference value of mirror ``k``'s mask (method = stencil)."""

    def reflection_in_mask(self, m, k: int) -> None:
        """Mirror ``m``'s reflection where the stencil holds its mask (method = stencil)."""

    def mirror_surface(self, m, k: int) -> None:
        """The mirror over its reflection at its own depth, inside its mask (method =
        stencil)."""

    def camera_view(self) -> None:
        """The unmirrored scene into the visible surface's attachments."""

    def mirror_texture(self, m, k: int, texture) -> None:
        """Mirror ``m``'s reflection into its texture (method = texture)."""

    def diagnostics(self) -> dict:
        """What the technique reports of the strategy."""


class _PassFramebuffers(NamedTuple):
    """Where one view's shadow-volume passes draw: depth pass, volume count, lighting."""

    depth_fbo: object
    volume_fbo: object
    light_fbo: object


class _MapShading:
    """shadows = shadow_map or none: every view shaded by the ``shadow_map`` program with
    the light's depth map (an empty map for none)."""

    def __init__(self, ctx, gpu_scene, views, target, *, technique, light_index, params):
        self.ctx, self.views, self.target, self.shadows = ctx, views, target, params["shadows"]
        # A program of its own: the mirrored passes change uniforms that shadow_map leaves at 0.
        self.program = gpu_scene.target(
            ("planar_reflection", "shadow_map_program"), lambda: load_program(ctx, "shadow_map")
        )
        map_params = ShadowMap.resolve_params({"resolution": params["shadow_resolution"]})
        self.prepared = prepare_shadow_map(
            gpu_scene, light_index, map_params, self.program, technique=technique
        )
        self.vao = gpu_scene.vao(self.program)
        self.views.set(self.program)

    def release(self) -> None:
        pass

    def shadow_pass(self) -> None:
        if self.shadows == "none":
            self.prepared.fbo.use()
            self.prepared.fbo.clear(depth=1.0)  # an empty map: everything facing the light is lit
        else:
            self.prepared.render()

    frame_shadow_pass = shadow_pass

    def begin(self) -> None:
        """State every view of a frame shares: the map on unit 0, no culling."""
        self.prepared.use(location=0)
        self.ctx.disable(moderngl.CULL_FACE)

    def mask_ref(self, k: int) -> int:
        return k + 1  # one reference value per mirror

    def reflection_in_mask(self, m, k) -> None:
        """Mirror ``m``'s reflection where the stencil holds its mask."""
        self.target.reflect_fbo.use()
        self.ctx.enable(moderngl.DEPTH_TEST)
        gl_raw.enable_stencil("equal", self.mask_ref(k), write_mask=0)
        try:
            self.views.surfaces(self.program, self.vao, self.views.all_but(m), m, k)
        finally:
            gl_raw.disable_stencil()

    def mirror_surface(self, m, k) -> None:
        """The mirror over its reflection, at its own depth, inside its mask."""
        self.target.main_fbo.use()
        gl_raw.enable_stencil("equal", self.mask_ref(k), write_mask=0)
        self.ctx.depth_func = "1"
        try:
            self.views.draw(self.program, self.vao, [(m.first, m.count)])
        finally:
            self.ctx.depth_func = "<"
            gl_raw.disable_stencil()

    def camera_view(self) -> None:
        """The unmirrored scene into the visible surface's attachments."""
        self.target.main_fbo.use()
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.prepared.use(location=0)
        self.views.surfaces(self.program, self.vao, self.views.everything)

    def mirror_texture(self, m, k, texture) -> None:
        """Mirror ``m``'s reflection into its cleared texture (method = texture)."""
        texture.fbo.use()
        texture.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.views.surfaces(self.program, self.vao, self.views.all_but(m), m, k)

    def diagnostics(self) -> dict:
        return {"map_size": list(self.prepared.size)}


class _VolumeShading:
    """shadows = shadow_volume: each view counts its own z-fail volumes into a stencil and
    is lit where the count is zero (:mod:`raster.stencil_volumes`), all surfaces with the
    shadow_volume technique's surface program and the infinite-far projection."""

    def __init__(self, ctx, gpu_scene, light, views, target):
        self.ctx, self.views, self.target = ctx, views, target
        self.program = gpu_scene.target(
            ("planar_reflection", "shadow_volume_surface_program"),
            lambda: load_program(ctx, "shadow_volume_surface"),
        )
        set_light_uniforms(self.program, gpu_scene, light)
        self.vao = gpu_scene.vao(self.program)
        # Its own instance: the mirrored passes set a clip plane the technique leaves at 0.
        self.volume_prog = gpu_scene.target(
            ("planar_reflection", "shadow_volume_program"),
            lambda: load_program(ctx, "shadow_volume"),
        )
        # One set per view: the CPU clip of infinite triangles is the view's own.
        view_projs = [views.view_proj, *views.mirrored_vp]
        self.meshes = []
        try:
            for vp in view_projs:
                volumes = build_volumes(
                    gpu_scene.soup,
                    gpu_scene.scene,
                    light,
                    VOLUME_METHOD,
                    VOLUME_SILHOUETTE,
                    None,
                    vp,
                )
                self.meshes.append(VolumeMesh(ctx, self.volume_prog, volumes))
        except BaseException:
            self.release()
            raise
        self.main = _PassFramebuffers(target.main_depth_fbo, target.mask_fbo, target.main_light_fbo)
        self.reflected = _PassFramebuffers(
            target.reflect_depth_fbo, target.mask_fbo, target.reflect_light_fbo
        )
        self.program["lighting"].value = False
        self.views.set(self.program)

    def release(self) -> None:
        for mesh in self.meshes:
            mesh.release()

    def count(self, m=None, k=None, masked: bool = False) -> None:
        """The volumes of the camera's view (``m`` None) or of mirror ``m`` into the bound
        framebuffer's stencil; ``masked``: only where the mirror bit is set, in the count
        bits.

        Mirrored volumes are clipped at the mirror's plane like the mirrored surfaces
        (with ``clip``): a light cap must be clipped as the surface it lies on, or the two
        rasterise to depths a bit apart and the cap shadows its own surface. What this
        removes lies in front of the mirror, hence of every reflected point, where z-fail
        counts nothing.
        """
        self.views.set(self.volume_prog, m, k)
        mesh = self.meshes[0 if m is None else k + 1]
        try:
            if masked:
                count_volumes(
                    self.ctx,
                    mesh.draw,
                    VOLUME_METHOD,
                    mask_bit=MIRROR_STENCIL_BIT,
                    count_bits=VOLUME_COUNT_BITS,
                )
            else:
                count_volumes(self.ctx, mesh.draw, VOLUME_METHOD)
        finally:
            self.views.set(self.volume_prog)

    def lit(self, fbo, ranges, m=None, k=None, stencil_ref: int = 0) -> None:
        """The lighting pass of one view into ``fbo`` where the stencil equals ``stencil_ref``."""
        fbo.use()
        self.views.set(self.program, m, k)
        try:
            light_unshadowed(
                self.ctx,
                self.program,
                lambda: self.views.draw(self.program, self.vao, ranges),
                stencil_ref=stencil_ref,
            )
        finally:
            self.views.set(self.program)

    def depth(self, fbo, ranges, m=None, k=None, in_mask: bool = False) -> None:
        """The depth pass of one view (visibility 0); ``in_mask``: inside the mirror mask."""
        fbo.use()
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.disable(moderngl.CULL_FACE)
        self.program["lighting"].value = False
        if in_mask:
            gl_raw.enable_stencil(
                "equal", MIRROR_STENCIL_BIT, write_mask=0, read_mask=MIRROR_STENCIL_BIT
            )
        try:
            self.views.surfaces(self.program, self.vao, ranges, m, k)
        finally:
            if in_mask:
                gl_raw.disable_stencil()

    def unmasked_view(self, fbos: _PassFramebuffers, ranges, m=None, k=None) -> None:
        """Depth, a cleared stencil's volume count and lighting of one whole view."""
        self.depth(fbos.depth_fbo, ranges, m, k)
        fbos.volume_fbo.use()
        gl_raw.clear_stencil(0)
        self.count(m, k)
        self.lit(fbos.light_fbo, ranges, m, k)

    def shadow_pass(self) -> None:
        """The camera's volumes alone (what a shadow pass costs with shadow volumes)."""
        self.target.mask_fbo.use()
        gl_raw.clear_stencil(0)
        self.count()

    def frame_shadow_pass(self) -> None:
        """Nothing: each view counts its own volumes."""

    def begin(self) -> None:
        self.ctx.disable(moderngl.CULL_FACE)

    def mask_ref(self, k: int) -> int:
        return MIRROR_STENCIL_BIT  # the count bits are zeroed with the mask

    def reflection_in_mask(self, m, k) -> None:
        """Depth, masked volume count and lighting of mirror ``m``'s reflection."""
        ranges = self.views.all_but(m)
        self.depth(self.reflected.depth_fbo, ranges, m, k, in_mask=True)
        self.reflected.volume_fbo.use()
        self.count(m, k, masked=True)
        self.lit(self.reflected.light_fbo, ranges, m, k, stencil_ref=MIRROR_STENCIL_BIT)

    def mirror_surface(self, m, k) -> None:
        """The mirror at its own depth inside its mask; the mask is cleared with it."""
        self.main.depth_fbo.use()
        self.ctx.depth_func = "1"
        gl_raw.enable_stencil(
            "equal",
            MIRROR_STENCIL_BIT,
            front=("keep", "zero", "zero"),
            read_mask=MIRROR_STENCIL_BIT,
        )
        try:
            self.views.draw(self.program, self.vao, [(m.first, m.count)])
        finally:
            gl_raw.disable_stencil()
            self.ctx.depth_func = "<"

    def camera_view(self) -> None:
        self.unmasked_view(self.main, self.views.everything)

    def mirror_texture(self, m, k, texture) -> None:
        texture.fbo.use()
        texture.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.unmasked_view(
            _PassFramebuffers(texture.depth_fbo, texture.volume_fbo, texture.light_fbo),
            self.views.all_but(m),
            m,
            k,
        )

    def diagnostics(self) -> dict:
        return {
            "map_size": None,
            "volume_method": VOLUME_METHOD,
            "volume_silhouette": VOLUME_SILHOUETTE,
            "projection": "infinite_far",
            "volume_triangles": [len(mesh.volumes.vertices) for mesh in self.meshes],
        }
