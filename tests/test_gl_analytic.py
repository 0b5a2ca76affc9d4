"""Issue 10: raster primitives on tiny framebuffers against arrays written by hand (as
moderngl's own tests do): the depth test, two-sided stencil counting and PCF weights.

Arrays here are in GL's row order: row 0 is the bottom row (y = 0)."""

from __future__ import annotations

import os
import subprocess
import sys

import moderngl
import numpy as np
import pytest

from shadowproof.raster import gl_raw
from shadowproof.raster.context import park

QUAD_VERTEX = """
#version 330 core
in vec3 in_position;
void main() { gl_Position = vec4(in_position, 1.0); }
"""
FLAT_FRAGMENT = """
#version 330 core
uniform float value;
out float colour;
void main() { colour = value; }
"""


def quad(x0, y0, x1, y1, z=0.0, clockwise=False) -> np.ndarray:
    """Two triangles covering NDC ``[x0, x1] x [y0, y1]`` at depth ``z``, counter-clockwise
    (front-facing) unless ``clockwise``."""
    tris = np.array(
        [(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y0, z), (x1, y1, z), (x0, y1, z)], np.float32
    )
    return tris.reshape(2, 3, 3)[:, ::-1].reshape(-1, 3).copy() if clockwise else tris


@pytest.fixture
def gl_objects(ctx):
    """Collects GL objects to release after the test (the bound framebuffer parked first)."""
    made = []
    yield made
    gl_raw.disable_stencil()
    park(ctx)
    for obj in reversed(made):
        obj.release()


def draw(ctx, prog, vertices, made):
    buffer = ctx.buffer(np.ascontiguousarray(vertices, np.float32).tobytes())
    vao = ctx.vertex_array(prog, [(buffer, "3f", "in_position")])
    made += [buffer, vao]
    vao.render(moderngl.TRIANGLES)


def test_the_depth_test_keeps_the_nearer_surface(ctx, gl_objects):
    """4x4: a full quad at NDC z 0; the left half redrawn nearer (z -0.5) with value 2, the
    right half farther (z 0.5) with value 3, which the depth test rejects."""
    colour = ctx.texture((4, 4), 1, dtype="f4")
    depth = ctx.depth_renderbuffer((4, 4))
    fbo = ctx.framebuffer([colour], depth)
    prog = ctx.program(vertex_shader=QUAD_VERTEX, fragment_shader=FLAT_FRAGMENT)
    gl_objects += [colour, depth, fbo, prog]
    fbo.use()
    fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
    ctx.enable(moderngl.DEPTH_TEST)
    ctx.disable(moderngl.CULL_FACE)
    for value, vertices in (
        (1.0, quad(-1, -1, 1, 1, 0.0)),
        (2.0, quad(-1, -1, 0, 1, -0.5)),
        (3.0, quad(0, -1, 1, 1, 0.5)),
    ):
        prog["value"].value = value
        draw(ctx, prog, vertices, gl_objects)
    got = np.frombuffer(colour.read(), np.float32).reshape(4, 4)
    expected = np.array([[2, 2, 1, 1]] * 4, np.float32)
    np.testing.assert_array_equal(got, expected)


def test_two_sided_stencil_counts_add_and_subtract_per_facing(ctx, gl_objects):
    """4x4: a full front-facing quad (+1), a front-facing left half (+1) and a back-facing
    top half (-1) with z-pass's operations."""
    depth_stencil = ctx.depth_texture((4, 4))
    gl_raw.respecify_depth24_stencil8(depth_stencil)
    fbo = ctx.framebuffer(depth_attachment=depth_stencil)
    gl_raw.attach_depth_stencil(fbo, depth_stencil)
    prog = ctx.program(
        vertex_shader=QUAD_VERTEX, fragment_shader="#version 330 core\nvoid main() {}"
    )
    gl_objects += [depth_stencil, fbo, prog]
    fbo.use()
    ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
    gl_raw.clear_stencil(0)
    gl_raw.enable_stencil(front=("keep", "keep", "incr_wrap"), back=("keep", "keep", "decr_wrap"))
    draw(
        ctx,
        prog,
        np.concatenate([quad(-1, -1, 1, 1), quad(-1, -1, 0, 1), quad(-1, 0, 1, 1, clockwise=True)]),
        gl_objects,
    )
    gl_raw.disable_stencil()
    got = gl_raw.read_stencil(fbo, (4, 4))[::-1]  # read_stencil gives row 0 on top
    expected = np.array([[2, 2, 1, 1], [2, 2, 1, 1], [1, 1, 0, 0], [1, 1, 0, 0]], np.uint8)
    np.testing.assert_array_equal(got, expected)


PCF_FRAGMENT = """
#version 330 core
uniform sampler2D depth_map;   // one texel per pixel
uniform float receiver_depth;
out float visibility;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 last = textureSize(depth_map, 0) - 1;
    float lit = 0.0;
    for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx)
            lit += texelFetch(depth_map, clamp(p + ivec2(dx, dy), ivec2(0), last), 0).r
                   >= receiver_depth ? 1.0 : 0.0;
    visibility = lit / 9.0;
}
"""


def test_3x3_pcf_weights_are_the_share_of_lit_taps(ctx, gl_objects):
    """4x4 map: occluders at depth 0.2 in rows 0-1, columns 0-1, lit depth 0.8 elsewhere;
    a receiver at 0.5. Each pixel's
    3x3 box (edge texels repeated) gives the share of lit taps, in ninths, written by hand."""
    depth_map = np.full((4, 4), 0.8, np.float32)
    depth_map[:2, :2] = 0.2
    texture = ctx.texture((4, 4), 1, depth_map.tobytes(), dtype="f4")
    texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
    colour = ctx.texture((4, 4), 1, dtype="f4")
    fbo = ctx.framebuffer([colour])
    prog = ctx.program(vertex_shader=QUAD_VERTEX, fragment_shader=PCF_FRAGMENT)
    gl_objects += [texture, colour, fbo, prog]
    fbo.use()
    ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
    texture.use(location=0)
    prog["depth_map"].value = 0
    prog["receiver_depth"].value = 0.5
    draw(ctx, prog, quad(-1, -1, 1, 1), gl_objects)
    got = np.frombuffer(colour.read(), np.float32).reshape(4, 4)
    expected = np.array([[0, 3, 6, 9], [3, 5, 7, 9], [6, 7, 8, 9], [9, 9, 9, 9]], np.float32) / 9.0
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-7)


def test_pyopengl_is_imported_lazily_and_the_platform_set_with_the_context():
    """Issue 10: importing the raster layer imports no PyOpenGL and sets no
    PYOPENGL_PLATFORM; making the context sets EGL, and the first raw call imports it."""
    code = """
import os, sys
from shadowproof.raster import gl_raw, gpu_scene, shadow_volume, planar_reflection
assert "OpenGL" not in sys.modules, "imported with the raster modules"
assert "PYOPENGL_PLATFORM" not in os.environ
from shadowproof.raster.context import get_context
ctx = get_context()
assert os.environ["PYOPENGL_PLATFORM"] == "egl"
assert "OpenGL" not in sys.modules, "imported by making the context"
assert gl_raw.max_texture_size() == ctx.info["GL_MAX_TEXTURE_SIZE"]
assert "OpenGL" in sys.modules
print("ok")
"""
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
