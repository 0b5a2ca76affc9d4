"""Loads the shader programs in ``raster/shaders/``: one file a program.

Each file holds every stage, selected by ``#if defined VERTEX_SHADER`` / ``GEOMETRY_SHADER``
/ ``FRAGMENT_SHADER`` (the layout moderngl-window uses). A line ``#include "lib/x.glsl"``
is replaced by that file (relative to ``raster/shaders/``, one level, no nesting), with
``#line`` directives so the compiler's line numbers still point into the including file.
A compile or link error names the file.
"""

from __future__ import annotations

import re
from pathlib import Path

SHADER_DIR = Path(__file__).with_name("shaders")
GLSL_VERSION = "#version 330 core"


class ShaderError(RuntimeError):
    """A shader failed to compile or link; the message names the file."""


_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$')


def _expand_includes(path: Path) -> str:
    lines = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        match = _INCLUDE.match(line)
        if match is None:
            lines.append(line)
            continue
        included = SHADER_DIR / match.group(1)
        if not included.is_file():
            raise ShaderError(f"{path}:{number}: no such include file {match.group(1)!r}")
        lines += ["#line 1", included.read_text(), f"#line {number + 1}"]
    return "\n".join(lines) + "\n"


def load_program(ctx, name: str, defines: dict | None = None, **kwargs):
    """Compile ``raster/shaders/<name>.glsl`` into a moderngl Program.

    Parameters
    ----------
    defines : dict
        Extra ``#define NAME value`` lines placed before the source.
    kwargs
        Passed to ``ctx.program`` (e.g. ``varyings``).
    """
    path = SHADER_DIR / f"{name}.glsl"
    source = _expand_includes(path)
    header = [GLSL_VERSION] + [f"#define {k} {v}" for k, v in (defines or {}).items()]

    def stage(macro):
        if not re.search(rf"\bdefined\s+{macro}\b", source):
            return None
        return "\n".join(header + [f"#define {macro} 1", "#line 1", source])

    try:
        return ctx.program(
            vertex_shader=stage("VERTEX_SHADER"),
            geometry_shader=stage("GEOMETRY_SHADER"),
            fragment_shader=stage("FRAGMENT_SHADER"),
            **kwargs,
        )
    except Exception as exc:  # moderngl raises a bare Error with the GL info log
        raise ShaderError(f"{path}: {exc}") from exc
