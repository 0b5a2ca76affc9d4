"""Every raw OpenGL call that moderngl lacks, in one place (PyOpenGL on the current context).

moderngl's depth attachments are always DEPTH_COMPONENT24, it has no stencil API, and it
reads timer queries 32 bits wide; the functions here re-specify a moderngl texture's
storage, drive the stencil state and read timer queries 64 bits wide on the context
moderngl made current.

PyOpenGL is imported on the first call, not with this module: it picks its platform from
``PYOPENGL_PLATFORM`` when imported, which :func:`raster.context.get_context` sets (EGL)
when it makes the context.
"""

from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=1)
def _gl():
    """``(OpenGL.GL, the raw GL 1.0 entry points)``, imported on first use."""
    from OpenGL import GL
    from OpenGL.raw.GL.VERSION import GL_1_0 as raw

    return GL, raw


def respecify_depth32f(texture) -> None:
    """Give a moderngl depth texture GL_DEPTH_COMPONENT32F storage of the same size."""
    GL, _raw = _gl()
    w, h = texture.size
    GL.glBindTexture(GL.GL_TEXTURE_2D, texture.glo)
    _raw.glTexImage2D(
        GL.GL_TEXTURE_2D,
        0,
        GL.GL_DEPTH_COMPONENT32F,
        w,
        h,
        0,
        GL.GL_DEPTH_COMPONENT,
        GL.GL_FLOAT,
        None,
    )
    GL.glBindTexture(GL.GL_TEXTURE_2D, 0)


def max_texture_size() -> int:
    GL = _gl()[0]
    return int(GL.glGetIntegerv(GL.GL_MAX_TEXTURE_SIZE))


# --- Stencil (shadow volumes) -------------------------------------------------------------

#: Stencil operations by name, as the shadow-volume passes ask for them (GL enum names).
STENCIL_OPS = {
    "keep": "GL_KEEP",
    "zero": "GL_ZERO",
    "replace": "GL_REPLACE",
    "incr_wrap": "GL_INCR_WRAP",
    "decr_wrap": "GL_DECR_WRAP",
}
#: Stencil comparison functions by name (GL enum names).
STENCIL_FUNCS = {
    "always": "GL_ALWAYS",
    "never": "GL_NEVER",
    "equal": "GL_EQUAL",
    "notequal": "GL_NOTEQUAL",
    "less": "GL_LESS",
    "greater": "GL_GREATER",
}
#: All 8 bits of a DEPTH24_STENCIL8 stencil: counts wrap modulo 256.
STENCIL_ALL_BITS = 0xFF


class FramebufferIncompleteError(RuntimeError):
    """A framebuffer built here is not complete; the message gives GL's status code."""


def respecify_depth24_stencil8(texture) -> None:
    """Give a moderngl depth texture GL_DEPTH24_STENCIL8 storage of the same size.

    The wrapped ``glTexImage2D`` rejects ``GL_UNSIGNED_INT_24_8``; the raw entry point
    takes it (platform notes).
    """
    GL, _raw = _gl()
    w, h = texture.size
    GL.glBindTexture(GL.GL_TEXTURE_2D, texture.glo)
    _raw.glTexImage2D(
        GL.GL_TEXTURE_2D,
        0,
        GL.GL_DEPTH24_STENCIL8,
        w,
        h,
        0,
        GL.GL_DEPTH_STENCIL,
        GL.GL_UNSIGNED_INT_24_8,
        None,
    )
    GL.glBindTexture(GL.GL_TEXTURE_2D, 0)


def attach_depth_stencil(fbo, texture) -> None:
    """Attach a DEPTH24_STENCIL8 ``texture`` to moderngl framebuffer ``fbo`` at
    GL_DEPTH_STENCIL_ATTACHMENT (moderngl attaches depth textures at depth only).

    Raises
    ------
    FramebufferIncompleteError
        When GL reports the framebuffer incomplete afterwards.
    """
    GL = _gl()[0]
    previous = int(GL.glGetIntegerv(GL.GL_DRAW_FRAMEBUFFER_BINDING))
    GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fbo.glo)
    try:
        GL.glFramebufferTexture2D(
            GL.GL_FRAMEBUFFER, GL.GL_DEPTH_STENCIL_ATTACHMENT, GL.GL_TEXTURE_2D, texture.glo, 0
        )
        status = int(GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER))
    finally:
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, previous)
    if status != GL.GL_FRAMEBUFFER_COMPLETE:
        raise FramebufferIncompleteError(
            f"depth-stencil framebuffer incomplete (status 0x{status:04x})"
        )


def clear_stencil(value: int = 0) -> None:
    """Clear the stencil of the bound framebuffer to ``value`` (all bits writable)."""
    GL = _gl()[0]
    GL.glStencilMask(STENCIL_ALL_BITS)
    GL.glClearStencil(int(value))
    GL.glClear(GL.GL_STENCIL_BUFFER_BIT)


def enable_stencil(
    func: str = "always",
    ref: int = 0,
    write_mask: int = STENCIL_ALL_BITS,
    front: tuple[str, str, str] = ("keep", "keep", "keep"),
    back: tuple[str, str, str] | None = None,
    read_mask: int = STENCIL_ALL_BITS,
) -> None:
    """Enable the stencil test with two-sided operations.

    Parameters
    ----------
    func, ref
        Comparison (a key of ``STENCIL_FUNCS``) of ``ref & read_mask`` against the stored
        value ``& read_mask``.
    write_mask : int
        Stencil bits the operations may change.
    front, back : (stencil_fail, depth_fail, depth_pass), keys of ``STENCIL_OPS``
        Operations for front- and back-facing fragments; ``back=None`` uses ``front``.
    read_mask : int
        Stencil bits the comparison sees (the others are ignored on both sides).
    """
    GL = _gl()[0]
    back = front if back is None else back
    GL.glEnable(GL.GL_STENCIL_TEST)
    GL.glStencilFunc(getattr(GL, STENCIL_FUNCS[func]), int(ref), int(read_mask))
    GL.glStencilMask(int(write_mask))
    GL.glStencilOpSeparate(GL.GL_FRONT, *(getattr(GL, STENCIL_OPS[op]) for op in front))
    GL.glStencilOpSeparate(GL.GL_BACK, *(getattr(GL, STENCIL_OPS[op]) for op in back))


def disable_stencil() -> None:
    """Disable the stencil test and restore GL's default stencil state."""
    GL = _gl()[0]
    GL.glStencilFunc(GL.GL_ALWAYS, 0, STENCIL_ALL_BITS)
    GL.glStencilOp(GL.GL_KEEP, GL.GL_KEEP, GL.GL_KEEP)
    GL.glStencilMask(STENCIL_ALL_BITS)
    GL.glDisable(GL.GL_STENCIL_TEST)


def read_stencil(fbo, size: tuple[int, int]):
    """The stencil values of ``fbo``.

    Parameters
    ----------
    size : (width, height)

    Returns
    -------
    stencil : (H, W) uint8
        Row 0 on top.
    """
    GL = _gl()[0]
    w, h = size
    previous = int(GL.glGetIntegerv(GL.GL_READ_FRAMEBUFFER_BINDING))
    GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, fbo.glo)
    try:
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        data = GL.glReadPixels(0, 0, w, h, GL.GL_STENCIL_INDEX, GL.GL_UNSIGNED_BYTE)
    finally:
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, previous)
    raw = data if isinstance(data, (bytes, bytearray)) else np.asarray(data).tobytes()
    return np.frombuffer(raw, np.uint8).reshape(h, w)[::-1].copy()


def set_zero_to_one_depth(enabled: bool) -> None:
    """glClipControl: clip-space depth in [0, 1] (for reversed-Z) or GL's default [-1, 1].

    With [0, 1], a reversed projection maps near to 1 and far to 0, and float32 depth keeps
    its precision where the projection crowds distant depths (reversed-Z).
    """
    GL = _gl()[0]
    GL.glClipControl(GL.GL_LOWER_LEFT, GL.GL_ZERO_TO_ONE if enabled else GL.GL_NEGATIVE_ONE_TO_ONE)


# --- Timer queries (GL_ARB_timer_query, core since OpenGL 3.3) ------------------------------


class TimerQuery:
    """A GL_TIME_ELAPSED query whose result is read 64 bits wide; used as moderngl's
    ``Query`` is::

        with query:
            draw()
        nanoseconds = query.elapsed

    moderngl's ``Query.elapsed`` reads its result with ``glGetQueryObjectuiv``, 32 bits
    wide, and GL clamps a result that does not fit: every pass of more than 2^32 - 1 ns
    (4.295 s) reads exactly 2^32 - 1 ns there. This one reads ``glGetQueryObjectui64v``.

    The query object belongs to the context current when it is made (kept with it by
    :func:`raster.context.per_context`, it goes when the context goes); it is begun, ended
    and read on whichever context is current, like every call in this module.
    """

    def __init__(self):
        GL = _gl()[0]
        self.glo = int(np.asarray(GL.glGenQueries(1)).ravel()[0])

    def __enter__(self):
        GL = _gl()[0]
        GL.glBeginQuery(GL.GL_TIME_ELAPSED, self.glo)
        return self

    def __exit__(self, *exc):
        GL = _gl()[0]
        GL.glEndQuery(GL.GL_TIME_ELAPSED)

    @property
    def elapsed(self) -> int:
        """Nanoseconds between the query's begin and end, waiting for the GL to finish
        them (GL_QUERY_RESULT)."""
        return query_result_u64(self.glo)


def query_result_u64(query: int) -> int:
    """A query object's GL_QUERY_RESULT as an unsigned 64-bit integer
    (``glGetQueryObjectui64v``), waiting for it to be available."""
    GL = _gl()[0]
    result = np.zeros(1, np.uint64)
    GL.glGetQueryObjectui64v(int(query), GL.GL_QUERY_RESULT, result)
    return int(result[0])
