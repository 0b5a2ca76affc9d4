"""GL timings: no reading longer than the wall clock around it reaches results.json.

llvmpipe's timer query reads 2^32 - 1 ns (4294.97 ms) for the first timed draw of a
context; before ``raster.gpu_scene.timed`` checked its readings, that became the
``technique_gpu_ms_max`` of the first case of every run (4316 ms against a 33 ms wall
clock on ``contact_box``).
"""

from __future__ import annotations

import moderngl
import numpy as np
import pytest

from shadowproof.raster import gpu_scene
from shadowproof.raster.context import REQUIRED_GL_VERSION, get_context
from shadowproof.raster.light_depth import time_passes


@pytest.fixture
def fresh():
    """A context of its own (the bug is in a context's first timed draw), released after
    the test, the process's context made current again.

    moderngl does not switch contexts: GL calls go to whichever context is current, and a
    new context becomes current. Entering the process's context (``__enter__``, never
    exited: its exit would restore the released one) makes it current again, or every
    later test would draw into the released context.
    """
    context = moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL_VERSION)
    try:
        yield context
    finally:
        context.release()
        get_context().__enter__()


def _triangle_draw(ctx):
    """A draw of one full-screen triangle into a 256 x 256 framebuffer of ``ctx``."""
    prog = ctx.program(
        vertex_shader="#version 330\nin vec2 p; void main() { gl_Position = vec4(p, 0, 1); }",
        fragment_shader="#version 330\nout vec4 c; void main() { c = vec4(1); }")
    vbo = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], "f4").tobytes())
    vao = ctx.vertex_array(prog, vbo, "p")
    fbo = ctx.simple_framebuffer((256, 256))
    fbo.use()
    return lambda: vao.render(moderngl.TRIANGLES)


def test_the_first_timed_draw_of_a_fresh_context_reads_no_more_than_its_wall_clock(fresh):
    timing = gpu_scene.timed(fresh, _triangle_draw(fresh), 3)
    assert timing["technique_gpu_ms_max"] <= 1.1 * timing["technique_cpu_ms_max"] + 1.0
    assert timing["technique_gpu_ms_max"] < 1000.0  # not 2^32 - 1 ns
    assert timing["repetitions"] == 3


def test_a_two_pass_frame_in_a_fresh_context_is_timed_by_its_plausible_readings(fresh):
    draw = _triangle_draw(fresh)
    timing = time_passes(fresh, draw, draw, 3)
    assert timing["technique_gpu_ms_max"] <= 1.1 * timing["technique_cpu_ms_max"] + 2.0
    assert timing["shadow_pass_gpu_ms"] < 1000.0


class _Query:
    """A timer query that reads ``readings`` (ns) in turn."""

    def __init__(self, readings):
        self.readings = list(readings)
        self.elapsed = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.elapsed = self.readings.pop(0)


class _Context:
    info = {"GL_RENDERER": "fake"}

    def finish(self):
        pass


def test_an_impossible_reading_is_measured_again_and_the_draw_repeated(monkeypatch):
    query = _Query([2**32 - 1, 250_000, 260_000, 240_000])
    monkeypatch.setattr(gpu_scene, "_timer_query", lambda ctx: query)
    draws = []
    timing = gpu_scene.timed(_Context(), lambda: draws.append(1), 3)
    assert len(draws) == 4  # the first repetition ran twice
    assert timing["technique_gpu_ms_max"] == pytest.approx(0.26)
    assert timing["technique_gpu_ms"] == pytest.approx(0.25)


def test_a_timer_that_never_reads_right_is_an_error_naming_the_renderer(monkeypatch):
    query = _Query([2**32 - 1] * gpu_scene.TIMER_TRIES)
    monkeypatch.setattr(gpu_scene, "_timer_query", lambda ctx: query)
    with pytest.raises(gpu_scene.TimerQueryError, match=r"fake.*4294\.967 ms"):
        gpu_scene.timed(_Context(), lambda: None, 1)


def test_llvmpipe_first_reading_is_refused_even_under_a_long_wall_clock():
    assert not gpu_scene._plausible(gpu_scene.LLVMPIPE_FIRST_READING_NS, 5000.0)
    assert gpu_scene._plausible(4_000_000_000, 5000.0)
    assert not gpu_scene._plausible(4_000_000, 1.0)  # 4 ms inside 1 ms of wall clock
