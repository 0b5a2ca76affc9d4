"""Every raw OpenGL call that moderngl lacks, in one place (PyOpenGL on the current context).

moderngl's depth attachments are always DEPTH_COMPONENT24 and it has no stencil API; the
functions here re-specify a moderngl texture's storage and drive the stencil state on the
context moderngl made current.
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from OpenGL import GL  # noqa: E402  (PYOPENGL_PLATFORM must be set first)
from OpenGL.raw.GL.VERSION import GL_1_0 as _raw  # noqa: E402


def respecify_depth32f(texture) -> None:
    """Give a moderngl depth texture GL_DEPTH_COMPONENT32F storage of the same size."""
    w, h = texture.size
    GL.glBindTexture(GL.GL_TEXTURE_2D, texture.glo)
    _raw.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_DEPTH_COMPONENT32F, w, h, 0,
                      GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT, None)
    GL.glBindTexture(GL.GL_TEXTURE_2D, 0)


def max_texture_size() -> int:
    return int(GL.glGetIntegerv(GL.GL_MAX_TEXTURE_SIZE))
