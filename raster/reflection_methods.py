"""The two methods of the ``planar_reflection`` technique (:mod:`raster.planar_reflection`),
behind :class:`ReflectionMethod`: ``method = stencil`` (``_StencilMethod``: the mirrored
scene masked by the stencil) and ``method = texture`` (``_TextureMethod``: the mirrored
camera rendered to a texture projected onto the mirror). Both shade through a
:class:`~raster.reflection_shading.ReflectionShading`.
"""

from __future__ import annotations

from typing import Protocol

import moderngl

from . import gl_raw
from .gpu_scene import gl_matrix
from .reflection_shading import ReflectionShading
from .reflection_views import _MirrorTexture


class ReflectionMethod(Protocol):
    """How a frame's mirrors are drawn."""

    def reflections(self) -> None:
        """The reflection passes alone (the technique times them as ``reflection_passes``)."""

    def frame(self) -> None:
        """A whole frame: shadow pass, reflections and the unmirrored scene."""


def _mask_pass(ctx, gpu_scene, target, views, m, ref: int) -> None:
    """Mirror ``m``'s triangles into the stencil as ``ref``: no colour, no depth writes,
    depth test off."""
    depth_prog = gpu_scene.program("depth_only")
    depth_prog["light_view_proj"].write(gl_matrix(views.view_proj))
    target.mask_fbo.use()
    ctx.disable(moderngl.DEPTH_TEST)
    gl_raw.enable_stencil("always", ref, front=("keep", "keep", "replace"))
    try:
        gpu_scene.vao(depth_prog).render(
            moderngl.TRIANGLES, vertices=3 * m.count, first=3 * m.first
        )
    finally:
        gl_raw.disable_stencil()


class _StencilMethod:
    """method = stencil, per mirror farthest first: mask, reflection inside the mask, the
    mirror's surface over it; then the unmirrored scene."""

    def __init__(self, ctx, gpu_scene, views, target, shading: ReflectionShading):
        self.ctx, self.gpu_scene, self.views = ctx, gpu_scene, views
        self.target, self.shading = target, shading

    def reflections(self) -> None:
        self.target.clear()
        self.shading.begin()
        for k, m in enumerate(self.views.mirrors):
            _mask_pass(
                self.ctx, self.gpu_scene, self.target, self.views, m, self.shading.mask_ref(k)
            )
            self.shading.reflection_in_mask(m, k)
            self.shading.mirror_surface(m, k)

    def frame(self) -> None:
        self.shading.frame_shadow_pass()
        self.reflections()
        self.shading.camera_view()


class _TextureMethod:
    """method = texture: each mirror's reflection from the mirrored camera into a texture,
    the unmirrored scene, then the textures projected onto the mirrors' pixels."""

    def __init__(self, ctx, gpu_scene, views, target, shading: ReflectionShading, *, stencil: bool):
        self.ctx, self.views, self.target, self.shading = ctx, views, target, shading
        size = target.size
        self.textures = [
            gpu_scene.target(
                ("planar_reflection", "texture", k, size, stencil),
                lambda: _MirrorTexture(ctx, *size, stencil=stencil),
            )
            for k in range(len(views.mirrors))
        ]
        self.project_prog = gpu_scene.program("planar_reflection")
        self.project_vao = gpu_scene.vao(self.project_prog)

    def mirror_textures(self) -> None:
        self.shading.begin()
        self.ctx.enable(moderngl.DEPTH_TEST)
        for k, (m, texture) in enumerate(zip(self.views.mirrors, self.textures)):
            self.shading.mirror_texture(m, k, texture)
        self.target.reflect_fbo.use()
        self.target.reflect_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)

    def scene(self) -> None:
        self.target.main_fbo.use()
        self.target.main_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.shading.camera_view()

    def project(self) -> None:
        """Each mirror's texture onto its own pixels (projective texture coordinates)."""
        ctx, prog, target = self.ctx, self.project_prog, self.target
        target.reflect_fbo.use()
        ctx.disable(moderngl.DEPTH_TEST)
        prog["view_proj"].write(gl_matrix(self.views.view_proj))
        target.visible[0].use(location=1)
        for unit, name in enumerate(
            (
                "visible_primitive",
                "reflected_primitive",
                "reflected_visibility",
                "reflected_footprint",
            ),
            1,
        ):
            prog[name].value = unit
        for k, (m, texture) in enumerate(zip(self.views.mirrors, self.textures)):
            for unit, tex in enumerate(texture.textures, 2):
                tex.use(location=unit)
            prog["texture_view_proj"].write(gl_matrix(self.views.mirrored_vp[k]))
            prog["primitive_base"].value = m.first
            self.project_vao.render(moderngl.TRIANGLES, vertices=3 * m.count, first=3 * m.first)
        ctx.enable(moderngl.DEPTH_TEST)

    def reflections(self) -> None:
        self.mirror_textures()
        self.project()

    def frame(self) -> None:
        self.shading.frame_shadow_pass()
        self.mirror_textures()
        self.scene()
        self.project()
