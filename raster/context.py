"""The headless OpenGL context (EGL): one per process, made on first use.

State kept per context (the parking framebuffer, reusable queries) lives in a weak mapping
keyed by the context itself (:func:`per_context`), never by ``id(ctx)``: ids are reused
once a context is gone, and the state goes with its context.
"""

from __future__ import annotations

import functools
import os
import weakref

#: The oldest OpenGL the techniques' shaders are written for.
REQUIRED_GL_VERSION = 330


class GLUnavailableError(RuntimeError):
    """No usable OpenGL context: the CLI reports this with exit code 3."""


INSTALL_HINT = (
    "install an EGL driver with OpenGL 3.3+ (on Debian/Ubuntu: "
    "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) and moderngl"
)


def select_pyopengl_platform() -> None:
    """Make PyOpenGL (:mod:`raster.gl_raw`, imported lazily) drive EGL, the platform of
    the contexts made here, unless the user chose one; PyOpenGL reads this on import."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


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
    select_pyopengl_platform()
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL_VERSION)
    except Exception as exc:  # moderngl/glcontext raise bare Exceptions for EGL failures
        raise GLUnavailableError(
            f"cannot create a headless OpenGL {REQUIRED_GL_VERSION // 100}.{REQUIRED_GL_VERSION % 100 // 10}"
            f" context through EGL ({exc}); {INSTALL_HINT}"
        ) from exc
    return ctx


def describe(ctx) -> dict:
    """Renderer and version strings for results.json."""
    return {
        "gl_renderer": ctx.info.get("GL_RENDERER", "?"),
        "gl_version": ctx.info.get("GL_VERSION", "?"),
        "gl_vendor": ctx.info.get("GL_VENDOR", "?"),
    }


_per_context: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def per_context(ctx, key: str, make):
    """The object ``make()`` made for ``ctx`` under ``key``, made on first use and kept as
    long as the context (a weak mapping: nothing outlives its context, ids never clash)."""
    state = _per_context.setdefault(ctx, {})
    if key not in state:
        state[key] = make()
    return state[key]


def park(ctx) -> None:
    """Bind a tiny framebuffer that is never released.

    A standalone context has no default framebuffer: releasing the bound one would leave
    GL drawing into nothing (GL_INVALID_OPERATION at the next framebuffer created). Call
    this before releasing framebuffers.
    """
    per_context(ctx, "parking_framebuffer", lambda: ctx.simple_framebuffer((1, 1))).use()
