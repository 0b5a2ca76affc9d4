"""Where the ``planar_reflection`` technique draws (:mod:`raster.planar_reflection`): the
camera-sized target of the visible and the reflected surface, a mirror's texture for
``method = texture``, and the camera's and each mirror's view (view-projection, eye, user
clip plane, front face) with drawing the scene's triangles by ranges in either.
"""

from __future__ import annotations

import moderngl
import numpy as np

from . import gl_raw
from .gpu_scene import gl_matrix
from .mirror_geometry import oblique_projection

#: GL_CLIP_DISTANCE0: moderngl has no name for it (``ctx.enable_direct`` takes the enum).
GL_CLIP_DISTANCE0 = 0x3000


def _texture(ctx, size, dtype):
    texture = ctx.texture(size, 1, dtype=dtype)
    texture.filter = (moderngl.NEAREST, moderngl.NEAREST)  # integer IDs: never filtered
    return texture


def _read(texture, size, dtype) -> np.ndarray:
    w, h = size
    return np.frombuffer(texture.read(), dtype=dtype).reshape(h, w)[::-1].copy()


class _ReflectionTarget:
    """The camera-sized target: the visible surface (primitive ID, visibility, footprint),
    what the mirrors show (the same three, reflected), one DEPTH24_STENCIL8 for all.

    ``main_fbo`` and ``reflect_fbo`` write depth; ``mask_fbo`` (no colour) writes neither.
    ``shadows = shadow_volume`` draws with the shadow_volume surface program, which writes
    primitive ID and visibility only: ``main_depth_fbo`` and ``reflect_depth_fbo`` hold those
    two and write depth, ``main_light_fbo`` and ``reflect_light_fbo`` the same without depth.
    """

    def __init__(self, ctx, width: int, height: int):
        self.size = size = (width, height)
        self.visible = [
            _texture(ctx, size, "u4"),
            _texture(ctx, size, "f4"),
            _texture(ctx, size, "f4"),
        ]
        self.reflected = [
            _texture(ctx, size, "u4"),
            _texture(ctx, size, "f4"),
            _texture(ctx, size, "f4"),
        ]
        self.depth_stencil = ctx.depth_texture(size)
        gl_raw.respecify_depth24_stencil8(self.depth_stencil)
        self.main_fbo = ctx.framebuffer(self.visible, self.depth_stencil)
        self.reflect_fbo = ctx.framebuffer(self.reflected, self.depth_stencil)
        self.mask_fbo = ctx.framebuffer(depth_attachment=self.depth_stencil)
        self.main_depth_fbo = ctx.framebuffer(self.visible[:2], self.depth_stencil)
        self.main_light_fbo = ctx.framebuffer(self.visible[:2], self.depth_stencil)
        self.reflect_depth_fbo = ctx.framebuffer(self.reflected[:2], self.depth_stencil)
        self.reflect_light_fbo = ctx.framebuffer(self.reflected[:2], self.depth_stencil)
        self._fbos = (
            self.main_fbo,
            self.reflect_fbo,
            self.mask_fbo,
            self.main_depth_fbo,
            self.main_light_fbo,
            self.reflect_depth_fbo,
            self.reflect_light_fbo,
        )
        for fbo in self._fbos:
            gl_raw.attach_depth_stencil(fbo, self.depth_stencil)
        for fbo in (self.mask_fbo, self.main_light_fbo, self.reflect_light_fbo):
            fbo.depth_mask = False

    def clear(self):
        """Clear both sets of attachments, the shared depth and the stencil; leaves
        ``reflect_fbo`` bound."""
        for fbo in (self.main_fbo, self.reflect_fbo):
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        gl_raw.clear_stencil(0)

    def read(self):
        """``(visible, reflected)``: each ``(primitive_id, visibility, footprint)``, row 0 on
        top, primitive ID -1 where nothing was drawn."""

        def triple(textures):
            prim = _read(textures[0], self.size, np.uint32).astype(np.int64) - 1
            return (
                prim.astype(np.int32),
                _read(textures[1], self.size, np.float32),
                _read(textures[2], self.size, np.float32),
            )

        return triple(self.visible), triple(self.reflected)

    def read_stencil(self) -> np.ndarray:
        return gl_raw.read_stencil(self.mask_fbo, self.size)

    def release(self):
        for obj in (*self._fbos, *self.visible, *self.reflected, self.depth_stencil):
            obj.release()


class _MirrorTexture:
    """method=texture: one mirror's reflection, rendered from the mirrored camera.

    With ``stencil`` (shadows = shadow_volume) its depth is a DEPTH24_STENCIL8 texture, with
    the shadow-volume passes' framebuffers over it: ``depth_fbo`` (primitive ID and
    visibility, writes depth), ``volume_fbo`` (no colour, no depth writes), ``light_fbo``
    (primitive ID and visibility, no depth writes).
    """

    def __init__(self, ctx, width: int, height: int, stencil: bool = False):
        size = (width, height)
        self.textures = [
            _texture(ctx, size, "u4"),
            _texture(ctx, size, "f4"),
            _texture(ctx, size, "f4"),
        ]
        self.extra = []
        if stencil:
            self.depth = ctx.depth_texture(size)
            gl_raw.respecify_depth24_stencil8(self.depth)
            self.fbo = ctx.framebuffer(self.textures, self.depth)
            self.depth_fbo = ctx.framebuffer(self.textures[:2], self.depth)
            self.volume_fbo = ctx.framebuffer(depth_attachment=self.depth)
            self.light_fbo = ctx.framebuffer(self.textures[:2], self.depth)
            self.extra = [self.depth_fbo, self.volume_fbo, self.light_fbo]
            for fbo in (self.fbo, *self.extra):
                gl_raw.attach_depth_stencil(fbo, self.depth)
            self.volume_fbo.depth_mask = False
            self.light_fbo.depth_mask = False
        else:
            self.depth = ctx.depth_renderbuffer(size)
            self.fbo = ctx.framebuffer(self.textures, self.depth)

    def release(self):
        for obj in (self.fbo, *self.extra, *self.textures, self.depth):
            obj.release()


class _Views:
    """The camera's view and each mirror's reflected view of one render, and drawing the
    scene's triangles by ranges in either.

    ``mirrored_vp[k]`` is mirror ``k``'s view-projection: ``VP M``, or with the texture
    method's oblique near plane ``P_oblique V M``.
    """

    def __init__(
        self, ctx, cam, mirrors, view_proj, *, clip: bool, user_clip_method: bool, triangles: int
    ):
        self.ctx, self.mirrors, self.view_proj = ctx, mirrors, view_proj
        self.clip, self.user_clip_method = clip, user_clip_method
        self.triangles = triangles
        self.everything = [(0, triangles)]
        self.mirrored_vp = [self._mirrored_view_proj(cam, m) for m in mirrors]

    def _mirrored_view_proj(self, cam, m):
        if not self.user_clip_method and self.clip:
            view = cam.view_matrix() @ m.reflection
            plane_eye = np.linalg.inv(view).T @ m.plane
            return oblique_projection(cam.projection_matrix(), plane_eye) @ view
        return self.view_proj @ m.reflection

    def all_but(self, m):
        end = m.first + m.count
        return [(0, m.first), (end, self.triangles - end)]

    def set(self, program, m=None, k=None) -> None:
        """``program`` and the GL state for the camera (``m`` None) or mirror ``m``'s
        reflection (index ``k``): view-projection, eye, user clip plane, front face."""
        mirrored = m is not None
        program["view_proj"].write(gl_matrix(self.mirrored_vp[k] if mirrored else self.view_proj))
        if "eye" in program:
            program["eye"].value = tuple(m.mirrored_eye) if mirrored else (0.0, 0.0, 0.0)
        user_clip = mirrored and self.clip and self.user_clip_method
        program["clip_plane"].value = tuple(m.plane) if user_clip else (0.0, 0.0, 0.0, 0.0)
        (self.ctx.enable_direct if user_clip else self.ctx.disable_direct)(GL_CLIP_DISTANCE0)
        self.ctx.front_face = "cw" if mirrored else "ccw"  # M turns the winding inside out

    @staticmethod
    def draw(program, vertex_array, ranges) -> None:
        for first, count in ranges:
            if count:
                program["primitive_base"].value = first
                vertex_array.render(moderngl.TRIANGLES, vertices=3 * count, first=3 * first)
        program["primitive_base"].value = 0

    def surfaces(self, program, vertex_array, ranges, m=None, k=None) -> None:
        """``ranges`` drawn in one view; the camera's view is set again afterwards."""
        self.set(program, m, k)
        try:
            self.draw(program, vertex_array, ranges)
        finally:
            self.set(program)
