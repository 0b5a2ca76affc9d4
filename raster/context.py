"""The headless OpenGL context (EGL): one per process, made on first use."""

from __future__ import annotations

import functools

#: The oldest OpenGL the techniques' shaders are written for.
REQUIRED_GL_VERSION = 330


class GLUnavailableError(RuntimeError):
    """No usable OpenGL context: the CLI reports this with exit code 3."""


INSTALL_HINT = ("install an EGL driver with OpenGL 3.3+ (on Debian/Ubuntu: "
                "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) and moderngl")


@functools.lru_cache(maxsize=1)
def get_context():
    """The process's moderngl context, headless through EGL.

    Raises
    ------
    GLUnavailableError
        When no EGL context with OpenGL 3.3 or newer can be created.
    """
    try:
        import moderngl
    except ImportError as exc:  # pragma: no cover - moderngl is a hard dependency
        raise GLUnavailableError(f"moderngl is not importable ({exc}); {INSTALL_HINT}") from exc
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL_VERSION)
    except Exception as exc:  # moderngl/glcontext raise bare Exceptions for EGL failures
        raise GLUnavailableError(
            f"cannot create a headless OpenGL {REQUIRED_GL_VERSION // 100}.{REQUIRED_GL_VERSION % 100 // 10}"
            f" context through EGL ({exc}); {INSTALL_HINT}") from exc
    return ctx


def describe(ctx) -> dict:
    """Renderer and version strings for results.json."""
    return {"gl_renderer": ctx.info.get("GL_RENDERER", "?"),
            "gl_version": ctx.info.get("GL_VERSION", "?"),
            "gl_vendor": ctx.info.get("GL_VENDOR", "?")}


_parking = {}


def park(ctx) -> None:
    """Bind a tiny framebuffer that is never released.

    A standalone context has no default framebuffer: releasing the bound one would leave
    GL drawing into nothing (GL_INVALID_OPERATION at the next framebuffer created). Call
    this before releasing framebuffers.
    """
    key = id(ctx)
    if key not in _parking:
        _parking[key] = ctx.simple_framebuffer((1, 1))
    _parking[key].use()
