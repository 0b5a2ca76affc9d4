"""The shader loader: stages from one file, includes, errors that name the file."""

from __future__ import annotations

import moderngl
import numpy as np
import pytest

from shadowproof.raster import programs
from shadowproof.raster.context import park
from shadowproof.raster.programs import ShaderError, load_program

SOURCE = """#if defined VERTEX_SHADER
in vec3 in_position;
void main() { gl_Position = vec4(in_position, 1.0); }
#elif defined FRAGMENT_SHADER
#include "lib/colour.glsl"
out vec4 colour;
void main() { colour = vec4(RED, 0.0, 0.0, 1.0); }
#endif
"""


@pytest.fixture
def shader_dir(tmp_path, monkeypatch):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "colour.glsl").write_text("const float RED = 0.25;\n")
    monkeypatch.setattr(programs, "SHADER_DIR", tmp_path)
    return tmp_path


def test_include_is_expanded_and_the_program_draws(ctx, shader_dir):
    (shader_dir / "flat.glsl").write_text(SOURCE)
    prog = load_program(ctx, "flat")
    fbo = ctx.simple_framebuffer((4, 4))
    vbo = ctx.buffer(np.array([[-1, -1, 0], [3, -1, 0], [-1, 3, 0]], np.float32).tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "3f", "in_position")])
    try:
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        vao.render()
        assert fbo.read(components=4)[0] == 64  # 0.25 * 255, rounded
    finally:
        # moderngl frees nothing by itself: what a test leaves alive, a later test counts
        # (test_gl_lifetime's sweep expects no buffer beyond the context's own).
        park(ctx)
        for obj in (vao, vbo, fbo, prog):
            obj.release()


def test_a_missing_include_names_the_file_and_line(ctx, shader_dir):
    (shader_dir / "broken.glsl").write_text(SOURCE.replace("lib/colour.glsl", "lib/nope.glsl"))
    with pytest.raises(ShaderError, match=r"broken\.glsl:5: no such include file 'lib/nope.glsl'"):
        load_program(ctx, "broken")


def test_a_compile_error_names_the_file(ctx, shader_dir):
    (shader_dir / "typo.glsl").write_text(SOURCE.replace("RED, 0.0", "REDD, 0.0"))
    with pytest.raises(ShaderError, match=r"typo\.glsl"):
        load_program(ctx, "typo")
